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
  (free slopes: the drive velocity jumps at t0 and t_k), scipy's Nelder-Mead;
* better ones: ``objective="p3d"`` (the full 3D error |P - P^0|^2, which also sees the lag along
  the arc and the height), a residual window after t_k (vibration after the motion), corrections
  of drives 1-3, a free initial pose (the arm starts pre-compensated for its gravity sag),
  ``boundary="rest"`` (clamped spline: zero correction rate at both ends, the trajectory starts and
  ends at rest without a velocity jump), drive velocity/acceleration limits as penalties, and a
  Gauss-Newton/trust-region least-squares solver with finite-difference Jacobians whose columns
  are simulated in parallel threads (the compiled integrator releases the GIL).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import least_squares, minimize

from flexarm_ros.config import DRIVES, ConfigError, Motion
from flexarm_ros.model.drives import drive_arrays
from flexarm_ros.model.rfe import RfeModel, build_model
from flexarm_ros.model.simulate import Simulation, simulate_drives, time_grid
from flexarm_ros.model.statics import static_equilibrium
from flexarm_ros.planner.trajectory import JointTrajectory, Limits

METHODS = ("nelder-mead", "least-squares")
OBJECTIVES = ("radial", "p3d")
BOUNDARIES = ("natural", "rest")


@dataclass(frozen=True)
class PlanSettings:
    """Everything that defines a compensation problem and its solver.

    drives: which drives get a correction (the paper: theta2 only).
    knots: n3, the number of free decisive values per corrected drive.
    boundary: ``natural`` (paper: Delta alpha(t0) = 0 pinned, knots at j t_k / n3, j = 1..n3, free
      end slopes) or ``rest`` (values at j t_k / (n3 - 1), j = 0..n3-1, all free, zero slopes at
      t0 and t_k: starts and ends at rest, the start value pre-compensates the sag).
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
    step: integrator step during the optimisation (s); None: the manipulator config's.
    """

    method: str = "least-squares"
    drives: tuple[str, ...] = ("theta1", "theta2", "theta3")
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
    step: float | None = None
    workers: int = 2
    sample_rate: float = 100.0  # Hz, of the published trajectory

    def __post_init__(self) -> None:
        checks = [
            (self.method in METHODS, "method", f"one of {list(METHODS)}"),
            (self.objective in OBJECTIVES, "objective", f"one of {list(OBJECTIVES)}"),
            (self.boundary in BOUNDARIES, "boundary", f"one of {list(BOUNDARIES)}"),
            (bool(self.drives) and all(d in DRIVES for d in self.drives), "drives",
             f"a non-empty subset of {list(DRIVES)}"),
            (isinstance(self.knots, int) and self.knots >= 2, "knots", "an integer n3 >= 2"),
            (self.residual_time >= 0, "residual_time", ">= 0 s"),
            (self.approach_time >= 0 and (self.approach_time == 0 or self.boundary == "rest"),
             "approach_time", ">= 0 s, and 0 unless boundary is 'rest'"),
            (self.max_evaluations >= 1, "max_evaluations", ">= 1"),
            (self.step is None or self.step > 0, "step", "> 0 s"),
            (self.sample_rate > 0, "sample_rate", "> 0 Hz"),
        ]
        for ok, name, need in checks:
            if not ok:
                raise ConfigError(f"plan.{name}: {getattr(self, name)!r} must be {need}")


PAPER = PlanSettings(method="nelder-mead", drives=("theta2",), knots=5, boundary="natural",
                     objective="radial", residual_time=0.0)
"""The paper's formulation (section 3); use ``replace(PAPER, knots=7)`` for the 180-degree case."""


@dataclass
class PlanResult:
    """Outcome of :func:`plan`: objective before/after, metrics, the decisive values, trajectories."""

    settings: PlanSettings
    objective_before: float
    objective_after: float
    evaluations: int
    wall_time: float
    knot_times: np.ndarray
    decisive_values: dict[str, np.ndarray]  # rad, per corrected drive
    metrics_before: dict[str, float]
    metrics_after: dict[str, float]
    nominal: Simulation
    compensated: Simulation
    trajectory: JointTrajectory
    nominal_trajectory: JointTrajectory
    history: list[tuple[int, float, float]]  # (evaluation, objective, elapsed s)

    @property
    def reduction(self) -> float:
        """Relative reduction of the objective, 1 - F_after / F_before."""
        return 1.0 - self.objective_after / self.objective_before

    def summary(self) -> dict:
        s = asdict(self.settings)
        # JSON has no infinity: an unlimited drive is null
        s["limits"] = {k: [None if math.isinf(x) else float(x) for x in v]
                       for k, v in s["limits"].items()}
        return {
            "objective": self.settings.objective,
            "objective_before": self.objective_before,
            "objective_after": self.objective_after,
            "reduction_percent": 100.0 * self.reduction,
            "evaluations": self.evaluations,
            "wall_time_s": self.wall_time,
            "method": self.settings.method,
            "settings": s,
            "knot_times_s": self.knot_times.tolist(),
            "decisive_values_deg": {d: np.degrees(v).tolist() for d, v in self.decisive_values.items()},
            "metrics_before": self.metrics_before,
            "metrics_after": self.metrics_after,
        }


class Problem:
    """The compensation problem on a fixed time grid: decision vector -> simulation -> errors."""

    def __init__(self, model: RfeModel, motion: Motion, settings: PlanSettings) -> None:
        self.model, self.motion, self.settings = model, motion, settings
        self.tk = motion.duration
        self.ta = settings.approach_time  # the motion runs over [ta, ta + tk] of this grid
        self.t_end = self.ta + self.tk
        h = settings.step or model.config.integrator.step
        self.t = time_grid(self.t_end + settings.residual_time, h)
        self.theta0, self.theta0_d, self.theta0_dd = drive_arrays(motion, self.t - self.ta)
        self.columns = [DRIVES.index(d) for d in settings.drives]
        n3 = settings.knots
        # a pinned zero at spline_start (the paper's t0, or the start of the approach)
        self.pinned = settings.boundary == "natural" or self.ta > 0
        self.spline_start = self.ta if settings.boundary == "natural" else 0.0
        if self.pinned:
            self.knot_times = np.linspace(self.spline_start, self.t_end, n3 + 1)[1:]
        else:
            self.knot_times = np.linspace(0.0, self.t_end, n3)
        self.size = n3 * len(self.columns)
        # the desired path: the rigid arm at the nominal angles (eq. 7 with r_P^0 on the path)
        rigid = simulate_drives(build_model(replace(model.config, flexible=replace(
            model.config.flexible, n=0))), self.t, self.theta0, self.theta0_d, self.theta0_dd)
        self.P_path = rigid.P
        self.r_path = np.hypot(rigid.P[:, 0], rigid.P[:, 1])
        # trapezoid weights of the integral over [ta, ta + t_k] (+ residual window), / t_k
        w = np.zeros_like(self.t)
        dt = np.diff(self.t)
        w[:-1] += dt / 2
        w[1:] += dt / 2
        w[self.t < self.ta - 1e-12] = 0.0
        self.weights = w / self.tk
        self.motion_mask = (self.t >= self.ta - 1e-12) & (self.t <= self.t_end + 1e-12)
        self._phi0: dict[bytes, np.ndarray] = {}
        self._rest: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
        self.evaluations = 0
        self.history: list[tuple[int, float, float]] = []
        self.start = time.perf_counter()

    # --- decision vector -> drive arrays
    def corrections(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Delta alpha, its rate and acceleration (K, 6) for the decision vector x (eq. 9)."""
        n3 = self.settings.knots
        d = np.zeros((3, len(self.t), len(DRIVES)))
        inside = (self.t >= self.spline_start) & (self.t <= self.t_end)
        bc = "natural" if self.settings.boundary == "natural" else "clamped"
        for k, col in enumerate(self.columns):
            values = x[k * n3:(k + 1) * n3]
            if self.pinned:
                spline = CubicSpline(np.r_[self.spline_start, self.knot_times], np.r_[0.0, values],
                                     bc_type=bc)
            else:
                spline = CubicSpline(self.knot_times, values, bc_type=bc)
            tt = np.clip(self.t, self.spline_start, self.t_end)
            d[0, :, col] = spline(tt)
            d[1, :, col] = np.where(inside, spline(tt, 1), 0.0)
            d[2, :, col] = np.where(inside, spline(tt, 2), 0.0)
        return d[0], d[1], d[2]

    def drives(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c, cd, cdd = self.corrections(x)
        return self.theta0 + c, self.theta0_d + cd, self.theta0_dd + cdd

    def simulate(self, x: np.ndarray, *, moments: bool = False) -> Simulation:
        """Simulate the corrected drives from the static equilibrium at their start pose (cached
        per start pose: with ``boundary="natural"`` it never changes)."""
        theta, theta_d, theta_dd = self.drives(x)
        key = theta[0].tobytes()
        phi0 = self._phi0.get(key)
        if phi0 is None:
            phi0 = self._phi0.setdefault(key, static_equilibrium(self.model, theta[0]))
        return simulate_drives(self.model, self.t, theta, theta_d, theta_dd, phi0=phi0,
                               moments=moments)

    # --- errors
    def rest_state(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """P and the deflection of the end of link 3 at rest in static equilibrium at the drive
        angles ``theta`` (cached): what the arm settles to after the motion."""
        key = theta.tobytes()
        if key not in self._rest:
            from flexarm_ros.model.dynamics import points

            q = np.zeros(self.model.nq)
            q[self.model.drive_index] = theta
            q0 = q.copy()
            q[self.model.flex_index] = static_equilibrium(self.model, theta)
            pts, pts0 = points(self.model, q), points(self.model, q0)
            defl = pts["R3"].T @ (pts["tip"] - pts0["tip"])
            self._rest[key] = (pts["P"], defl)
        return self._rest[key]

    def errors(self, sim: Simulation) -> np.ndarray:
        """Weighted error vector e with sum(e^2) = F: eq. 8 (radial) or its 3D form over [0, t_k];
        after t_k (residual window) the distance of P from where it settles at rest, i.e. the
        residual vibration, weighted by ``residual_weight``."""
        sw = np.sqrt(self.weights)
        target = self.P_path.copy()
        after = self.t > self.t_end + 1e-12
        if after.any():
            target[after] = self.rest_state(sim.theta[-1])[0]
            sw = np.where(after, sw * np.sqrt(self.settings.residual_weight), sw)
        if self.settings.objective == "radial":
            return sw * (np.hypot(sim.P[:, 0], sim.P[:, 1]) - np.hypot(target[:, 0], target[:, 1]))
        return (sw[:, None] * (sim.P - target)).ravel()

    def limit_penalty(self, sim: Simulation) -> np.ndarray:
        """Violations of the velocity/acceleration limits by the simulated drives, scaled to
        dominate F when violated."""
        lim = self.settings.limits
        if all(math.isinf(v) for v in lim.velocity + lim.acceleration):
            return np.zeros(0)
        ev = np.maximum(np.abs(sim.theta_d) - np.asarray(lim.velocity), 0.0).max(axis=0)
        ea = np.maximum(np.abs(sim.theta_dd) - np.asarray(lim.acceleration), 0.0).max(axis=0)
        return 10.0 * np.r_[ev, ea]

    def residuals(self, x: np.ndarray) -> np.ndarray:
        sim = self.simulate(x)
        r = np.r_[self.errors(sim), self.limit_penalty(sim)]
        self._record(float(r @ r))
        return r

    def objective(self, x: np.ndarray) -> float:
        r = self.residuals(x)
        return float(r @ r)

    def _record(self, f: float) -> None:
        self.evaluations += 1
        best = min(f, self.history[-1][1]) if self.history else f
        self.history.append((self.evaluations, best, time.perf_counter() - self.start))

    def metrics(self, sim: Simulation, motion_end: float | None = None) -> dict[str, float]:
        """The paper's F (eq. 8), the RMS 3D error over [0, t_k]; after the motion ends
        (``motion_end``, default t_k) the peak residual deflection of the end of link 3 about its
        static equilibrium at the final pose, the peak vibration of P about its rest position
        there, and the distance of that rest position from the path's end; SI units."""
        m = self.motion_mask
        w = self.weights[m]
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


def initial_guess(problem: Problem) -> np.ndarray:
    """Zero corrections, except that with ``boundary="rest"`` the knot values of drives 2 and 3
    start from the static pre-compensation: the offsets that put P on the rigid path at rest
    (at the start and the end of the motion, interpolated linearly between; during an approach
    they ramp up from zero)."""
    x = np.zeros(problem.size)
    s = problem.settings
    if s.boundary != "rest":
        return x
    from flexarm_ros.planner.statics import static_compensation

    cols = [c for c in problem.columns if DRIVES[c] in ("theta2", "theta3")]
    if not cols:
        return x
    ends = [static_compensation(problem.model, problem.theta0[k], [DRIVES[c] for c in cols])
            for k in (np.searchsorted(problem.t, problem.ta), -1)]
    n3 = s.knots
    tk, ta = problem.tk, problem.ta
    frac = np.clip((problem.knot_times - ta) / tk, 0.0, 1.0)
    ramp = np.clip(problem.knot_times / ta, 0.0, 1.0) if ta > 0 else np.ones(n3)
    for i, c in enumerate(cols):
        k = problem.columns.index(c)
        x[k * n3:(k + 1) * n3] = ramp * ((1 - frac) * ends[0][i] + frac * ends[1][i])
    return x


def plan(model: RfeModel, motion: Motion, settings: PlanSettings = PAPER, *,
         progress: Callable[[int, float, float], None] | None = None) -> PlanResult:
    """Solve the compensation problem; see the module docstring. ``progress(evaluation,
    best objective, elapsed s)`` is called about once a second."""
    start = time.perf_counter()
    problem = Problem(model, motion, settings)
    last = [0.0]

    def report() -> None:
        if progress and problem.history and time.perf_counter() - last[0] > 1.0:
            last[0] = time.perf_counter()
            progress(*problem.history[-1])

    x0 = initial_guess(problem)
    zero = np.zeros(problem.size)
    nominal = problem.simulate(zero, moments=True)
    f_before = float(np.sum(problem.errors(nominal) ** 2))
    if settings.method == "nelder-mead":
        def fun(x: np.ndarray) -> float:
            f = problem.objective(x)
            report()
            return f
        # initial simplex: 0.5 deg steps on every decisive value
        simplex = np.vstack([x0] + [x0 + np.radians(0.5) * np.eye(problem.size)[k]
                                    for k in range(problem.size)])
        res = minimize(fun, x0, method="Nelder-Mead",
                       options={"maxfev": settings.max_evaluations, "initial_simplex": simplex,
                                "xatol": settings.x_tolerance,
                                "fatol": settings.tolerance * f_before})
        x = res.x
    else:
        latest: dict[bytes, np.ndarray] = {}

        def fun_r(x: np.ndarray) -> np.ndarray:
            r = problem.residuals(x)
            latest.clear()
            latest[x.tobytes()] = r
            report()
            return r

        def jac(x: np.ndarray) -> np.ndarray:
            # least_squares has just evaluated fun_r at this x: reuse it as the base point
            f0 = latest.get(x.tobytes())
            J = _fd_jacobian(problem, x, fun_r(x) if f0 is None else f0, settings.workers)
            report()
            return J
        res = least_squares(fun_r, x0, jac=jac, method="trf", x_scale="jac",
                            ftol=settings.tolerance, xtol=settings.x_tolerance, gtol=1e-12,
                            max_nfev=max(1, settings.max_evaluations // (problem.size + 1)))
        x = res.x
    compensated = problem.simulate(x, moments=True)
    f_after = float(np.sum(problem.errors(compensated) ** 2))
    if progress and problem.history:
        progress(problem.evaluations, f_after, time.perf_counter() - start)
    n3 = settings.knots
    values = {DRIVES[c]: x[k * n3:(k + 1) * n3].copy() for k, c in enumerate(problem.columns)}
    traj = to_trajectory(compensated, problem.t_end, settings.sample_rate)
    nominal_traj = to_trajectory(nominal, problem.t_end, settings.sample_rate)
    return PlanResult(
        settings=settings, objective_before=f_before, objective_after=f_after,
        evaluations=problem.evaluations, wall_time=time.perf_counter() - start,
        knot_times=problem.knot_times, decisive_values=values,
        metrics_before=problem.metrics(nominal), metrics_after=problem.metrics(compensated),
        nominal=nominal, compensated=compensated, trajectory=traj,
        nominal_trajectory=nominal_traj, history=problem.history)


def to_trajectory(sim: Simulation, duration: float, rate_hz: float) -> JointTrajectory:
    """The drives of a simulation over [0, duration] as a trajectory sampled at ``rate_hz``, with
    the simulated drive moments as feedforward efforts."""
    m = sim.t <= duration + 1e-12
    full = JointTrajectory(sim.t[m], sim.theta[m], sim.theta_d[m], sim.theta_dd[m], sim.moments[m])
    return full.resample(rate_hz)


PRESETS: dict[str, PlanSettings] = {
    "paper": PAPER,
    "full": PlanSettings(knots=12, residual_weight=100.0, approach_time=2.0, tolerance=1e-4,
                         limits=Limits.uniform(velocity=2.0, acceleration=3.0)),
}
"""Named formulations: ``paper`` (section 3 as published) and ``full`` (drives 1-3, n3 = 12, 3D
error, 2 s of residual vibration weighted 100, rest-to-rest from the resting pose with a 2 s
approach to the pre-compensated start, least squares stopped at a relative change of F of 1e-4
(1e-6 takes 1.8x the simulations for the same metrics to 3 digits), drive limits 2 rad/s and
3 rad/s^2 — the nominal 180-degree motion peaks at 1.26 rad/s and 0.79 rad/s^2)."""


def shaped_baseline(model: RfeModel, motion: Motion, kind: str,
                    settings: PlanSettings = PAPER) -> dict:
    """The nominal motion input-shaped (``"zv"``/``"zvd"``) for the arm's first mode at the start
    pose, scored with the same objective and metrics as a plan with ``settings`` (the residual
    window is stretched to cover the shaper's extra duration)."""
    from flexarm_ros.planner.shaping import first_mode, shape, shaper

    omega, zeta = first_mode(model, drive_arrays(motion, np.zeros(1))[0][0])
    times, amps = shaper(kind, omega, zeta)
    problem = Problem(model, motion, replace(settings, residual_time=max(settings.residual_time,
                                                                          float(times[-1]))))
    arrays = [shape(problem.t, a, times, amps)
              for a in (problem.theta0, problem.theta0_d, problem.theta0_dd)]
    sim = simulate_drives(model, problem.t, *arrays)
    e = problem.errors(sim)
    return {"kind": kind, "mode_frequency_hz": omega / (2 * np.pi), "mode_damping": zeta,
            "impulse_times_s": times.tolist(), "impulse_amplitudes": amps.tolist(),
            "objective": float(e @ e),
            "metrics": problem.metrics(sim, motion_end=problem.t_end + float(times[-1]))}
