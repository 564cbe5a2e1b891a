"""Compensation of P along a path in space: tasks (:mod:`~flexarm_ros.planner.tasks`) and rigid
trajectories from an upstream planner (filter mode), with three levels compared on one footing.

* **uncompensated**: the rigid-arm reference executed as it is by the flexible arm;
* **static compensation only**: at every instant the drive angles that would put the *sagging*
  arm's P on the path at rest (:func:`flexarm_ros.planner.static_compensation.static_compensation_point`,
  computed at knots along the motion and splined in time; the arm starts resting at the
  compensated start);
* **full compensation**: the planner of eqs. 7-9 with the task's path as r_P^0(t) (a
  :class:`~flexarm_ros.planner.problem.Reference`), the 3-D error of P against it plus the
  residual vibration after the end in the objective, a 2 s approach from rest at the nominal
  start, started from the static compensation.

Metrics (SI, over the motion window, then the hold), all of the published trajectory executed
again with a step-converged integrator: max and RMS 3-D distance of P from the path, the peak
vibration of P about its rest position after the end (residual vibration), and the distance of
that rest position from the path's end.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
from scipy.interpolate import CubicSpline

from flexarm_ros.execution.validation import within_limits
from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.model.simulate import Simulation
from flexarm_ros.planner import ik
from flexarm_ros.planner.budget import check_plan
from flexarm_ros.planner.problem import Problem, Reference, step_converged
from flexarm_ros.planner.search import PlanResult, plan
from flexarm_ros.planner.settings import PlanSettings, corrected_drives
from flexarm_ros.planner.static_compensation import (
    StaticCompensationError,
    static_compensation_point,
    static_drives,
)
from flexarm_ros.planner.tasks import TaskError
from flexarm_ros.trajectory import JointTrajectory, Limits, sample, sample_times

TASK_SETTINGS = PlanSettings(
    knots=14, residual_weight=100.0, approach_time=2.0, tolerance=1e-4,
    limits=Limits.uniform(velocity=2.0, acceleration=3.0), formulation="task")
"""Full compensation of a task: the drives the robot's spec lists under
``planning.corrected_drives.task`` corrected (the paper arm: drives 1-3 and the wrist theta4y,
which puts link 4 back upright against the slope of the sagging link 3; a robot without that
entry: its first three drives), n3 = 14 over approach + motion, 3-D error against the task's path
plus 100 x the residual vibration over the hold, a 2 s approach from rest at the nominal start,
least squares stopped at a relative change of 1e-4, drive limits 2 rad/s, 3 rad/s^2. ``knots``
is scaled with the duration by :func:`task_settings`."""


def task_settings(reference: Reference, hold: float, base: PlanSettings = TASK_SETTINGS,
                  knots_per_second: float = 2.8) -> PlanSettings:
    """``base`` with the residual window = the hold and n3 scaled to approach + motion time."""
    n3 = max(4, int(round(knots_per_second * (base.approach_time + reference.duration))))
    return replace(base, residual_time=hold, knots=n3)


def check_task(model: RfeModel, task, memory_budget: float) -> None:
    """Refuse (ConfigError, one line), before its inverse kinematics, a task whose given
    durations alone would pass ``memory_budget`` bytes when planned (:func:`check_plan`)."""
    floor = sum(c.duration or 0.0 for c in task.commands)
    settings = replace(task_settings(Reference(floor, None, None), task.hold),
                       memory_budget=memory_budget)
    check_plan(model, settings, floor)


@dataclass
class Variant:
    """One way of executing a path: its drives on the evaluation grid, the simulation, metrics."""

    name: str
    simulation: Simulation
    metrics: dict[str, float]
    trajectory: JointTrajectory | None = None


@dataclass
class PathPlan:
    """Outcome of :func:`plan_path`: the three variants, the planner's result and timings."""

    reference: Reference
    uncompensated: Variant
    static: Variant
    full: Variant
    result: PlanResult
    static_offsets: tuple[np.ndarray, np.ndarray]  # knot times (s), drive offsets (K, 6) rad
    planning_time: float
    static_time: float

    def summary(self) -> dict:
        return {
            "path_metrics": {v.name: v.metrics for v in (self.uncompensated, self.static, self.full)},
            "planning_time_s": self.planning_time,
            "static_compensation_time_s": self.static_time,
            "planner": self.result.summary(),
        }


def static_offsets(model: RfeModel, reference: Reference, drives: tuple[str, ...] | None = None,
                   spacing: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """Drive offsets of the static compensation at knots every ``spacing`` s along the motion:
    knot times (M,) and offsets (M, drives), rad (m for a prismatic drive). ``drives``: those
    it may move (default: the robot's, :func:`static_drives`). A point of the path the sagging
    arm cannot reach is refused with :class:`TaskError` naming the time and the nearest point."""
    tk = reference.duration
    times = np.linspace(0.0, tk, max(5, int(np.ceil(tk / spacing)) + 1))
    theta = reference.drives(times)[0]
    target = reference.path(times)
    allowed = static_drives(model) if drives is None else drives
    out = np.zeros_like(theta)
    for k in range(times.size):  # continue from the previous solution (same branch)
        start = theta[k] + (out[k - 1] if k else 0.0)
        try:
            out[k] = static_compensation_point(model, start, target[k], allowed,
                                               axis=ik.forward(model, theta[k]).axis) - theta[k]
        except StaticCompensationError as exc:
            raise TaskError(f"path at t = {times[k]:.3g} s: {exc}") from None
    return times, out


def offset_spline(times: np.ndarray, offsets: np.ndarray) -> CubicSpline:
    """The offsets as a C2 spline in time with zero rate at both ends (at rest there)."""
    return CubicSpline(times, offsets, bc_type="clamped")


def statically_compensated(reference: Reference, times: np.ndarray, offsets: np.ndarray,
                           ) -> Reference:
    """The reference plus the static offsets (held before 0 and after t_k): what a purely static
    compensation commands."""
    spline = offset_spline(times, offsets)
    tk = reference.duration

    def drives(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        th, thd, thdd = reference.drives(t)
        tc = np.clip(t, 0.0, tk)
        inside = ((t >= 0) & (t <= tk))[:, None]
        return (th + spline(tc), thd + np.where(inside, spline(tc, 1), 0.0),
                thdd + np.where(inside, spline(tc, 2), 0.0))

    return Reference(tk, drives, reference.path)


def sampled(reference: Reference, rate: float, joint_names: tuple[str, ...]) -> JointTrajectory:
    """The reference's drives (``joint_names``: the model's drives, the reference's column
    order) over [0, t_k] sampled at ``rate`` (exact values, rates and accelerations; zero
    efforts): the trajectory a controller would get without compensation."""
    t = sample_times(reference.duration, rate)
    th, thd, thdd = reference.drives(t)
    return JointTrajectory(t, th, thd, thdd, np.zeros_like(th), joint_names)


def plan_path(model: RfeModel, reference: Reference, *, hold: float,
              settings: PlanSettings | None = None, progress=None) -> PathPlan:
    """Uncompensated, statically and fully compensated execution of ``reference``; every figure
    is that of the published trajectory executed again with a step-converged integrator
    (:func:`~flexarm_ros.planner.problem.step_converged`)."""
    settings = settings or task_settings(reference, hold)
    check_plan(model, settings, reference.duration)  # before the static offsets and the search
    settings = replace(settings, drives=corrected_drives(model, settings))
    start = time.perf_counter()
    times, offsets = static_offsets(model, reference)
    static_time = time.perf_counter() - start
    spline = offset_spline(times, offsets)
    cols = [ik.drive_names(model).index(d) for d in settings.drives]

    def initial(problem: Problem) -> np.ndarray:
        # the static compensation at the knots; during the approach it ramps up from zero
        tm = problem.knot_times - problem.ta
        ramp = np.clip(problem.knot_times / problem.ta, 0, 1) if problem.ta > 0 else 1.0
        values = spline(np.clip(tm, 0.0, reference.duration)) * np.reshape(ramp, (-1, 1))
        return np.concatenate([values[:, c] for c in cols])

    result = plan(model, reference, settings, progress=progress, initial=initial)
    planning_time = time.perf_counter() - start
    # the same scoring for the two baselines (no approach: they start where they rest)
    still = replace(settings, approach_time=0.0, approach_from=())
    variants = {}
    for name, ref in (("uncompensated", reference),
                      ("static", statically_compensated(reference, times, offsets))):
        traj = sampled(ref, settings.sample_rate, ik.drive_names(model))
        m, sim = step_converged(model, reference, still, traj)
        variants[name] = Variant(name, sim, m, traj)
    full = Variant("full", result.executed, result.metrics_after, result.trajectory)
    return PathPlan(reference=reference, uncompensated=variants["uncompensated"],
                    static=variants["static"], full=full, result=result,
                    static_offsets=(times, offsets), planning_time=planning_time,
                    static_time=static_time)


# --------------------------------------------------------------------------------------------
# Filter mode: compensate a rigid trajectory from an upstream planner
# --------------------------------------------------------------------------------------------
def reference_from_trajectory(model: RfeModel, traj: JointTrajectory) -> Reference:
    """A rigid JointTrajectory (any joint order; it must name every drive of the model) as a
    reference: the drives interpolated as the controller does, the path the rigid arm's P."""
    names = ik.drive_names(model)
    missing = [n for n in names if n not in traj.joint_names]
    if missing:
        raise TaskError(f"joint_names: {list(traj.joint_names)} lacks the drive(s) {missing}; "
                        f"give all of {list(names)}")
    extra = [n for n in traj.joint_names if n not in names]
    if extra:
        raise TaskError(f"joint_names: {extra} are not drives of the model ({list(names)})")
    ordered = traj.reordered(names)
    for k, where in ((0, "first"), (-1, "last")):
        v = np.abs(ordered.velocities[k]).max()
        if v > 1e-6:
            raise TaskError(f"velocities: the {where} point moves ({v:.3g} rad/s); a trajectory "
                            "to compensate must start and end at rest")

    def drives(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        # as the controller executes it: quintic Hermite inside, at rest on the ends outside
        pos, vel, acc, _ = sample(ordered, t)
        outside = ((t < 0) | (t > ordered.duration))[:, None]
        return pos, np.where(outside, 0.0, vel), np.where(outside, 0.0, acc)

    return Reference(ordered.duration, drives, lambda t: ik.forward_path(model, drives(t)[0]))


def compensate_trajectory(model: RfeModel, traj: JointTrajectory, *, hold: float = 2.0,
                          settings: PlanSettings | None = None, progress=None,
                          ) -> tuple[JointTrajectory, PathPlan]:
    """Filter mode, ROS-free: the compensated version of a rigid trajectory, with the input's
    joint names (and order) and its sample times shifted by the approach; the approach's samples
    at the planner's sample rate come first. Returns (trajectory, the plan with all metrics)."""
    reference = reference_from_trajectory(model, traj)
    within_limits(traj, model.limits, "rigid_trajectory")  # what cannot be published: refused now
    p = plan_path(model, reference, hold=hold, settings=settings, progress=progress)
    ta = p.result.settings.approach_time
    rate = p.result.settings.sample_rate
    t_out = np.r_[np.arange(0.0, ta - 1e-9, 1.0 / rate), ta + traj.t] if ta > 0 else traj.t
    full = p.full.trajectory
    out = JointTrajectory(t_out, *sample(full, t_out), full.joint_names)
    return out.reordered(traj.joint_names), p
