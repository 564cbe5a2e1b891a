"""The baselines of the cycle-time search (issue 22) on the same model and limits: the rigid
time-optimal chain at the limits (uncorrected), the same ZV- and ZVD-shaped for the first mode,
and the project's planner at the motion file's own t_k, timed; :func:`study` runs
:func:`~flexarm_ros.planner.cycle_time.minimise_time` with them."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.planner.cycle_time import (
    Candidate,
    CycleTime,
    DriveBounds,
    FineGrid,
    PointToPoint,
    converged_residual,
    minimise_time,
    score_chain,
)
from flexarm_ros.planner.search import plan
from flexarm_ros.planner.settings import PlanSettings


def baselines(model: RfeModel, move: PointToPoint, bounds: DriveBounds, settings: PlanSettings,
              residual_bound: float = 1e-4) -> dict[str, Candidate]:
    """``rigid``: the time-optimal chain (T_v, T_a, jerk_time) at the limits, uncorrected; ``zv``,
    ``zvd``: the same input-shaped for the first mode (:mod:`~flexarm_ros.planner.shaping`; a
    convex combination of shifted copies: within the same limits, T_p / 2 or T_p longer)."""
    from flexarm_ros.planner.shaping import first_mode, shaper

    omega, zeta = first_mode(model, move.start)
    base = move.rigid_chain(bounds)
    s = replace(settings, approach_time=0.0, boundary="rest", residual_time=max(
        settings.residual_time, 0.0))
    return {kind: score_chain(model, move, base, s, bounds, residual_bound, FineGrid(),
                              None if kind == "rigid" else shaper(kind, omega, zeta))
            for kind in ("rigid", "zv", "zvd")}


def point(c: Candidate) -> dict:
    """A candidate as a point of the duration-residual figure."""
    return {"duration_s": c.duration, "peak_residual_P_vibration_m": c.residual_m,
            "limit_ratios": c.ratios, "residual_step_s": c.residual_step_s}


def study(model: RfeModel, move: PointToPoint, bounds: DriveBounds, settings: PlanSettings,
          residual_bound: float = 1e-4, *, progress: Callable[[str], None] | None = None,
          with_baselines: bool = True) -> tuple[CycleTime, dict]:
    """:func:`minimise_time` (``settings``: e.g. :func:`cycle_settings` of a preset) and
    :func:`baselines` on the same model and limits: the result and the summary (the figure's
    points: ``minimise_time``, ``rigid``, ``zv``, ``zvd``)."""
    found = minimise_time(model, move, bounds, settings, residual_bound, progress=progress)
    base = baselines(model, move, bounds, settings, residual_bound) if with_baselines else {}
    points = ({"minimise_time": point(found.best)} if found.best else {})
    points.update({k: point(c) for k, c in base.items()})
    summary = {**found.summary(), "residual_bound_m": residual_bound,
               "jerk_time_s": bounds.jerk_time,
               "limits": {"velocity": bounds.velocity.tolist(),
                          "acceleration": bounds.acceleration.tolist(),
                          "effort": bounds.effort.tolist()},
               "baselines": {k: c.summary() for k, c in base.items()}, "points": points}
    return found, summary


def point_of_plan(model: RfeModel, motion, settings: PlanSettings) -> dict:
    """The project's planner at the motion file's own t_k (``settings`` as given): its duration
    (approach + t_k), its step-converged residual and its planning time."""
    import time

    start, cpu = time.perf_counter(), time.process_time()
    result = plan(model, motion, settings)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    residual, h = converged_residual(model, motion, result.settings, result.trajectory)
    return {"duration_s": settings.approach_time + motion.duration,
            "peak_residual_P_vibration_m": residual, "residual_step_s": h,
            "planning_time_s": wall, "planning_cpu_s": cpu, "evaluations": result.evaluations}
