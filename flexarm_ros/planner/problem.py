"""The compensation problem of section 3 (eqs. 7-9): correct the drives so that P follows the
rigid arm's path in spite of the vibration of the flexible link.

alpha^(i) = alpha^(i,0) + Delta alpha^(i)   (eq. 9)

with Delta alpha^(i) a cubic spline through decisive values at knots (fig. 7), found by minimising

F = 1/t_k  int_0^t_k (r_P - r_P^0)^2 dt    (eq. 8, ``objective="radial"``)

where r_P is the radius of P projected on X0-Y0 and r_P^0 that of the rigid arm **at the nominal
drive angles** (eq. 7), i.e. on the desired path. (Taking the rigid arm at the corrected angles
would let an optimiser "reduce" F by moving the whole arm off the path.)

Formulations (:class:`PlanSettings`):

* the paper's (:data:`PAPER`): drive 2 only, n3 knots, natural spline with Delta alpha(t0) = 0
  (free slopes: the drive velocity jumps at t0 and t_k), Nelder-Mead (scipy's algorithm,
  :mod:`flexarm_ros.planner.nelder_mead`); what is
  *published* is that spline blended to rest over ``blend_time`` at both ends;
* better ones: ``objective="p3d"`` (the full 3D error |P - P^0|^2, which also sees the lag along
  the arc and the height), a residual window after t_k (vibration after the motion), corrections
  of drives 1-3, a free initial pose (the arm starts pre-compensated for its gravity sag),
  ``boundary="rest"`` (quintic spline with zero correction rate and acceleration at both ends:
  the trajectory starts and ends at rest without a jump of velocity or acceleration, as
  joint_trajectory_controller needs), drive limits (the URDF's positions and velocities, the
  settings' velocity/acceleration limits; linear in the decisive values: constraints of the
  least-squares search, penalties of Nelder-Mead's), and a Levenberg-Marquardt least-squares
  solver with sensitivity or finite-difference Jacobians (whose columns are simulated in
  parallel threads: the compiled integrator releases the GIL).

Every figure :func:`~flexarm_ros.planner.search.plan` reports is that of the published trajectory
executed again with a step-converged integrator (:func:`step_converged`), not the search's.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from flexarm_ros.description.motion import Motion
from flexarm_ros.errors import ConfigError
from flexarm_ros.execution.metrics import path_metrics, residual_metrics, rest_state, trapezoid
from flexarm_ros.execution.validation import plan_limits
from flexarm_ros.model.drives import drive_arrays
from flexarm_ros.model.dynamics import points
from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.model.simulate import Simulation, SimulationError, simulate_drives, time_grid
from flexarm_ros.model.statics import static_equilibrium
from flexarm_ros.planner.settings import PlanSettings, corrected_drives
from flexarm_ros.planner.splines import spline_basis
from flexarm_ros.trajectory import JointTrajectory, commanded, sample_times

POSITION_PENALTIES = (10.0, 1e5)
"""Nelder-Mead's weights of a drive's largest excursion beyond its position limits (per rad or
m) in the residuals: the search, then (if a bound is still passed) the search again from its
optimum with the second. A quadratic penalty leaves an optimum that gains from passing a bound
beyond it by about (dF/dx) / (2 w^2). Least squares keeps the limits as linear constraints
instead (:mod:`flexarm_ros.planner.constrained_lsq`): the penalty's kink at the bound stalled
it -- the full preset on ``two_flexible_links``, whose lift starts at its lower bound 0 m,
stopped at 94 % reduction (RMS 1.35 mm) with these weights, and reaches 99.98 % (0.032 mm)
with the constraints."""


@dataclass(frozen=True)
class Reference:
    """A timed rigid-arm reference given directly, instead of a :class:`Motion`: what a task in
    space (:mod:`flexarm_ros.planner.tasks`) or an upstream rigid trajectory becomes.

    duration: t_k (s); the reference rests outside [0, t_k].
    drives(t): the nominal drive angles, rates and accelerations alpha^(i,0) at the times ``t``
      (three (K, drives) arrays in the model's drive order).
    path(t): the desired path r_P^0(t) of P (K, 3) in {0} -- the task's line or arc, against
      which the objective measures the error (eq. 7 with r_P^0 on the task's path); after t_k
      it rests at the path's end, where P must settle.
    """

    duration: float
    drives: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]
    path: Callable[[np.ndarray], np.ndarray]


def nominal_drives(motion: Motion | Reference, t: np.ndarray, drives: tuple[str, ...],
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """alpha^(i,0) and its rate and acceleration (K, len(drives)) of a motion or a reference at
    ``t``, columns in the order of ``drives`` (the model's drive names; a :class:`Reference`
    gives them in that order already)."""
    return motion.drives(t) if isinstance(motion, Reference) else drive_arrays(motion, t, drives)


def approach_offset(delta: np.ndarray, t: np.ndarray, ta: float,
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The offset of the nominal drives from the motion's start during an approach from
    another rest pose (``delta`` = that pose minus the motion's start, one per drive), and its
    rate and acceleration (K, drives) at the grid times ``t`` (0 = start of the approach):
    delta (1 - s(t / ta)) with the minimum-jerk quintic s = 10 u^3 - 15 u^4 + 6 u^5, at rest at
    both ends (zero rate and acceleration), delta before 0 and zero after ``ta``."""
    u = np.clip(np.asarray(t, dtype=float) / ta, 0.0, 1.0)[:, None]
    inside = (t >= 0) & (t <= ta)
    s = u**3 * (10 - 15 * u + 6 * u**2)
    s_d = 30 * u**2 * (1 - u) ** 2 / ta
    s_dd = 60 * u * (1 - u) * (1 - 2 * u) / ta**2
    d = np.asarray(delta, dtype=float)[None, :]
    return d * (1 - s), np.where(inside[:, None], -d * s_d, 0.0), \
        np.where(inside[:, None], -d * s_dd, 0.0)


class Problem:
    """The compensation problem on a fixed time grid: decision vector -> simulation -> errors.

    Thread-safe: the finite-difference Jacobian evaluates it from several threads, so the
    evaluation count, the history and the caches are updated under a lock.
    """

    def __init__(self, model: RfeModel, motion: Motion | Reference, settings: PlanSettings,
                 rigid: RfeModel | None = None) -> None:
        self.model, self.motion, self.settings = model, motion, settings
        self.tk = motion.duration
        self.ta = settings.approach_time  # the motion runs over [ta, ta + tk] of this grid
        self.t_end = self.ta + self.tk
        h = settings.step or model.config.integrator.step
        self.t = time_grid(self.t_end + settings.residual_time, h)
        self.drive_names = tuple(model.drive_names)
        self.theta0, self.theta0_d, self.theta0_dd = self.nominal(self.t)
        self.columns = [self.drive_names.index(d) for d in corrected_drives(model, settings)]
        self.limits = plan_limits(model.limits, settings.limits)  # what the drives must keep
        self.position_weight = POSITION_PENALTIES[0]
        # the limits as penalties in the residuals (Nelder-Mead); a search that keeps them as
        # constraints (least squares, planner.constrained_lsq) turns them off
        self.penalised = True
        n3 = settings.knots
        # a pinned zero at spline_start (the paper's t0, or the start of the approach)
        self.pinned = settings.boundary == "natural" or self.ta > 0
        self.spline_start = self.ta if settings.boundary == "natural" else 0.0
        if self.pinned:
            self.knot_times = np.linspace(self.spline_start, self.t_end, n3 + 1)[1:]
            self.nodes = np.r_[self.spline_start, self.knot_times]
        else:
            self.knot_times = np.linspace(0.0, self.t_end, n3)
            self.nodes = self.knot_times
        self.size = n3 * len(self.columns)
        self.basis = self._basis(self.t, settings.boundary)
        if isinstance(motion, Reference):  # the desired path is given (a task's line or arc)
            self.P_path = np.asarray(motion.path(self.t - self.ta), dtype=float)
        else:
            # the desired path: the rigid arm at the nominal angles (eq. 7, r_P^0 on the path)
            rigid = rigid or rigid_model(model)
            self.P_path = simulate_drives(rigid, self.t, self.theta0, self.theta0_d,
                                          self.theta0_dd, moments=False).P
        self.r_path = np.hypot(self.P_path[:, 0], self.P_path[:, 1])
        # trapezoid weights of the motion window [ta, ta + t_k], the residual window
        # [ta + t_k, end] and the approach [0, ta], each summing to its length, / t_k (a node
        # where two windows meet is in both)
        self.motion_mask = (self.t >= self.ta - 1e-9) & (self.t <= self.t_end + 1e-9)
        self.approach_mask = ((self.t <= self.ta + 1e-9) if self.ta > 0
                              else np.zeros_like(self.motion_mask))
        self.approach_weights = trapezoid(self.t[self.approach_mask]) / self.tk
        self.residual_mask = ((self.t >= self.t_end - 1e-9) if settings.residual_time > 0
                              else np.zeros_like(self.motion_mask))
        self.motion_weights = trapezoid(self.t[self.motion_mask]) / self.tk
        self.residual_weights = trapezoid(self.t[self.residual_mask]) / self.tk
        self._lock = threading.Lock()
        self._phi0: dict[bytes, np.ndarray] = {}
        if self.ta > 0:  # the approach's segment: from where the arm rests to the path's start
            q = np.zeros(model.nq)
            q[model.drive_index] = self.theta0[0]
            q[model.flex_index] = self.start_equilibrium(self.theta0[0])
            self.approach_segment = (points(model, q)["P"], self.P_path[self.motion_mask][0])
        self._rest: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
        self.evaluations = 0
        self.history: list[tuple[int, float, float]] = []
        self.best: tuple[float, np.ndarray] | None = None  # (F, x): the lowest F recorded
        self.start = time.perf_counter()

    # --- decision vector -> drive arrays
    def nominal(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """alpha^(i,0), its rate and acceleration (K, drives) on this problem's times ``t`` (0 =
        start of the approach): the motion from ``ta`` on; before, at rest at its start or, with
        ``approach_from``, moving from that pose to the start (:func:`approach_offset`)."""
        th, th_d, th_dd = nominal_drives(self.motion, t - self.ta, self.drive_names)
        start = self.settings.approach_from
        if not start:
            return th, th_d, th_dd
        if len(start) != len(self.drive_names):
            raise ConfigError(f"plan.approach_from: {len(start)} positions; give one per drive "
                              f"{list(self.drive_names)}")
        at_start = nominal_drives(self.motion, np.zeros(1), self.drive_names)[0][0]
        off, off_d, off_dd = approach_offset(np.asarray(start) - at_start, t, self.ta)
        return th + off, th_d + off_d, th_dd + off_dd

    def _basis(self, t: np.ndarray, boundary: str, blend: float = 0.0) -> np.ndarray:
        """The spline basis on ``t`` for the free values (without the pinned zero)."""
        B = spline_basis(self.nodes, t, boundary, blend)
        return B[:, :, 1:] if self.pinned else B

    def basis_at(self, t: np.ndarray) -> np.ndarray:
        """The correction spline's basis (3, len(t), free values) at the times ``t``: value,
        rate and acceleration of Delta alpha per decisive value, as the search uses it."""
        return self._basis(t, self.settings.boundary)

    def values(self, x: np.ndarray) -> np.ndarray:
        """The decisive values as (corrected drives, n3)."""
        return np.asarray(x, dtype=float).reshape(len(self.columns), self.settings.knots)

    def decisive_values(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """The decisive values (rad, n3 each) by corrected drive name (URDF joint)."""
        return {self.drive_names[c]: row.copy() for c, row in zip(self.columns, self.values(x))}

    def corrections(self, x: np.ndarray, basis: np.ndarray | None = None,
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Delta alpha, its rate and acceleration (K, drives) for the decision vector x (eq. 9)."""
        B = self.basis if basis is None else basis
        d = np.zeros((3, B.shape[1], len(self.drive_names)))
        d[:, :, self.columns] = np.einsum("dkj,cj->dkc", B, self.values(x))
        return d[0], d[1], d[2]

    def drives(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c, cd, cdd = self.corrections(x)
        return self.theta0 + c, self.theta0_d + cd, self.theta0_dd + cdd

    def start_equilibrium(self, theta: np.ndarray) -> np.ndarray:
        """Static equilibrium of the flexible coordinates at the drive angles ``theta`` (cached:
        with a pinned start it never changes)."""
        return self._cached(self._phi0, theta, static_equilibrium)

    def simulate(self, x: np.ndarray, *, moments: bool = False) -> Simulation:
        """Simulate the corrected drives from the static equilibrium at their start pose; for the
        search (``moments=False``) with only what the objective reads (P, the drives)."""
        theta, theta_d, theta_dd = self.drives(x)
        return simulate_drives(self.model, self.t, theta, theta_d, theta_dd,
                               phi0=self.start_equilibrium(theta[0]), moments=moments,
                               only_P=not moments)

    # --- the published trajectory and its execution
    def trajectory(self, x: np.ndarray, efforts: Callable[[np.ndarray], np.ndarray] | None = None,
                   *, as_optimised: bool = False) -> JointTrajectory:
        """The trajectory to publish for the decision vector x: every drive over [0, ta + t_k]
        sampled at ``settings.sample_rate`` from the drive functions themselves (eqs. 6 and 9).
        It starts and ends with zero rate and acceleration of every drive: the ``rest`` spline
        as optimised, or the paper's ``natural`` spline blended to rest over ``blend_time`` at
        both ends (the one change to what the paper's formulation optimised; its rate would
        jump at t0 and t_k). ``as_optimised=True`` samples the optimised spline unblended (to
        score the reproduction; not for a controller). Efforts: zero, or ``efforts(t)`` (the
        drive moments of a simulation of this trajectory)."""
        rate = self.settings.sample_rate
        t = sample_times(self.t_end, rate)
        th, th_d, th_dd = self.nominal(t)
        blend = 0.0 if as_optimised or self.settings.boundary == "rest" else self.settings.blend_time
        c, cd, cdd = self.corrections(x, self._basis(t, self.settings.boundary, blend))
        eff = np.zeros_like(th) if efforts is None else efforts(t)
        return JointTrajectory(t, th + c, th_d + cd, th_dd + cdd, eff, self.drive_names)

    def execute(self, traj: JointTrajectory, *, moments: bool = True) -> Simulation:
        """Simulate the arm executing ``traj`` on this problem's grid: between samples the
        quintic Hermite polynomials joint_trajectory_controller uses, after the last sample at
        rest there; from the static equilibrium at the first sample."""
        pos, vel, acc = commanded(traj, self.t)
        return simulate_drives(self.model, self.t, pos, vel, acc,
                               phi0=self.start_equilibrium(pos[0]), moments=moments)

    # --- errors
    def rest_state(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:func:`~flexarm_ros.execution.metrics.rest_state` at the drive angles ``theta``
        (cached): where the arm settles after the motion."""
        return self._cached(self._rest, theta, rest_state)

    def _cached(self, cache: dict, theta: np.ndarray, compute: Callable) -> Any:
        """``compute(model, theta)`` kept in ``cache`` by the angles' bytes (computed outside
        the lock; of two threads computing the same entry the first to store it wins)."""
        key = theta.tobytes()
        with self._lock:
            found = cache.get(key)
        if found is None:
            found = compute(self.model, theta)
            with self._lock:
                found = cache.setdefault(key, found)
        return found

    def errors(self, sim: Simulation) -> np.ndarray:
        """Weighted error vector e with sum(e^2) = F: eq. 8 (radial) or its 3D form over
        [ta, ta + t_k] (trapezoid rule); then, over the residual window after the motion, the
        distance of P from where it settles at rest, i.e. the residual vibration (for a given
        :class:`Reference`: from the path's end, where P must settle), weighted by
        ``residual_weight``; then, over the approach [0, ta], what the arm does before the
        motion (:meth:`approach_errors`)."""
        m, r = self.motion_mask, self.residual_mask
        sw = np.sqrt(self.motion_weights)
        if self.settings.objective == "radial":
            e = [sw * (np.hypot(sim.P[m, 0], sim.P[m, 1]) - self.r_path[m])]
        else:
            e = [(sw[:, None] * (sim.P[m] - self.P_path[m])).ravel()]
        if r.any():
            target = (self.P_path[r] if isinstance(self.motion, Reference)
                      else self.rest_state(sim.theta[-1])[0])
            sr = np.sqrt(self.settings.residual_weight * self.residual_weights)
            if self.settings.objective == "radial":
                e.append(sr * (np.hypot(sim.P[r, 0], sim.P[r, 1])
                               - np.hypot(target[..., 0], target[..., 1])))
            else:
                e.append((sr[:, None] * (sim.P[r] - target)).ravel())
        if self.ta > 0:
            e.append(self.approach_errors(sim.P[self.approach_mask])[0])
        return np.concatenate(e)

    def approach_errors(self, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The approach's errors and their derivative d e / d P (per node): the distance of P
        from the segment it has to travel, from where the arm rests at the nominal start
        (sagging) to the path's start (radial objective: of P's radius from the interval
        between theirs), weighted like the motion. Travelling along it costs nothing at any
        pace (the sag cannot be lifted at once); swinging aside or vibrating across it costs
        as a path error does: the full preset once swung P 6 cm sideways here unseen."""
        a, b = self.approach_segment
        sw = np.sqrt(self.approach_weights)
        if self.settings.objective == "radial":
            rho = np.hypot(P[:, 0], P[:, 1])
            lo, hi = sorted((float(np.hypot(*a[:2])), float(np.hypot(*b[:2]))))
            outside = (rho < lo) | (rho > hi)
            return sw * (rho - np.clip(rho, lo, hi)), outside.astype(float)
        u = b - a
        L2 = float(u @ u)
        s = np.clip((P - a) @ u / L2, 0.0, 1.0) if L2 > 0 else np.zeros(len(P))
        D = np.repeat(np.eye(3)[None], len(P), axis=0)
        inside = (s > 0.0) & (s < 1.0)  # never for a segment of no length (L2 = 0)
        if L2 > 0:
            D[inside] -= np.outer(u, u) / L2  # on the segment's span: only the distance across
        return (sw[:, None] * (P - (a + s[:, None] * u))).ravel(), D

    @property
    def vibration_rows(self) -> slice:
        """The entries of :meth:`residual_vector` (and rows of :meth:`jacobian`) of the residual
        window: the residual vibration after the motion."""
        per = 1 if self.settings.objective == "radial" else 3
        start = per * int(self.motion_mask.sum())
        return slice(start, start + per * int(self.residual_mask.sum()))

    def passes_a_bound(self, x: np.ndarray) -> bool:
        """Whether the drives of ``x`` leave a position bound (``limits.lower``/``upper``) on the
        search's grid: the position part of :meth:`limit_penalty`, from the prescribed drives
        alone (they are the simulation's inputs, so nothing needs simulating)."""
        theta = self.drives(x)[0]
        return bool(np.any(theta < self.limits.lower) or np.any(theta > self.limits.upper))

    def limit_penalty(self, sim: Simulation) -> np.ndarray:
        """Violations of the drive limits by the simulated drives (the URDF's positions and
        velocities, ``model.limits``, and the settings' velocity/acceleration limits: the
        largest excess of each drive), scaled to dominate F when violated."""
        lim = self.limits
        if not np.isfinite(np.r_[lim.lower, lim.upper, lim.velocity, lim.acceleration]).any():
            return np.zeros(0)
        ep = np.maximum(np.maximum(lim.lower - sim.theta, sim.theta - lim.upper), 0.0).max(axis=0)
        ev = np.maximum(np.abs(sim.theta_d) - lim.velocity, 0.0).max(axis=0)
        ea = np.maximum(np.abs(sim.theta_dd) - lim.acceleration, 0.0).max(axis=0)
        return np.r_[self.position_weight * ep, 10.0 * ev, 10.0 * ea]

    def _penalty_rows(self, sim: Simulation, U: np.ndarray, m: int) -> np.ndarray:
        """d limit_penalty / dx: at each drive's largest excess, d(excess)/dx from U."""
        lim = self.limits
        pen = np.zeros((3, len(self.drive_names), m))
        for d, (values, lower, upper) in enumerate((
                (sim.theta, lim.lower, lim.upper), (sim.theta_d, -lim.velocity, lim.velocity),
                (sim.theta_dd, -lim.acceleration, lim.acceleration))):
            excess = np.maximum(lower - values, values - upper)
            for c, col in enumerate(self.columns):
                k = int(np.argmax(excess[:, col]))
                if excess[k, col] > 0:
                    weight = self.position_weight if d == 0 else 10.0
                    pen[d, col] = weight * (1.0 if values[k, col] > upper[col] else -1.0) * U[k, d, c]
        return pen.reshape(-1, m)

    def residual_vector(self, sim: Simulation) -> np.ndarray:
        """Errors and limit penalties (if :attr:`penalised`): the objective is its squared
        norm."""
        r = np.r_[self.errors(sim), self.limit_penalty(sim)] if self.penalised else self.errors(sim)
        self._residual_size = r.size
        return r

    def residuals(self, x: np.ndarray) -> np.ndarray:
        try:
            r = self.residual_vector(self.simulate(x))
        except SimulationError:
            # a trial step the integrator cannot follow (a wild candidate of the solver): score
            # it worse than anything simulated, so the trust region / simplex shrinks away
            if not getattr(self, "_residual_size", 0):
                raise
            r = np.full(self._residual_size, 1e3)
        self.record(float(r @ r), x)
        return r

    def objective(self, x: np.ndarray) -> float:
        r = self.residuals(x)
        return float(r @ r)

    def record(self, f: float, x: np.ndarray | None = None) -> None:
        """Count one evaluation of the objective ``f`` (by the search) at ``x``, extend the
        history and keep the best point seen (:attr:`best`)."""
        with self._lock:
            self.evaluations += 1
            best = min(f, self.history[-1][1]) if self.history else f
            self.history.append((self.evaluations, best, time.perf_counter() - self.start))
            if x is not None and np.isfinite(f) and (self.best is None or f < self.best[0]):
                self.best = (f, np.array(x, dtype=float))

    def jacobian(self, x: np.ndarray, sim: Simulation | None = None, *,
                 exact: bool = True, every: int | None = None) -> np.ndarray:
        """d residual_vector / dx by forward sensitivities of the simulation
        (:mod:`flexarm_ros.model.sensitivities`): one pass along the simulation ``sim`` of x
        (simulated if not given) instead of one simulation per decisive value. ``exact=False``
        leaves out the configuration-dependent tangent terms, as the integrator's Newton
        iteration does; ``every`` > 1 linearises the step at every ``every``-th step only and
        interpolates in between (default: from ``settings.tangent_interval``). The start's and
        the final rest pose's static equilibria are differentiated by central differences (two
        per corrected drive)."""
        from flexarm_ros.model.sensitivities import trajectory_sensitivities

        sim = self.simulate(x) if sim is None else sim
        nc, n3 = len(self.columns), self.settings.knots
        m = nc * n3
        U = self._input_sensitivities()
        Phi0 = np.zeros((len(self.model.flex_index), m))
        if not self.pinned:  # the start pose moves with the first values: its equilibrium too
            dphi = self._equilibrium_derivative(sim.theta[0], lambda th: static_equilibrium(
                self.model, th))
            Phi0 = dphi @ U[0, 0]
        if every is None:
            every = max(1, int(self.settings.tangent_interval / self.t[1] + 1e-9))
        dP = trajectory_sensitivities(self.model, sim, np.asarray(self.columns), U, Phi0,
                                      exact=exact, every=every)
        mm, r = self.motion_mask, self.residual_mask
        sw = np.sqrt(self.motion_weights)
        radial = self.settings.objective == "radial"

        def d_radius(P: np.ndarray, dP_: np.ndarray) -> np.ndarray:
            rho = np.hypot(P[:, 0], P[:, 1])[:, None]
            return (P[:, 0, None] * dP_[:, 0] + P[:, 1, None] * dP_[:, 1]) / rho

        rows = [sw[:, None] * d_radius(sim.P[mm], dP[mm]) if radial
                else (sw[:, None, None] * dP[mm]).reshape(-1, m)]
        if r.any():
            sr = np.sqrt(self.settings.residual_weight * self.residual_weights)
            if isinstance(self.motion, Reference):  # the target is the path's end: fixed
                rows.append(sr[:, None] * d_radius(sim.P[r], dP[r]) if radial
                            else (sr[:, None, None] * dP[r]).reshape(-1, m))
            else:
                target = self.rest_state(sim.theta[-1])[0]
                dtarget = self._equilibrium_derivative(
                    sim.theta[-1], lambda th: rest_state(self.model, th)[0]) @ U[-1, 0]
                if radial:
                    rt = np.hypot(*target[:2])
                    d_rt = (target[0] * dtarget[0] + target[1] * dtarget[1]) / rt
                    rows.append(sr[:, None] * (d_radius(sim.P[r], dP[r]) - d_rt[None, :]))
                else:
                    rows.append((sr[:, None, None] * (dP[r] - dtarget[None])).reshape(-1, m))
        if self.ta > 0:
            a = self.approach_mask
            _, D = self.approach_errors(sim.P[a])
            sa = np.sqrt(self.approach_weights)
            rows.append(sa[:, None] * D[:, None] * d_radius(sim.P[a], dP[a]) if radial else
                        (sa[:, None, None] * np.einsum("kij,kjm->kim", D, dP[a])).reshape(-1, m))
        if self.penalised and self.limit_penalty(sim).size:
            rows.append(self._penalty_rows(sim, U, m))
        return np.vstack(rows)

    def _input_sensitivities(self) -> np.ndarray:
        """U (K, 3, nc, m): d(theta, theta', theta'')/dx of the corrected drives per step, from
        the spline basis (constant: built once)."""
        if getattr(self, "_U", None) is None:
            nc, n3 = len(self.columns), self.settings.knots
            U = np.zeros((len(self.t), 3, nc, nc * n3))
            for c in range(nc):
                U[:, :, c, c * n3:(c + 1) * n3] = self.basis.transpose(1, 0, 2)
            self._U = U
        return self._U

    def _equilibrium_derivative(self, theta: np.ndarray, fun: Callable[[np.ndarray], np.ndarray],
                                eps: float = 1e-6) -> np.ndarray:
        """d fun(theta) / d theta_c for the corrected drives c, central differences: (.., nc)."""
        cols = []
        for col in self.columns:
            e = np.zeros_like(theta)
            e[col] = eps
            cols.append((fun(theta + e) - fun(theta - e)) / (2 * eps))
        return np.stack(cols, axis=-1)

    def metrics(self, sim: Simulation, motion_end: float | None = None) -> dict[str, float]:
        """The tracking metrics of ``sim`` (:mod:`flexarm_ros.execution.metrics`, where each key
        is defined): the path metrics over the motion window [ta, ta + t_k] against this
        problem's desired path; after the motion ends (``motion_end``, default ta + t_k) the
        residual metrics about the static equilibrium at the final pose and the distance of
        that rest position from the path's end."""
        m = self.motion_mask
        out = path_metrics(sim.P[m], self.P_path[m], self.motion_weights)
        if self.ta > 0:  # how far P strays from its way to the path's start (approach_errors)
            e = self.approach_errors(sim.P[self.approach_mask])[0]
            e = e if self.settings.objective == "radial" else np.linalg.norm(e.reshape(-1, 3), axis=1)
            w = np.sqrt(self.approach_weights)
            out["approach_max_aside_m"] = float(np.max(np.abs(e) / np.where(w > 0, w, 1.0)))
        after = self.t > (self.t_end if motion_end is None else motion_end) + 1e-12
        if after.any():
            rest = self.rest_state(sim.theta[-1])
            out.update(residual_metrics(sim.P[after], sim.tip_deflection[after], rest))
            out["final_P_offset_m"] = float(np.linalg.norm(rest[0] - self.P_path[-1]))
        return out


def rigid_model(model: RfeModel) -> RfeModel:
    """The same arm with a rigid link 3 (n = 0): the desired path of eq. 7."""
    return model.rigid


CONVERGED_KEYS = ("objective", "F_paper_m2", "rms_3d_error_m", "peak_residual_deflection_m")
LENGTH_KEYS = ("rms_3d_error_m", "peak_residual_deflection_m")
LENGTH_SCALE = 1e-6
"""m: the change of a length of :data:`CONVERGED_KEYS` is taken relative to at least this, so
with ``rtol`` = 1 % a length has converged once it changes by < 10 nm (below the 0.1 um the
tables print). A residual deflection of a few 10 nm never converges relatively: on the UR5's
CIRC plan it went 16.7, 24.0, 28.6, 30.9 nm as the step halved from 1.25 ms (the HHT damping
of a high mode that the step resolves better), while P's residual vibration, 5.27 um, and the
RMS error, 14.05 um, changed by < 0.01 % -- and the search ran to the smallest step for it."""


def step_converged(model: RfeModel, motion: Motion | Reference, settings: PlanSettings,
                   traj: JointTrajectory, *, step: float | None = None, rtol: float = 0.01,
                   min_step: float = 2.5e-4, rigid: RfeModel | None = None,
                   motion_end: float | None = None) -> tuple[dict[str, float], Simulation]:
    """Objective and metrics of executing the published trajectory ``traj`` (see
    :meth:`Problem.execute`), with the integrator step halved from ``step`` (default: the
    search's or the manipulator config's, the finer: a coarse search step must not make the
    scoring coarser) until none of :data:`CONVERGED_KEYS` changes by more than ``rtol``
    (relative; a length relative to at least :data:`LENGTH_SCALE`), or the step reaches
    ``min_step``. Returns the metrics of the finest run, with its ``objective``, ``step_s`` and
    ``step_change`` (the largest relative change of the last halving), and that run's
    simulation (with drive moments). ``motion_end``: where the residual metrics start (default
    ta + t_k; see :meth:`Problem.metrics`)."""
    h = step or min(settings.step or math.inf, model.config.integrator.step)
    rigid = rigid or rigid_model(model)
    prev: dict[str, float] | None = None
    while True:
        problem = Problem(model, motion, replace(settings, step=h), rigid=rigid)
        sim = problem.execute(traj)
        r = problem.residual_vector(sim)
        m = {"objective": float(r @ r), **problem.metrics(sim, motion_end),
             "step_s": float(problem.t[1])}
        if prev is not None:
            m["step_change"] = max(abs(m[k] - prev[k]) / max(abs(m[k]), 1e-300,
                                                             LENGTH_SCALE * (k in LENGTH_KEYS))
                                   for k in CONVERGED_KEYS if k in m)
            if m["step_change"] <= rtol or h / 2 < min_step * (1 - 1e-9):
                return m, sim
        prev, h = m, h / 2

