"""Solving the compensation problem (:func:`plan`): the starting guess, Nelder-Mead (the paper's
solver) or Levenberg-Marquardt least squares with the exact sensitivity Jacobian and the drive
limits as linear constraints (:mod:`flexarm_ros.planner.constrained_lsq`), then the published
trajectories scored step-converged (:class:`PlanResult`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from flexarm_ros.cancel import carried
from flexarm_ros.description.motion import Motion
from flexarm_ros.errors import ConfigError
from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.model.simulate import Simulation, model_for
from flexarm_ros.model.statics import static_equilibrium
from flexarm_ros.planner.bounds import limit_constraints, within_bounds
from flexarm_ros.planner.budget import check_plan
from flexarm_ros.planner.constrained_lsq import constrained_least_squares
from flexarm_ros.planner.ensemble import Ensemble
from flexarm_ros.planner.nelder_mead import nelder_mead
from flexarm_ros.planner.problem import (
    POSITION_PENALTIES,
    Problem,
    Reference,
    rigid_model,
    step_converged,
)
from flexarm_ros.planner.settings import PAPER, PlanSettings, corrected_drives, settings_to_dict
from flexarm_ros.trajectory import JointTrajectory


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
    jacobians: int = 0  # Jacobians the search evaluated (sensitivity passes or FD Jacobians)
    correction_withheld: bool = False  # the best correction scored worse than none: none published
    limit_scales: dict[str, float] | None = None  # corrections scaled back into the limits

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
            "jacobians": self.jacobians,
            "search_objective": self.search_objective,
            "correction_withheld": self.correction_withheld,
            "scoring": "objective and metrics of the published trajectories, executed with "
                       "quintic interpolation and a step-converged integrator (step_s)",
            "method": self.settings.method,
            "settings": settings_to_dict(self.settings),
            "knot_times_s": self.knot_times.tolist(),
            "decisive_values_deg": {d: np.degrees(v).tolist() for d, v in self.decisive_values.items()},
            "metrics_before": self.metrics_before,
            "metrics_after": self.metrics_after,
            "optimised_metrics": self.optimised_metrics,
            "corrections_scaled_to_the_limits": dict(self.limit_scales or {}),
        }


def _fd_jacobian(problem: Problem, x: np.ndarray, f0: np.ndarray, workers: int) -> np.ndarray:
    """Forward-difference Jacobian, one simulation per column, run in ``workers`` threads."""
    h = 1e-6
    def column(k: int) -> np.ndarray:
        e = x.copy()
        e[k] += h
        return (problem.residuals(e) - f0) / h
    if workers > 1:
        with ThreadPoolExecutor(workers) as pool:
            cols = list(pool.map(carried(column), range(x.size)))  # the cancel hook too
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
    from flexarm_ros.planner.static_compensation import static_compensation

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



INITIAL_SIMPLEX_STEP = math.radians(0.5)
"""rad: the edge of Nelder-Mead's initial simplex from a cold start (on every decisive value)."""


LM_DAMPING = 1e-4
"""Levenberg-Marquardt's starting lambda relative to the scaled columns' unit norms (Madsen,
Nielsen & Tingleff's tau): the start, the static pre-compensation, is believed nearer the
optimum than Marquardt's 1e-3 assumes (the full preset on the paper arm: its first step already
takes F from 9.1e-3 to 1e-4 m^2 with rho = 1.0), and not so near that 1e-6 pays (the UR5's first
steps were rejected three times at 1e-5 and 1e-6)."""


PASS_SIMULATIONS = 3.0
"""What one sensitivity pass costs, in simulations of the same motion (docs/BENCHMARKS.md: at
n = 5, h = 10 ms, a pass 13 ms against a simulation of P alone 4.2 ms, the linearisation every
16th step), the Jacobian's share of the search's budget ``max_evaluations``: a search of
least squares spends its simulations and its passes (or, with finite differences, one
simulation per value) from one budget of simulations. A constant, not a timing: the same
settings stop the search at the same point on any machine."""


def jacobian_cost(problem: Problem) -> float:
    """What a Jacobian of ``problem``'s residuals costs in simulations (:data:`PASS_SIMULATIONS`
    for the sensitivities of the nonlinear variant, else one simulation per decisive value)."""
    s = problem.settings
    exact = s.jacobian == "sensitivities" and problem.model.config.flexible.variant == "nonlinear"
    return PASS_SIMULATIONS if exact else float(problem.size)


class _Search:
    """One search over the decision vector of ``problem`` (or of ``ensemble``, the robust
    objective), reporting ``progress(evaluation, best objective, elapsed s)`` about once a
    second."""

    def __init__(self, problem: Problem, ensemble: Ensemble | None,
                 progress: Callable[[int, float, float], None] | None) -> None:
        self.problem, self.ensemble, self.progress = problem, ensemble, progress
        self.last_report = 0.0
        # the latest two evaluations: least squares asks for the Jacobian at the point it just
        # evaluated or (after a trial of a Broyden-updated model failed) the one before, whose
        # simulation is then reused as the base point (the older one is dropped before the
        # next simulation starts)
        self.latest: dict[bytes, tuple[np.ndarray, Simulation | list[Simulation]]] = {}
        self.jacobians = 0  # evaluated (least squares: the rest of its steps are secant updates)

    def report(self) -> None:
        problem = self.problem
        if self.progress and problem.history and time.perf_counter() - self.last_report > 1.0:
            self.last_report = time.perf_counter()
            self.progress(*problem.history[-1])

    def objective(self, x: np.ndarray) -> float:
        if self.ensemble is None:
            f = self.problem.objective(x)
        else:
            r = self.ensemble.residual_vector(self.ensemble.simulate(x))
            f = float(r @ r)
            self.problem.record(f, x)
        self.report()
        return f

    def nelder_mead(self, x0: np.ndarray, initial_step: float) -> np.ndarray:
        """The paper's solver from ``x0``, the simplex edge ``initial_step`` (rad)."""
        problem, settings = self.problem, self.problem.settings
        # the objective's scale for Nelder-Mead's tolerance (least squares needs no simulation
        # of the uncorrected motion: its tolerances are relative)
        zero = np.zeros(problem.size)
        f_scale = float(np.sum(problem.residual_vector(problem.simulate(zero)) ** 2))
        simplex = np.vstack([x0] + [x0 + initial_step * np.eye(problem.size)[k]
                                    for k in range(problem.size)])
        return nelder_mead(self.objective, simplex, xatol=settings.x_tolerance,
                           fatol=settings.tolerance * f_scale,
                           max_evaluations=settings.max_evaluations).x

    def residuals(self, x: np.ndarray) -> np.ndarray:
        problem, ensemble = self.problem, self.ensemble
        while len(self.latest) > 1:  # the last one kept (the point a failed trial of a
            del self.latest[next(iter(self.latest))]  # Broyden-updated model started from):
        if ensemble is None:  # two simulations alive at most, as planner.budget counts
            sim = problem.simulate(x)
            r = problem.residual_vector(sim)
        else:
            sim = ensemble.simulate(x)
            r = ensemble.residual_vector(sim)
        problem.record(float(r @ r), x)
        self.latest[x.tobytes()] = (r, sim)
        self.report()
        return r

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        problem, settings = self.problem, self.problem.settings
        if x.tobytes() not in self.latest:
            self.residuals(x)
        f0, sim = self.latest[x.tobytes()]
        self.jacobians += 1
        if self.ensemble is not None:
            J = self.ensemble.jacobian(x, sim)
        elif settings.jacobian == "sensitivities" and sim.variant == "nonlinear":
            J = problem.jacobian(x, sim)
        else:
            J = _fd_jacobian(problem, x, f0, settings.workers)
        self.report()
        return J

    def run(self, x0: np.ndarray, initial_step: float) -> np.ndarray:
        """The settings' solver from ``x0``."""
        if self.problem.settings.method == "nelder-mead":
            return self.nelder_mead(x0, initial_step)
        return self.least_squares(x0)

    def least_squares(self, x0: np.ndarray) -> np.ndarray:
        """Levenberg-Marquardt from ``x0`` with the drive limits as linear constraints on the
        decisive values (:func:`~flexarm_ros.planner.bounds.limit_constraints`), kept exactly
        at every iterate (:func:`~flexarm_ros.planner.constrained_lsq.constrained_least_squares`):
        no penalty, so no kink in the objective where the optimum presses against a bound.
        ``max_evaluations`` bounds its simulations and its Jacobians counted as the
        simulations they cost (:func:`jacobian_cost`; until 2026-12-25 it allowed
        max_evaluations / (values + 1) simulations, as if every step had cost a finite
        difference Jacobian: 40 simulations and 25 passes for 48 values, F still falling)."""
        settings = self.problem.settings
        for p in self.ensemble.problems if self.ensemble is not None else [self.problem]:
            p.penalised = False
        G, g = limit_constraints(self.problem)
        x, _ = constrained_least_squares(
            self.residuals, self.jacobian, x0, G, g, ftol=settings.tolerance,
            xtol=settings.x_tolerance,
            max_nfev=settings.max_evaluations, jac_cost=jacobian_cost(self.problem),
            damping=LM_DAMPING, secant=True)
        return x


def plan(model: RfeModel, motion: Motion | Reference, settings: PlanSettings = PAPER, *,
         progress: Callable[[int, float, float], None] | None = None,
         initial: Callable[[Problem], np.ndarray] | None = None,
         initial_step: float = INITIAL_SIMPLEX_STEP,
         robust: tuple[RfeModel, ...] = (), converged_start: bool = False) -> PlanResult:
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
    ``model``. ``converged_start``: ``initial`` is already the caller's converged solution on
    this grid (``learned+refine``'s Levenberg-Marquardt steps): no search, it is published as
    is, judged against no correction by the step-converged scoring alone (no simulation of
    either on the search's grid), unless a drive limit scales it."""
    start, cpu_start = time.perf_counter(), time.process_time()
    if not len(model.flex_index):
        raise ConfigError(f"n: {model.n} leaves every link rigid: there is no vibration to "
                          "compensate; give n >= 1 (--n, or the spec's flexible.n)")
    if isinstance(motion, Motion):
        model = model_for(model, motion)  # the motion's own payload, as the simulator runs it
    settings = replace(settings, drives=corrected_drives(model, settings))
    check_plan(model, settings, motion.duration)  # before anything is allocated
    rigid = rigid_model(model)
    problem = Problem(model, motion, settings, rigid=rigid)
    ensemble = Ensemble([problem] + [Problem(m, motion, settings, rigid=rigid) for m in robust],
                        settings.workers, settings.robust_power,
                        settings.robust_weight) if robust else None
    search = _Search(problem, ensemble, progress)
    x0 = (initial or initial_guess)(problem)
    x = x0.copy() if converged_start else search.run(x0, initial_step)
    if settings.method == "nelder-mead" and problem.passes_a_bound(x):
        problem.position_weight = POSITION_PENALTIES[1]  # a bound passed: press it home
        problem.best = None  # objectives under the lighter weight do not compare
        x = search.run(x, initial_step * 0.01)
    f_best = None
    if problem.best is not None:  # the best point seen (a solver may end elsewhere)
        f_best, x = problem.best
    x, scales = within_bounds(problem, x)  # a soft penalty may leave a bound passed a little
    if np.any(x) and (scales or not converged_start):  # no correction is a candidate too
        f_x = search.objective(x) if scales or f_best is None else f_best
        zero = np.zeros(problem.size)
        f_zero = problem.history[0][1] if not np.any(x0) else search.objective(zero)
        if f_zero < f_x:
            x, scales = zero, {}
    search_time = time.perf_counter() - start
    search_cpu_time = time.process_time() - cpu_start
    compensated = problem.simulate(x, moments=True)
    search_objective = float(np.sum(problem.residual_vector(compensated) ** 2))
    if progress and problem.history:
        progress(problem.evaluations, search_objective, time.perf_counter() - start)

    def published(values: np.ndarray) -> tuple[JointTrajectory, dict[str, float], Simulation]:
        traj = problem.trajectory(values)
        m, sim = step_converged(model, motion, settings, traj, rigid=rigid)
        return problem.trajectory(values, efforts=sim.moments_at), m, sim

    nominal_traj, m_before, nominal = published(np.zeros(problem.size))
    traj, m_after, executed = published(x)
    withheld = m_after["objective"] > m_before["objective"]
    if withheld:  # scored step-converged, the correction is worse than none: publish none
        x = np.zeros(problem.size)
        traj, m_after, executed = nominal_traj, m_before, nominal
    if settings.boundary == "rest":
        optimised = m_after
    else:
        optimised = step_converged(model, motion, settings,
                                   problem.trajectory(x, as_optimised=True), rigid=rigid)[0]
    return PlanResult(
        settings=settings, objective_before=m_before["objective"],
        objective_after=m_after["objective"], evaluations=problem.evaluations,
        wall_time=time.perf_counter() - start, search_time=search_time,
        search_objective=search_objective, knot_times=problem.knot_times,
        decisive_values=problem.decisive_values(x), metrics_before=m_before,
        metrics_after=m_after, optimised_metrics=optimised, nominal=nominal,
        compensated=compensated, executed=executed, trajectory=traj,
        nominal_trajectory=nominal_traj, history=problem.history,
        search_cpu_time=search_cpu_time, correction_withheld=withheld, limit_scales=scales,
        jacobians=search.jacobians)
