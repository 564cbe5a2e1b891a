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
  joint_trajectory_controller needs), drive velocity/acceleration limits as penalties, and a
  Gauss-Newton/trust-region least-squares solver with finite-difference Jacobians whose columns
  are simulated in parallel threads (the compiled integrator releases the GIL).

Every figure :func:`plan` reports is that of the published trajectory executed again with a
step-converged integrator (:func:`step_converged`), not the search's.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

from flexarm_ros.description.motion import Motion
from flexarm_ros.errors import ConfigError
from flexarm_ros.model.drives import drive_arrays
from flexarm_ros.model.rfe import RfeModel, build_model
from flexarm_ros.model.simulate import (
    Simulation,
    SimulationError,
    model_for,
    simulate_drives,
    time_grid,
)
from flexarm_ros.model.statics import static_equilibrium
from flexarm_ros.planner.nelder_mead import nelder_mead
from flexarm_ros.planner.robust import ROBUST_SET
from flexarm_ros.planner.trajectory import JointTrajectory, Limits, sample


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


METHODS = ("nelder-mead", "least-squares")
JACOBIANS = ("sensitivities", "finite-differences")
OBJECTIVES = ("radial", "p3d")
BOUNDARIES = ("natural", "rest")


@dataclass(frozen=True)
class PlanSettings:
    """Everything that defines a compensation problem and its solver.

    drives: which drives get a correction, by URDF joint name (the paper: theta2 only); empty:
      the robot's first three drives in chain order (:func:`corrected_drives`; the paper arm:
      theta1, theta2, theta3 -- the arm, not the wrist).
    knots: n3, the number of free decisive values per corrected drive.
    boundary: ``natural`` (paper: Delta alpha(t0) = 0 pinned, knots at j t_k / n3, j = 1..n3, free
      end slopes; published blended to rest, see ``blend_time``) or ``rest`` (quintic spline,
      values at j t_k / (n3 - 1), j = 0..n3-1, all free, zero rate and acceleration at t0 and
      t_k: starts and ends at rest, the start value pre-compensates the sag).
    objective: ``radial`` (eq. 8) or ``p3d`` (mean squared 3D distance of P from the rigid path).
    residual_time: seconds after t_k, with the drives at rest, over which the distance of P from
      its rest position is integrated too (the residual vibration); 0 in the paper.
    residual_weight: weight of that residual window relative to the motion window.
    approach_time: seconds before the motion (``boundary="rest"`` only) in which the corrections
      may already move the arm, from rest at the nominal start pose (Delta alpha = 0 pinned there)
      to a pre-compensated start; the trajectory then begins where the arm rests, and the
      objective starts with the motion. With 0 and ``rest`` the start value is free instead (the
      arm must already rest at the corrected start).
    limits: drive velocity/acceleration limits, enforced by a penalty and checked at the end.
    jacobian: least squares' Jacobian: ``sensitivities`` (exact, forward sensitivities through
      the integrator, :meth:`Problem.jacobian`: one pass instead of one simulation per value)
      or ``finite-differences`` (one simulation per value, in ``workers`` threads; also used
      for the linear variant, which the sensitivities do not cover).
    step: integrator step during the optimisation (s); None: the manipulator config's.
    robust_power: p of the robust mode's p-norm over the other models' residual vibration
      (:class:`Ensemble`; 1: their mean, larger: nearer the worst case). The mean is the
      default: with n3 = 20 it left every model less vibration than p = 4 (docs/planner.md).
    robust_weight: w, the weight of that p-norm relative to the nominal model's objective,
      F = |r_0|^2 + w M_p(E) (:class:`Ensemble`). 1: the other models together weigh as much
      as the nominal model's own vibration, which the nominal path error (the larger part of
      |r_0|^2, and one no plan can take out of the other models) then outweighs; the
      ``robust`` preset's w = 7 N weighs each of its N models 7x the nominal's vibration.
    tangent_interval: seconds between the steps at which the sensitivities linearise the
      integrator's step (interpolated linearly in between; 0: at every step, the exact
      Jacobian of the discrete map). 40 ms changes the Jacobians by < 1e-4 (relative) at a
      third of the cost.
    blend_time: with ``natural``, the seconds at each end over which the published trajectory
      replaces the spline by the quintic that brings its rate and acceleration to zero.
    """

    method: str = "least-squares"
    drives: tuple[str, ...] = ()
    knots: int = 8
    boundary: str = "rest"
    objective: str = "p3d"
    residual_time: float = 2.0
    residual_weight: float = 10.0
    approach_time: float = 0.0
    max_evaluations: int = 2000
    tolerance: float = 1e-6  # relative change of F that ends the search
    x_tolerance: float = 1e-5  # rad, simplex size (Nelder-Mead) / step (least squares)
    limits: Limits = field(default_factory=Limits)
    jacobian: str = "sensitivities"
    step: float | None = None
    tangent_interval: float = 0.04
    robust_power: float = 1.0
    robust_weight: float = 1.0
    workers: int = 2
    sample_rate: float = 100.0  # Hz, of the published trajectory
    blend_time: float = 0.25  # s, natural spline brought to rest at both ends for publishing

    def __post_init__(self) -> None:
        checks = [
            (self.method in METHODS, "method", f"one of {list(METHODS)}"),
            (self.jacobian in JACOBIANS, "jacobian", f"one of {list(JACOBIANS)}"),
            (self.objective in OBJECTIVES, "objective", f"one of {list(OBJECTIVES)}"),
            (self.boundary in BOUNDARIES, "boundary", f"one of {list(BOUNDARIES)}"),
            (isinstance(self.drives, tuple) and len(set(self.drives)) == len(self.drives),
             "drives", "distinct URDF joint names (empty: the robot's first three drives)"),
            (isinstance(self.knots, int) and self.knots >= 2, "knots", "an integer n3 >= 2"),
            (self.residual_time >= 0, "residual_time", ">= 0 s"),
            (self.approach_time >= 0 and (self.approach_time == 0 or self.boundary == "rest"),
             "approach_time", ">= 0 s, and 0 unless boundary is 'rest'"),
            (self.max_evaluations >= 1, "max_evaluations", ">= 1"),
            (self.step is None or self.step > 0, "step", "> 0 s"),
            (self.tangent_interval >= 0, "tangent_interval", ">= 0 s"),
            (self.robust_power >= 1, "robust_power", ">= 1"),
            (self.robust_weight > 0, "robust_weight", "> 0"),
            (self.sample_rate > 0, "sample_rate", "> 0 Hz"),
            (self.blend_time > 0, "blend_time", "> 0 s"),
        ]
        for ok, name, need in checks:
            if not ok:
                raise ConfigError(f"plan.{name}: {getattr(self, name)!r} must be {need}")


def settings_to_dict(settings: PlanSettings) -> dict[str, Any]:
    """PlanSettings as plain data (JSON has no infinity: an unlimited drive is null);
    :func:`settings_from_dict` is the inverse."""
    s = asdict(settings)
    s["limits"] = {k: [None if math.isinf(x) else float(x) for x in v]
                   for k, v in s["limits"].items()}
    return s


def settings_from_dict(data: Mapping[str, Any]) -> PlanSettings:
    """PlanSettings from :func:`settings_to_dict`'s data (fields this version does not know
    are ignored)."""
    d = dict(data)
    lim = d.pop("limits")
    unlimited = lambda v: tuple(math.inf if x is None else float(x) for x in v)
    known = {f.name for f in fields(PlanSettings)}
    d = {k: v for k, v in d.items() if k in known}
    d["drives"] = tuple(d["drives"])
    return PlanSettings(**d, limits=Limits(unlimited(lim["velocity"]),
                                           unlimited(lim["acceleration"])))


def corrected_drives(model: RfeModel, settings: PlanSettings) -> tuple[str, ...]:
    """The drives ``settings`` corrects on ``model`` (URDF joint names, as given; empty
    ``settings.drives``: the model's first three drives in chain order). Raises
    :class:`ConfigError` naming the drives the robot does not have."""
    names = tuple(model.drive_names)
    drives = settings.drives or names[:3]
    unknown = [d for d in drives if d not in names]
    if unknown:
        raise ConfigError(f"plan.drives: {unknown} are not drives of this robot; name some of "
                          f"{list(names)} (e.g. --drives {','.join(names[:3])})")
    return tuple(drives)


PAPER = PlanSettings(method="nelder-mead", drives=("theta2",), knots=5, boundary="natural",
                     objective="radial", residual_time=0.0, step=0.02)
"""The paper's formulation (section 3); use ``replace(PAPER, knots=7)`` for the 180-degree case.
The search simulates at h = 20 ms (the objective has no residual window, whose vibration a coarse
step would misjudge): decisive values within 0.002 deg of a search at 5 ms and the published
figures the same to 4 digits (they are scored step-converged from 5 ms, :func:`step_converged`),
in 0.55 of the time (225 evaluations of 251 steps against 197 of 1001; 10 ms: 197 of 501)."""


@dataclass
class PlanResult:
    """Outcome of :func:`plan`.

    objective_before/after, metrics_before/after: executing the published nominal / compensated
    trajectory, step-converged (:func:`step_converged`; ``metrics[...]["step_s"]`` is the step).
    search_objective: the optimiser's final objective on its own grid; search_time: seconds of
    optimisation (wall_time includes the scoring). optimised_metrics: the optimised spline
    itself, step-converged (differs from metrics_after only for the paper's natural spline,
    which is blended to rest for publishing). nominal, executed: the step-converged simulations
    of the published trajectories; compensated: the optimised spline on the search's grid (the
    paper's figures).
    """

    settings: PlanSettings
    objective_before: float
    objective_after: float
    evaluations: int
    wall_time: float
    search_time: float
    search_objective: float
    knot_times: np.ndarray
    decisive_values: dict[str, np.ndarray]  # rad, per corrected drive
    metrics_before: dict[str, float]
    metrics_after: dict[str, float]
    optimised_metrics: dict[str, float]
    nominal: Simulation
    compensated: Simulation
    executed: Simulation
    trajectory: JointTrajectory
    nominal_trajectory: JointTrajectory
    history: list[tuple[int, float, float]]  # (evaluation, objective, elapsed s)
    search_cpu_time: float = float("nan")

    @property
    def reduction(self) -> float:
        """Relative reduction of the objective, 1 - F_after / F_before."""
        return 1.0 - self.objective_after / self.objective_before

    def summary(self) -> dict:
        return {
            "objective": self.settings.objective,
            "objective_before": self.objective_before,
            "objective_after": self.objective_after,
            "reduction_percent": 100.0 * self.reduction,
            "evaluations": self.evaluations,
            "wall_time_s": self.wall_time,
            "search_time_s": self.search_time,
            "search_cpu_time_s": self.search_cpu_time,
            "search_objective": self.search_objective,
            "scoring": "objective and metrics of the published trajectories, executed with "
                       "quintic interpolation and a step-converged integrator (step_s)",
            "method": self.settings.method,
            "settings": settings_to_dict(self.settings),
            "knot_times_s": self.knot_times.tolist(),
            "decisive_values_deg": {d: np.degrees(v).tolist() for d, v in self.decisive_values.items()},
            "metrics_before": self.metrics_before,
            "metrics_after": self.metrics_after,
            "optimised_metrics": self.optimised_metrics,
        }


class NaturalCubicSpline:
    """The interpolating cubic spline with zero second derivative at both ends (the paper's
    spline, fig. 7), for values of shape (len(nodes), m): the C2 piecewise cubic whose second
    derivatives M at the nodes solve the tridiagonal system of continuity of the slope,
    h_{i-1} M_{i-1} + 2 (h_{i-1} + h_i) M_i + h_i M_{i+1} = 6 (s_i - s_{i-1}), M_0 = M_n = 0
    (s: the chords' slopes). Written out in numpy because ``scipy.interpolate`` alone costs
    about 0.3 s of every planner start; outside the nodes it extends its end cubics, as scipy's
    ``CubicSpline(..., bc_type="natural")`` does (the test compares the two)."""

    def __init__(self, nodes: np.ndarray, values: np.ndarray) -> None:
        x = np.asarray(nodes, dtype=float)
        y = np.asarray(values, dtype=float)
        if x.ndim != 1 or x.size < 2 or np.any(np.diff(x) <= 0):
            raise ValueError("nodes: at least two, strictly increasing")
        if y.shape[0] != x.size:
            raise ValueError(f"values: {y.shape[0]} rows for {x.size} nodes")
        h = np.diff(x)
        chord = np.diff(y, axis=0) / h.reshape(-1, *([1] * (y.ndim - 1)))
        M = np.zeros_like(y)
        if x.size > 2:
            T = (np.diag(2.0 * (h[:-1] + h[1:])) + np.diag(h[1:-1], 1) + np.diag(h[1:-1], -1))
            M[1:-1] = np.linalg.solve(T, 6.0 * (chord[1:] - chord[:-1]))
        self.x, self.y, self.h, self.M = x, y, h, M

    def __call__(self, t: np.ndarray | float, nu: int = 0) -> np.ndarray:
        """The spline (``nu`` = 0), its first or second derivative at ``t``."""
        t = np.asarray(t, dtype=float)
        i = np.clip(np.searchsorted(self.x, t, side="right") - 1, 0, self.x.size - 2)
        shape = t.shape + (1,) * (self.y.ndim - 1)
        h = self.h[i].reshape(shape)
        a = (self.x[i + 1].reshape(shape) - t.reshape(shape)) / h  # 1 at node i, 0 at node i+1
        b = 1.0 - a
        y0, y1, m0, m1 = self.y[i], self.y[i + 1], self.M[i], self.M[i + 1]
        if nu == 0:
            return a * y0 + b * y1 + h * h / 6.0 * ((a**3 - a) * m0 + (b**3 - b) * m1)
        if nu == 1:
            return (y1 - y0) / h + h / 6.0 * ((1.0 - 3.0 * a * a) * m0 + (3.0 * b * b - 1.0) * m1)
        if nu == 2:
            return a * m0 + b * m1
        raise ValueError(f"nu: {nu} is not 0, 1 or 2")


def spline_basis(nodes: np.ndarray, t: np.ndarray, boundary: str, blend: float = 0.0,
                 ) -> np.ndarray:
    """Basis of the correction spline Delta alpha (eq. 9, fig. 7) through values at ``nodes``,
    evaluated on the times ``t``: an array B of shape (3, len(t), len(nodes)) with
    Delta alpha^(d)(t) = B[d] @ values for d = 0, 1, 2 (value, rate, acceleration).

    ``natural``: the paper's cubic spline with free end slopes (second derivative zero at the
    ends; the rate jumps at the ends). ``rest``: the quintic spline with zero rate **and**
    acceleration at both ends (C4 inside), so the corrected drive starts and stops with bounded
    jerk and no jump of velocity or acceleration. ``blend`` > 0 (natural only) brings the
    natural spline to rest at both ends: over the first and the last ``blend`` seconds it is
    replaced by the quintic polynomial that joins its value, rate and acceleration there to
    zero rate and acceleration at the end (the start keeps its value, zero at a pinned t0).
    Outside [nodes[0], nodes[-1]] the correction holds its end value. Interpolation is linear in
    the values, so B is computed once per grid: the corrections, and their derivatives with
    respect to the decisive values, are matrix products.
    """
    nodes = np.asarray(nodes, dtype=float)
    t = np.asarray(t, dtype=float)
    eye = np.eye(nodes.size)
    if boundary == "natural":
        spline = NaturalCubicSpline(nodes, eye)
    elif boundary == "rest":
        from scipy.interpolate import make_interp_spline  # ~0.3 s to import: only where used

        rest = [(1, np.zeros(nodes.size)), (2, np.zeros(nodes.size))]  # zero rate, acceleration
        spline = make_interp_spline(nodes, eye, k=5, bc_type=(rest, rest))
    else:
        raise ValueError(f"boundary: {boundary!r} is not one of {list(BOUNDARIES)}")
    tc = np.clip(t, nodes[0], nodes[-1])
    inside = ((t >= nodes[0]) & (t <= nodes[-1]))[:, None]
    B = np.stack([spline(tc), np.where(inside, spline(tc, 1), 0.0),
                  np.where(inside, spline(tc, 2), 0.0)])
    if blend > 0:
        t0, t1 = nodes[0], nodes[-1]
        for a, b, at_start in ((t0, t0 + blend, True), (t1 - blend, t1, False)):
            seg = (tc >= a) & (tc <= b)
            if not seg.any():
                continue
            inner = b if at_start else a
            state = np.stack([spline(inner, d) for d in range(3)])  # (3, n) at the inner end
            end = np.stack([spline(a if at_start else b), np.zeros(nodes.size),
                            np.zeros(nodes.size)])
            s0, s1 = (end, state) if at_start else (state, end)
            B[:, seg] = _quintic_hermite((tc[seg] - a) / blend, blend, s0, s1)
            B[1:, seg & ~inside[:, 0]] = 0.0
    return B


def _quintic_hermite(s: np.ndarray, h: float, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Value, rate, acceleration (3, len(s), n) of the quintic on [0, h] (s = time / h) with the
    value, rate and acceleration ``start`` (3, n) at s = 0 and ``end`` at s = 1 (the polynomial
    of :func:`flexarm_ros.planner.trajectory.sample`)."""
    s = s[:, None]
    p0, v0, a0 = start[0], h * start[1], h * h * start[2]
    p1, v1, a1 = end[0], h * end[1], h * h * end[2]
    dp = p1 - p0
    c3 = 10 * dp - 6 * v0 - 4 * v1 - 1.5 * a0 + 0.5 * a1
    c4 = -15 * dp + 8 * v0 + 7 * v1 + 1.5 * a0 - a1
    c5 = 6 * dp - 3 * v0 - 3 * v1 - 0.5 * a0 + 0.5 * a1
    pos = p0 + s * (v0 + s * (0.5 * a0 + s * (c3 + s * (c4 + s * c5))))
    vel = (v0 + s * (a0 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))) / h
    acc = (a0 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))) / h**2
    return np.stack([pos, vel, acc])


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
        self.theta0, self.theta0_d, self.theta0_dd = nominal_drives(motion, self.t - self.ta,
                                                                    self.drive_names)
        self.columns = [self.drive_names.index(d) for d in corrected_drives(model, settings)]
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
        # trapezoid weights of the motion window [ta, ta + t_k] and of the residual window
        # [ta + t_k, end], each summing to its length, / t_k (the node at ta + t_k is in both)
        self.motion_mask = (self.t >= self.ta - 1e-9) & (self.t <= self.t_end + 1e-9)
        self.residual_mask = ((self.t >= self.t_end - 1e-9) if settings.residual_time > 0
                              else np.zeros_like(self.motion_mask))
        self.motion_weights = _trapezoid(self.t[self.motion_mask]) / self.tk
        self.residual_weights = _trapezoid(self.t[self.residual_mask]) / self.tk
        self._lock = threading.Lock()
        self._phi0: dict[bytes, np.ndarray] = {}
        self._rest: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
        self.evaluations = 0
        self.history: list[tuple[int, float, float]] = []
        self.start = time.perf_counter()

    # --- decision vector -> drive arrays
    def _basis(self, t: np.ndarray, boundary: str, blend: float = 0.0) -> np.ndarray:
        """The spline basis on ``t`` for the free values (without the pinned zero)."""
        B = spline_basis(self.nodes, t, boundary, blend)
        return B[:, :, 1:] if self.pinned else B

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
        key = theta.tobytes()
        with self._lock:
            phi0 = self._phi0.get(key)
        if phi0 is None:
            phi0 = static_equilibrium(self.model, theta)
            with self._lock:
                phi0 = self._phi0.setdefault(key, phi0)
        return phi0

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
        n = int(np.floor(self.t_end * rate + 1e-9))
        t = np.arange(n + 1) / rate
        if self.t_end - t[-1] > 1e-9:
            t = np.append(t, self.t_end)
        th, th_d, th_dd = nominal_drives(self.motion, t - self.ta, self.drive_names)
        blend = 0.0 if as_optimised or self.settings.boundary == "rest" else self.settings.blend_time
        c, cd, cdd = self.corrections(x, self._basis(t, self.settings.boundary, blend))
        eff = np.zeros_like(th) if efforts is None else efforts(t)
        return JointTrajectory(t, th + c, th_d + cd, th_dd + cdd, eff, self.drive_names)

    def execute(self, traj: JointTrajectory, *, moments: bool = True) -> Simulation:
        """Simulate the arm executing ``traj`` on this problem's grid: between samples the
        quintic Hermite polynomials joint_trajectory_controller uses, after the last sample at
        rest there; from the static equilibrium at the first sample."""
        pos, vel, acc, _ = sample(traj, self.t)
        after = self.t > traj.duration + 1e-12
        vel[after] = 0.0
        acc[after] = 0.0
        return simulate_drives(self.model, self.t, pos, vel, acc,
                               phi0=self.start_equilibrium(pos[0]), moments=moments)

    # --- errors
    def rest_state(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """P and the deflection of the end of link 3 at rest in static equilibrium at the drive
        angles ``theta`` (cached): what the arm settles to after the motion."""
        key = theta.tobytes()
        with self._lock:
            found = self._rest.get(key)
        if found is None:
            from flexarm_ros.model.dynamics import points

            q = np.zeros(self.model.nq)
            q[self.model.drive_index] = theta
            q0 = q.copy()
            q[self.model.flex_index] = static_equilibrium(self.model, theta)
            pts, pts0 = points(self.model, q), points(self.model, q0)
            defl = pts["R3"].T @ (pts["tip"] - pts0["tip"])
            with self._lock:
                found = self._rest.setdefault(key, (pts["P"], defl))
        return found

    def errors(self, sim: Simulation) -> np.ndarray:
        """Weighted error vector e with sum(e^2) = F: eq. 8 (radial) or its 3D form over
        [ta, ta + t_k] (trapezoid rule); then, over the residual window after the motion, the
        distance of P from where it settles at rest, i.e. the residual vibration (for a given
        :class:`Reference`: from the path's end, where P must settle), weighted by
        ``residual_weight``."""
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
        return np.concatenate(e)

    @property
    def vibration_rows(self) -> slice:
        """The entries of :meth:`residual_vector` (and rows of :meth:`jacobian`) of the residual
        window: the residual vibration after the motion."""
        per = 1 if self.settings.objective == "radial" else 3
        start = per * int(self.motion_mask.sum())
        return slice(start, start + per * int(self.residual_mask.sum()))

    def limit_penalty(self, sim: Simulation) -> np.ndarray:
        """Violations of the velocity/acceleration limits by the simulated drives, scaled to
        dominate F when violated."""
        lim = self.settings.limits
        if lim.unlimited:
            return np.zeros(0)
        vel, acc = lim.per_drive(self.drive_names)
        ev = np.maximum(np.abs(sim.theta_d) - vel, 0.0).max(axis=0)
        ea = np.maximum(np.abs(sim.theta_dd) - acc, 0.0).max(axis=0)
        return 10.0 * np.r_[ev, ea]

    def residual_vector(self, sim: Simulation) -> np.ndarray:
        """Errors and limit penalties: the objective is its squared norm."""
        r = np.r_[self.errors(sim), self.limit_penalty(sim)]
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
        self._record(float(r @ r))
        return r

    def objective(self, x: np.ndarray) -> float:
        r = self.residuals(x)
        return float(r @ r)

    def _record(self, f: float) -> None:
        with self._lock:
            self.evaluations += 1
            best = min(f, self.history[-1][1]) if self.history else f
            self.history.append((self.evaluations, best, time.perf_counter() - self.start))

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
                dtarget = self._equilibrium_derivative(sim.theta[-1], self._rest_P) @ U[-1, 0]
                if radial:
                    rt = np.hypot(*target[:2])
                    d_rt = (target[0] * dtarget[0] + target[1] * dtarget[1]) / rt
                    rows.append(sr[:, None] * (d_radius(sim.P[r], dP[r]) - d_rt[None, :]))
                else:
                    rows.append((sr[:, None, None] * (dP[r] - dtarget[None])).reshape(-1, m))
        lim = self.settings.limits
        if not lim.unlimited:
            pen = np.zeros((2, len(self.drive_names), m))
            for d, (values, limit) in enumerate(zip((sim.theta_d, sim.theta_dd),
                                                    lim.per_drive(self.drive_names))):
                excess = np.abs(values) - limit
                for c, col in enumerate(self.columns):
                    k = int(np.argmax(excess[:, col]))
                    if excess[k, col] > 0:
                        pen[d, col] = 10.0 * np.sign(values[k, col]) * U[k, 1 + d, c]
            rows.append(pen.reshape(-1, m))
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

    def _rest_P(self, theta: np.ndarray) -> np.ndarray:
        """P at rest in static equilibrium at the drive angles ``theta`` (uncached)."""
        from flexarm_ros.model.dynamics import points

        q = np.zeros(self.model.nq)
        q[self.model.drive_index] = theta
        q[self.model.flex_index] = static_equilibrium(self.model, theta)
        return points(self.model, q)["P"]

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
        """The paper's F (eq. 8), the RMS 3D error over [0, t_k]; after the motion ends
        (``motion_end``, default t_k) the peak residual deflection of the end of link 3 about its
        static equilibrium at the final pose, the peak vibration of P about its rest position
        there, and the distance of that rest position from the path's end; SI units."""
        m = self.motion_mask
        w = self.motion_weights
        radial = np.hypot(sim.P[m, 0], sim.P[m, 1]) - self.r_path[m]
        e3 = np.linalg.norm(sim.P[m] - self.P_path[m], axis=1)
        out = {
            "F_paper_m2": float(np.sum(w * radial**2)),
            "rms_3d_error_m": float(np.sqrt(np.sum(w * e3**2) / np.sum(w))),
            "max_3d_error_m": float(e3.max()),
            "max_radial_error_m": float(np.abs(radial).max()),
        }
        after = self.t > (self.t_end if motion_end is None else motion_end) + 1e-12
        if after.any():
            P_rest, d_rest = self.rest_state(sim.theta[-1])
            out["peak_residual_deflection_m"] = float(
                np.linalg.norm(sim.tip_deflection[after] - d_rest, axis=1).max())
            out["peak_residual_P_vibration_m"] = float(
                np.linalg.norm(sim.P[after] - P_rest, axis=1).max())
            out["final_P_offset_m"] = float(np.linalg.norm(P_rest - self.P_path[-1]))
        return out


def _trapezoid(t: np.ndarray) -> np.ndarray:
    """Trapezoid-rule weights on the nodes ``t``: they sum to t[-1] - t[0]."""
    w = np.zeros_like(t)
    if t.size > 1:
        dt = np.diff(t)
        w[:-1] += dt / 2
        w[1:] += dt / 2
    return w


def rigid_model(model: RfeModel) -> RfeModel:
    """The same arm with a rigid link 3 (n = 0): the desired path of eq. 7."""
    return build_model(replace(model.config, flexible=replace(model.config.flexible, n=0)))


CONVERGED_KEYS = ("objective", "F_paper_m2", "rms_3d_error_m", "peak_residual_deflection_m")


def step_converged(model: RfeModel, motion: Motion | Reference, settings: PlanSettings,
                   traj: JointTrajectory, *, step: float | None = None, rtol: float = 0.01,
                   min_step: float = 2.5e-4, rigid: RfeModel | None = None,
                   motion_end: float | None = None) -> tuple[dict[str, float], Simulation]:
    """Objective and metrics of executing the published trajectory ``traj`` (see
    :meth:`Problem.execute`), with the integrator step halved from ``step`` (default: the
    search's or the manipulator config's, the finer: a coarse search step must not make the
    scoring coarser) until none of :data:`CONVERGED_KEYS` changes by more than ``rtol`` (relative), or
    the step reaches ``min_step``. Returns the metrics of the finest run, with its
    ``objective``, ``step_s`` and ``step_change`` (the largest relative change of the last
    halving), and that run's simulation (with drive moments). ``motion_end``: where the
    residual metrics start (default ta + t_k; see :meth:`Problem.metrics`)."""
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
            m["step_change"] = max(abs(m[k] - prev[k]) / max(abs(m[k]), 1e-300)
                                   for k in CONVERGED_KEYS if k in m)
            if m["step_change"] <= rtol or h / 2 < min_step * (1 - 1e-9):
                return m, sim
        prev, h = m, h / 2


def _fd_jacobian(problem: Problem, x: np.ndarray, f0: np.ndarray, workers: int) -> np.ndarray:
    """Forward-difference Jacobian, one simulation per column, run in ``workers`` threads."""
    h = 1e-6
    def column(k: int) -> np.ndarray:
        e = x.copy()
        e[k] += h
        return (problem.residuals(e) - f0) / h
    if workers > 1:
        with ThreadPoolExecutor(workers) as pool:
            cols = list(pool.map(column, range(x.size)))
    else:
        cols = [column(k) for k in range(x.size)]
    return np.column_stack(cols)


def lifting_drives(model: RfeModel, theta: np.ndarray, columns: list[int],
                   count: int = 2) -> list[int]:
    """Of the drive columns ``columns``, the (at most) ``count`` revolute drives carrying the
    largest gravity moment |G_d| (eq. 5 at rest, flexible coordinates in static equilibrium)
    at the drive angles ``theta``, in the order of ``columns``: the drives that hold the arm up
    against gravity, so their offsets can lift a sagging P back onto the rigid path (two of
    them match P's radius and height). A drive about the vertical (the paper's theta1) carries
    none. For the paper arm and drives theta1-theta3: theta2 and theta3."""
    from flexarm_ros.model.dynamics import gravity_forces

    q = np.zeros(model.nq)
    q[model.drive_index] = theta
    q[model.flex_index] = static_equilibrium(model, theta)
    moment = np.abs(gravity_forces(model, q)[model.drive_index])
    prismatic = set(model.prismatic_drives)
    revolute = [c for c in columns if model.drive_names[c] not in prismatic]
    floor = 1e-6 * max((moment[c] for c in revolute), default=0.0)
    carrying = [c for c in revolute if moment[c] > floor]
    chosen = set(sorted(carrying, key=lambda c: -moment[c])[:count])
    return [c for c in columns if c in chosen]


def initial_guess(problem: Problem) -> np.ndarray:
    """Zero corrections, except that with ``boundary="rest"`` the knot values of the corrected
    drives that hold the arm against gravity (:func:`lifting_drives` at the start pose; the
    paper arm: theta2 and theta3) start from the static pre-compensation: the offsets that put
    P on the rigid path at rest (at the start and the end of the motion, interpolated linearly
    between; during an approach they ramp up from zero)."""
    x = np.zeros(problem.size)
    s = problem.settings
    if s.boundary != "rest":
        return x
    from flexarm_ros.planner.statics import static_compensation

    start = np.searchsorted(problem.t, problem.ta)
    cols = lifting_drives(problem.model, problem.theta0[start], problem.columns)
    if not cols:
        return x
    names = [problem.drive_names[c] for c in cols]
    ends = [static_compensation(problem.model, problem.theta0[k], names) for k in (start, -1)]
    n3 = s.knots
    tk, ta = problem.tk, problem.ta
    frac = np.clip((problem.knot_times - ta) / tk, 0.0, 1.0)
    ramp = np.clip(problem.knot_times / ta, 0.0, 1.0) if ta > 0 else np.ones(n3)
    for i, c in enumerate(cols):
        k = problem.columns.index(c)
        x[k * n3:(k + 1) * n3] = ramp * ((1 - frac) * ends[0][i] + frac * ends[1][i])
    return x


def pnorm_weights(E: np.ndarray, power: float) -> tuple[np.ndarray, np.ndarray]:
    """c_i = dF/dE_i of the p-norm F = ((1/N) sum_j E_j^p)^(1/p) of the energies E (N,), and
    dc_i/dE_j (N, N). sum_i c_i E_i = F (F is homogeneous of degree 1), so least squares
    minimises F through the rows sqrt(c_i) r_i (E_i = |r_i|^2). p = 1: c = 1/N, the mean."""
    N = E.size
    scale = float(E.max())
    if not scale > 0:
        return np.full(N, 1.0 / N), np.zeros((N, N))
    e = E / scale  # c is homogeneous of degree 0: computed on E / max E
    M = float(np.mean(e**power))
    k = M ** (-(power - 1.0) / power) / N
    c = k * e ** (power - 1.0)
    dc = (power - 1.0) * k * (np.diag(e ** (power - 2.0))
                              - np.outer(e ** (power - 1.0), e ** (power - 1.0)) / (N * M))
    return c, dc / scale


class Ensemble:
    """The robust objective: the nominal problem's objective plus w times the p-norm, over
    further models of the arm, of their residual vibration energies E_i = |r_i,vib(x)|^2 (the
    residual-window part of their objective: P's distance from where *that* model settles),

        F = |r_0(x)|^2 + w ((1/N) sum_i E_i^p)^(1/p),

    as one stacked residual vector for least squares (rows sqrt(c_i) r_i,vib, c_i =
    dF/dE_i = w x :func:`pnorm_weights`; the Jacobian includes the change of c_i, so it is
    exact).
    p = 1 is the mean over the models; larger p weights the worst ones more (p -> inf: the
    worst case, minimax). The path error is left to the nominal model: a payload or a stiffness
    error moves the static sag, which no trajectory planned without knowing it can take out,
    and would otherwise dominate. The models' simulations and Jacobians run in ``workers``
    threads."""

    def __init__(self, problems: list[Problem], workers: int = 2, power: float = 1.0,
                 weight: float = 1.0) -> None:
        self.problems = problems
        self.power = float(power)
        self.weight = float(weight)
        self.workers = max(1, min(workers, len(problems)))

    def _map(self, fun: Callable, items: list) -> list:
        if self.workers == 1 or len(items) == 1:
            return [fun(i) for i in items]
        with ThreadPoolExecutor(self.workers) as pool:
            return list(pool.map(fun, items))

    def simulate(self, x: np.ndarray) -> list[Simulation]:
        return self._map(lambda p: p.simulate(x), self.problems)

    def _vibrations(self, sims: list[Simulation]) -> list[np.ndarray]:
        return [p.residual_vector(s)[p.vibration_rows] for p, s in zip(self.problems[1:], sims[1:])]

    def _weights(self, r: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """c_i = dF/dE_i and dc_i/dE_j of the weighted p-norm term."""
        c, dc = pnorm_weights(np.array([v @ v for v in r]), self.power)
        return self.weight * c, self.weight * dc

    def residual_vector(self, sims: list[Simulation]) -> np.ndarray:
        r = self._vibrations(sims)
        c, _ = self._weights(r)
        return np.concatenate([self.problems[0].residual_vector(sims[0])]
                              + [math.sqrt(ci) * v for ci, v in zip(c, r)])

    def jacobian(self, x: np.ndarray, sims: list[Simulation]) -> np.ndarray:
        J = self._map(lambda ps: ps[0].jacobian(x, ps[1]), list(zip(self.problems, sims)))
        r = self._vibrations(sims)
        Jv = [j[p.vibration_rows] for p, j in zip(self.problems[1:], J[1:])]
        c, dc = self._weights(r)
        grad_c = dc @ np.stack([2.0 * j.T @ v for j, v in zip(Jv, r)])  # (N, m): dc_i/dx
        rows = [J[0]]
        for ci, gi, v, j in zip(c, grad_c, r, Jv):
            s = math.sqrt(max(ci, 1e-300))
            rows.append(s * j + np.outer(v, gi / (2.0 * s)))
        return np.vstack(rows)


INITIAL_SIMPLEX_STEP = math.radians(0.5)
"""rad: the edge of Nelder-Mead's initial simplex from a cold start (on every decisive value)."""


def plan(model: RfeModel, motion: Motion | Reference, settings: PlanSettings = PAPER, *,
         progress: Callable[[int, float, float], None] | None = None,
         initial: Callable[[Problem], np.ndarray] | None = None,
         initial_step: float = INITIAL_SIMPLEX_STEP,
         robust: tuple[RfeModel, ...] = ()) -> PlanResult:
    """Solve the compensation problem (see the module docstring) and score what is published.

    The objective and metrics of the result (``objective_before/after``, ``metrics_before/after``)
    are those of executing the published trajectories (nominal and compensated, as sampled at
    ``sample_rate`` and interpolated like joint_trajectory_controller) with a step-converged
    integrator (:func:`step_converged`), not the search's figures; ``search_objective`` is the
    optimiser's own final value on its grid, and ``optimised_metrics`` scores the optimised
    spline itself (for the paper's natural spline: the reproduction, before it is blended to
    rest). ``progress(evaluation, best objective, elapsed s)`` is called about once a second.
    ``initial(problem)`` gives the starting decision vector (default :func:`initial_guess`);
    ``initial_step`` (rad) is the edge of Nelder-Mead's initial simplex on every decisive value:
    a warm start that knows how far it is from the optimum (a learned prediction) starts with
    a smaller simplex and has less to shrink.
    ``robust``: further models of the arm (see :mod:`flexarm_ros.planner.robust`); the search
    then also minimises their residual vibration (the p-norm ``robust_power`` weighted
    ``robust_weight``: :class:`Ensemble`; needs a residual window); the result is scored on
    ``model``."""
    start, cpu_start = time.perf_counter(), time.process_time()
    if isinstance(motion, Motion):
        model = model_for(model, motion)  # the motion's own payload, as the simulator runs it
    settings = replace(settings, drives=corrected_drives(model, settings))
    rigid = rigid_model(model)
    problem = Problem(model, motion, settings, rigid=rigid)
    ensemble = Ensemble([problem] + [Problem(m, motion, settings, rigid=rigid) for m in robust],
                        settings.workers, settings.robust_power,
                        settings.robust_weight) if robust else None
    last = [0.0]

    def report() -> None:
        if progress and problem.history and time.perf_counter() - last[0] > 1.0:
            last[0] = time.perf_counter()
            progress(*problem.history[-1])

    x0 = (initial or initial_guess)(problem)
    zero = np.zeros(problem.size)
    if settings.method == "nelder-mead":
        # the objective's scale for Nelder-Mead's tolerance (least squares needs no simulation
        # of the uncorrected motion: its tolerances are relative)
        f_scale = float(np.sum(problem.residual_vector(problem.simulate(zero)) ** 2))
        def fun(x: np.ndarray) -> float:
            if ensemble is None:
                f = problem.objective(x)
            else:
                r = ensemble.residual_vector(ensemble.simulate(x))
                f = float(r @ r)
                problem._record(f)
            report()
            return f
        simplex = np.vstack([x0] + [x0 + initial_step * np.eye(problem.size)[k]
                                    for k in range(problem.size)])
        x = nelder_mead(fun, simplex, xatol=settings.x_tolerance,
                        fatol=settings.tolerance * f_scale,
                        max_evaluations=settings.max_evaluations).x
    else:
        latest: dict[bytes, tuple[np.ndarray, Simulation | list[Simulation]]] = {}

        def fun_r(x: np.ndarray) -> np.ndarray:
            if ensemble is None:
                sim = problem.simulate(x)
                r = problem.residual_vector(sim)
            else:
                sim = ensemble.simulate(x)
                r = ensemble.residual_vector(sim)
            problem._record(float(r @ r))
            latest.clear()
            latest[x.tobytes()] = (r, sim)
            report()
            return r

        def jac(x: np.ndarray) -> np.ndarray:
            # least_squares has just evaluated fun_r at this x: reuse it as the base point
            if x.tobytes() not in latest:
                fun_r(x)
            f0, sim = latest[x.tobytes()]
            if ensemble is not None:
                J = ensemble.jacobian(x, sim)
            elif settings.jacobian == "sensitivities" and sim.variant == "nonlinear":
                J = problem.jacobian(x, sim)
            else:
                J = _fd_jacobian(problem, x, f0, settings.workers)
            report()
            return J
        from scipy.optimize import least_squares  # ~0.3 s to import: not for Nelder-Mead

        res = least_squares(fun_r, x0, jac=jac, method="trf", x_scale="jac",
                            ftol=settings.tolerance, xtol=settings.x_tolerance, gtol=1e-12,
                            max_nfev=max(1, settings.max_evaluations // (problem.size + 1)))
        x = res.x
    search_time = time.perf_counter() - start
    search_cpu_time = time.process_time() - cpu_start
    compensated = problem.simulate(x, moments=True)
    search_objective = float(np.sum(problem.residual_vector(compensated) ** 2))
    if progress and problem.history:
        progress(problem.evaluations, search_objective, time.perf_counter() - start)

    def published(values: np.ndarray) -> tuple[JointTrajectory, dict[str, float], Simulation]:
        traj = problem.trajectory(values)
        m, sim = step_converged(model, motion, settings, traj, rigid=rigid)
        moments = lambda t: np.column_stack([np.interp(t, sim.t, c) for c in sim.moments.T])
        return problem.trajectory(values, efforts=moments), m, sim

    nominal_traj, m_before, nominal = published(zero)
    traj, m_after, executed = published(x)
    if settings.boundary == "rest":
        optimised = m_after
    else:
        optimised = step_converged(model, motion, settings,
                                   problem.trajectory(x, as_optimised=True), rigid=rigid)[0]
    values = problem.decisive_values(x)
    return PlanResult(
        settings=settings, objective_before=m_before["objective"],
        objective_after=m_after["objective"], evaluations=problem.evaluations,
        wall_time=time.perf_counter() - start, search_time=search_time,
        search_objective=search_objective, knot_times=problem.knot_times,
        decisive_values=values, metrics_before=m_before, metrics_after=m_after,
        optimised_metrics=optimised, nominal=nominal, compensated=compensated,
        executed=executed, trajectory=traj, nominal_trajectory=nominal_traj,
        history=problem.history, search_cpu_time=search_cpu_time)


PRESETS: dict[str, PlanSettings] = {
    "paper": PAPER,
    "full": PlanSettings(knots=12, residual_weight=100.0, approach_time=2.0, tolerance=1e-4,
                         limits=Limits.uniform(velocity=2.0, acceleration=3.0), step=0.01,
                         tangent_interval=0.16),
}
"""Named formulations: ``paper`` (section 3 as published) and ``full`` (drives 1-3, n3 = 12, 3D
error, 2 s of residual vibration weighted 100, rest-to-rest from the resting pose with a 2 s
approach to the pre-compensated start, least squares stopped at a relative change of F of 1e-4
(1e-6 takes 1.8x the simulations for the same metrics to 3 digits), drive limits 2 rad/s and
3 rad/s^2 — the nominal 180-degree motion peaks at 1.26 rad/s and 0.79 rad/s^2; the search at
h = 10 ms, the published trajectory scored step-converged; the sensitivities linearised every
160 ms: Jacobians within ~1e-3, the same optimum to 4 digits, 20 % less search time), and
``robust``: ``full`` with n3 = 20, for the robust mode (``plan(..., robust=...)``,
``flexarm plan --preset robust``): with 12 knots per drive over 7 s (one per 0.64 s against the
first mode's 1 s period) the corrections cannot shape the motion near the mode frequency finely
enough to leave several models at rest (docs/planner.md; its figures were measured with the
linearisation every 40 ms, kept here), and the other models' vibration weighted
``robust_weight`` = 7 x their number (:data:`~flexarm_ros.planner.robust.ROBUST_SET`'s 12: 84),
each 7x the nominal's: with the mean alone (w = 1) the nominal path error outweighed them and
the plan left 1.7-4.9x its nominal residual at payloads of +-7 to +-20 %; with w = 7 N, at most
1.5x, its nominal residual itself lower, for 2 % more path error (docs/planner.md)."""
PRESETS["robust"] = replace(PRESETS["full"], knots=20, tangent_interval=0.04,
                            robust_weight=7.0 * len(ROBUST_SET))


def shaped_trajectory(model: RfeModel, motion: Motion, kind: str, settings: PlanSettings = PAPER,
                      ) -> tuple[JointTrajectory, PlanSettings, float, dict]:
    """The nominal motion input-shaped (``"zv"``/``"zvd"``) for the arm's first mode at the start
    pose: its trajectory (the shaped drive functions, exact, sampled at ``sample_rate``), the
    settings to score it with (the residual window stretched to cover the shaper's extra
    duration), the time its motion ends, and the shaper."""
    from flexarm_ros.planner.shaping import first_mode, shaper

    model = model_for(model, motion)  # the motion's own payload, as the simulator runs it
    names = tuple(model.drive_names)
    omega, zeta = first_mode(model, drive_arrays(motion, np.zeros(1), names)[0][0])
    times, amps = shaper(kind, omega, zeta)
    extra = float(times[-1])
    s = replace(settings, residual_time=max(settings.residual_time, extra))
    ta = s.approach_time
    end = ta + motion.duration + extra
    t = np.arange(int(np.floor(end * s.sample_rate + 1e-9)) + 1) / s.sample_rate
    t = np.append(t, end) if end - t[-1] > 1e-9 else t
    arrays = [sum(a * d for a, d in zip(amps, dd)) for dd in
              zip(*[drive_arrays(motion, t - ta - ti, names) for ti in times])]
    info = {"kind": kind, "mode_frequency_hz": omega / (2 * np.pi), "mode_damping": zeta,
            "impulse_times_s": times.tolist(), "impulse_amplitudes": amps.tolist()}
    return JointTrajectory(t, *arrays, np.zeros_like(arrays[0]), names), s, end, info


def shaped_baseline(model: RfeModel, motion: Motion, kind: str,
                    settings: PlanSettings = PAPER) -> dict:
    """The input-shaped nominal motion (:func:`shaped_trajectory`) scored like a plan with
    ``settings``, executed with a step-converged integrator."""
    model = model_for(model, motion)  # built once: shaped_trajectory then uses it as it is
    traj, s, end, info = shaped_trajectory(model, motion, kind, settings)
    m, _ = step_converged(model, motion, s, traj, motion_end=end)
    return {**info, "objective": m["objective"], "metrics": m}
