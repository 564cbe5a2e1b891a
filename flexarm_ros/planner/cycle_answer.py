"""The shortest motion of a motion file (issue 22) as one plan for the planner node and the task
option: :func:`minimum_time_plan` runs :func:`~flexarm_ros.planner.cycle_time.minimise_time`
from the file's start to its end pose and answers with what a plan's publisher reads (the
published and the nominal trajectory, the settings whose limits it keeps, a summary)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from flexarm_ros.errors import ConfigError
from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.planner.settings import PlanSettings
from flexarm_ros.trajectory import JointTrajectory

DEFAULT_RESIDUAL_BOUND = 1e-4
"""m: the peak residual vibration of P after the motion that issue 22 asks for (0.1 mm)."""


@dataclass
class CycleAnswer:
    """A minimum-time plan: the trajectory to publish (the compensated chain at the duration
    found, its feedforward moments), the nominal (the same chain uncorrected), the settings
    whose limits it keeps, and the search's summary (:meth:`CycleTime.summary`).
    ``objective_before/after`` are the peak residual vibration of P (m) of the shortest chain
    alone and of the published trajectory; the nominal is the chain alone at the duration
    found when it was scored (else the published one)."""

    trajectory: JointTrajectory
    nominal_trajectory: JointTrajectory
    settings: PlanSettings
    objective_before: float
    objective_after: float
    evaluations: int
    wall_time: float
    search: dict = field(default_factory=dict)

    @property
    def metrics_after(self) -> dict[str, float]:
        return {"peak_residual_P_vibration_m": self.objective_after}

    def summary(self) -> dict:
        before, after = self.objective_before, self.objective_after
        return {"objective": "peak_residual_P_vibration_m", "objective_before": before,
                "objective_after": after,
                "reduction_percent": 100.0 * (1.0 - after / before) if before > 0 else 0.0,
                "evaluations": self.evaluations, "wall_time_s": self.wall_time,
                "minimise_time": self.search}


def minimum_time_plan(model: RfeModel, motion, settings: PlanSettings,
                      residual_bound: float = DEFAULT_RESIDUAL_BOUND, *,
                      progress: Callable[[int, float, float], None] | None = None,
                      ) -> CycleAnswer:
    """The shortest rest-to-rest motion from ``motion``'s start to its end pose within the
    drive limits (``model.limits`` with the ``settings``' rates) whose peak residual of P is
    <= ``residual_bound`` (m), with :data:`~flexarm_ros.planner.cycle_time.CYCLE_SETTINGS`.
    ``progress(candidates, best residual m, elapsed s)`` is called after every duration tried
    (it may raise to stop the search). Raises ConfigError when no duration up to 2 T* keeps
    them."""
    from flexarm_ros.planner.cycle_time import cycle_settings, minimise_time, move_of

    if not residual_bound > 0:
        raise ConfigError(f"residual_bound: {residual_bound!r} must be > 0 m (e.g. 1e-4)")
    start = time.perf_counter()
    move, _, bounds = move_of(model, motion, settings)
    count = [0]

    def say(_line: str) -> None:
        count[0] += 1
        if progress is not None:
            progress(count[0], float("nan"), time.perf_counter() - start)

    found = minimise_time(model, move, bounds, cycle_settings(settings), residual_bound,
                          progress=say)
    best = found.best
    if best is None:
        raise ConfigError(f"minimise_time: no duration up to 2 T* kept the drive limits and the "
                          f"residual bound {residual_bound:g} m; raise residual_bound")
    nominal = best.nominal_trajectory if best.nominal_trajectory is not None else best.trajectory
    first = found.tried[0]  # the shortest chain, scored alone
    before = first.nominal_residual_m if first.compensated else first.residual_m
    return CycleAnswer(best.trajectory, nominal, settings,
                       before if before is not None else best.residual_m, best.residual_m,
                       sum(c.evaluations for c in found.tried), time.perf_counter() - start,
                       found.summary() | {"residual_bound_m": residual_bound})
