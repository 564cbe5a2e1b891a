"""The shortest LIN or CIRC of a task (issue 22's task option ``minimise_time`` with a path):
the command's duration is the outer variable, the path planner at that duration inside.

A LIN/CIRC is a path of P, not a pair of poses: its time law (:mod:`~flexarm_ros.planner.tasks`)
at the task's Cartesian and drive limits gives the shortest rigid-arm duration T_0 of that path.
A candidate is that law stretched k >= 1 times (the command's velocity scaling / k, its
acceleration scaling / k^2: the same law k times slower, duration k T_0; a given ``duration``
would take the law's fixed-duration shape instead, slower at the same limits). feasible(k): the
task so scaled, planned at its fixed duration by the path planner
(:func:`~flexarm_ros.planner.path_compensation.plan_path`, as every task; ``plan_for``), whose
published trajectory, executed at a step-converged integrator step (``PathPlan.full``), keeps
the path error bound (``max_3d_error_m``, P against the line or arc during the motion), the
residual bound (``peak_residual_P_vibration_m`` after it) and the drive limits (velocity and
acceleration on JTC's quintic, the feedforward moments within the URDF efforts:
:func:`~flexarm_ros.planner.cycle_time.limit_ratios`). The search: T_0, then T_0 (1 + 5 %, 10 %,
20 % ...) until feasible (at most 2 T_0), then bisection to ``tolerance`` -- as
:func:`~flexarm_ros.planner.cycle_time.minimise_time` over the duration of a point-to-point
move, and for the same reason (hard bounds judged on the executed, published trajectory).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

from flexarm_ros.errors import ConfigError
from flexarm_ros.model.rfe import RfeModel

DEFAULT_PATH_ERROR_BOUND = 1e-3
"""m: the largest 3-D distance of P from a task's line or arc during the motion that a shortest
LIN/CIRC keeps when the task gives none (``minimise_time: {path_error_bound: e}``)."""


@dataclass
class PathCandidate:
    """One duration of the command: its plan (a ``PathPlan``), the step-converged figures of
    the published trajectory and the limit ratios (<= 1 keeps a limit)."""

    duration: float
    plan: object
    path_error_m: float
    residual_m: float
    ratios: dict[str, float]
    violated: list[str]

    @property
    def feasible(self) -> bool:
        return not self.violated

    def summary(self) -> dict:
        return {"duration_s": self.duration, "max_3d_error_m": self.path_error_m,
                "peak_residual_P_vibration_m": self.residual_m, "limit_ratios": self.ratios,
                "feasible": self.feasible, "violated": self.violated}


def stretched(task, k: float):
    """``task`` (of one command, its duration dropped) with the command's time law ``k`` times
    slower: rates / k, accelerations / k^2 (the Pilz scaling factors)."""
    c = task.commands[0]
    return replace(task, commands=(replace(c, duration=None,
                                           velocity_scaling=c.velocity_scaling / k,
                                           acceleration_scaling=c.acceleration_scaling / k**2),))


def path_candidate(model: RfeModel, task, k: float, plan_for: Callable,
                   residual_bound: float, path_error_bound: float) -> PathCandidate:
    """The task's one command stretched ``k`` times (:func:`stretched`), planned by
    ``plan_for(reference)`` and scored against the bounds and the limits its plan was made
    for (module docstring)."""
    from flexarm_ros.planner.cycle_time import bounds_from_limits, limit_ratios
    from flexarm_ros.planner.tasks import build_reference

    reference = build_reference(model, stretched(task, k)).reference()
    duration = float(reference.duration)
    plan = plan_for(reference)
    m = plan.full.metrics
    settings = plan.result.settings
    names = tuple(model.drive_names)
    limits = model.limits.with_rates(*settings.limits.per_drive(names))
    ratios = limit_ratios(plan.result.trajectory.reordered(names), bounds_from_limits(limits))
    violated = [k for k, v in ratios.items() if v > 1.0 + 1e-9]
    violated += ["path_error"] if m["max_3d_error_m"] > path_error_bound else []
    violated += ["residual"] if m["peak_residual_P_vibration_m"] > residual_bound else []
    return PathCandidate(duration, plan, m["max_3d_error_m"], m["peak_residual_P_vibration_m"],
                         ratios, violated)


def minimum_time_path(model: RfeModel, task, plan_for: Callable, residual_bound: float,
                      path_error_bound: float = DEFAULT_PATH_ERROR_BOUND, *,
                      tolerance: float = 0.01, max_plans: int = 8, max_factor: float = 2.0,
                      progress: Callable[[PathCandidate], None] | None = None,
                      ) -> tuple[PathCandidate, dict]:
    """The shortest duration (within ``tolerance`` s, or 1 % of T_0 if larger) of the task's one
    LIN/CIRC that keeps the bounds and the limits (module docstring); ``progress(candidate)``
    after each duration tried (it may raise to stop). Returns the best candidate and the
    search's summary. Raises ConfigError when none up to ``max_factor`` T_0 does."""
    from flexarm_ros.planner.cycle_time import grow_then_bisect
    from flexarm_ros.planner.tasks import build_reference

    if len(task.commands) != 1 or task.commands[0].type not in ("LIN", "CIRC"):
        raise ValueError("minimum_time_path: a task of one LIN or CIRC")
    T0 = float(build_reference(model, stretched(task, 1.0)).reference().duration)
    tol = max(tolerance, 0.01 * T0) / T0  # in k
    tried: list[PathCandidate] = []

    def attempt(k: float) -> PathCandidate:
        c = path_candidate(model, task, k, plan_for, residual_bound, path_error_bound)
        tried.append(c)
        if progress is not None:
            progress(c)
        return c

    grow_then_bisect(lambda k: (attempt(k).feasible, k), 1.0, 0.05, max_factor, tol,
                     lambda: len(tried) < max_plans)
    feasible = [c for c in tried if c.feasible]
    summary = {"shortest_rigid_duration_s": T0, "residual_bound_m": residual_bound,
               "path_error_bound_m": path_error_bound,
               "plans": [c.summary() for c in tried]}
    if not feasible:
        raise ConfigError(f"minimise_time: no duration of the {task.commands[0].type} from "
                          f"{T0:.3f} s to {max_factor:g} x kept the path error bound "
                          f"{path_error_bound:g} m, the residual bound {residual_bound:g} m and "
                          "the drive limits; raise path_error_bound or residual_bound")
    best = min(feasible, key=lambda c: c.duration)
    shorter = [c for c in tried if not c.feasible and c.duration < best.duration]
    summary.update(duration_s=best.duration, duration_over_T0=best.duration / T0,
                   max_3d_error_m=best.path_error_m,
                   peak_residual_P_vibration_m=best.residual_m, limit_ratios=best.ratios,
                   active_limit=(",".join(max(shorter, key=lambda c: c.duration).violated)
                                 if shorter else "the time law's limits"))
    return best, summary
