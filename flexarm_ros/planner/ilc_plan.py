"""One learning step as a plan: what the planner's ``~/learn`` service computes (no ROS).

A :class:`LearningLine` follows one plan and the trajectories learned from it: the plan's
model, motion and settings, the :class:`~flexarm_ros.planner.ilc.Learner` (its history of runs,
for the halving back of :meth:`Learner.next`) and the decision vector of the latest published
trajectory. :func:`learn_step` takes the measured last run of that trajectory and gives the
next one as a :class:`LearnedPlan`, which the planner node publishes exactly as a plan: the same
latched topics and controller delivery, the one limits check
(:func:`flexarm_ros.nodes.plan_requests.publishable`), ``~/plan_summary`` (its
:meth:`LearnedPlan.summary` has the key set of a plan's, plus ``learning``).

The feedforward drive moments of the learned trajectory are the model's inverse dynamics
along it (the drive moments of its simulation from rest, interpolated at its points), as a
plan's are; the figures ``metrics_after`` are that simulation's on the model (what the model
predicts), ``learning`` holds the measured ones (the last run's cost and RMS error of P, noise
included).

The learned trajectory starts where the line's does, at rest; a run of it ends elsewhere. So
that the loop repeats without outside help, :func:`approached` puts before it an approach from
where the arm rests (the quintic of :func:`~flexarm_ros.planner.problem.approach_offset`, as
a plan's ``approach_from``; its length by the plans' rule, the node's): that is what is
published. The approach is not learned: the line follows the learned motion alone
(``LearnedPlan.learned``), whose run :func:`~flexarm_ros.execution.measured.last_run` finds
where the drives leave its first point.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from flexarm_ros.description.motion import Motion
from flexarm_ros.errors import ConfigError
from flexarm_ros.execution.plant import Measurement
from flexarm_ros.planner.ilc import Learner, LearningSettings
from flexarm_ros.planner.settings import PlanSettings, settings_to_dict
from flexarm_ros.trajectory import JointTrajectory


@dataclass
class LearningLine:
    """A plan (number ``plan``) and what was learned from it: the latest published trajectory
    of the line (``number``, ``trajectory``, its decision vector ``x``: None until the first
    step computes it), the learner (None until then)."""

    plan: int
    model: Any
    motion: Motion
    settings: PlanSettings
    nominal_trajectory: JointTrajectory
    number: int
    trajectory: JointTrajectory
    learning: LearningSettings = field(default_factory=LearningSettings)
    x: np.ndarray | None = None
    learner: Learner | None = None

    @property
    def window(self) -> float:
        """Seconds of a run the learning judges: the trajectory and the residual window."""
        return self.trajectory.duration + self.settings.residual_time


@dataclass(frozen=True)
class LearnedPlan:
    """The next trajectory of a :class:`LearningLine` and how it came (see the module
    docstring); the attributes the node reads of a :class:`~flexarm_ros.planner.PlanResult`."""

    settings: PlanSettings
    trajectory: JointTrajectory
    nominal_trajectory: JointTrajectory
    objective_before: float  # the measured cost of the last run (noise included)
    objective_after: float  # the next trajectory's cost on the model
    evaluations: int
    wall_time: float
    metrics_after: dict[str, float]
    learning: dict[str, Any]
    x: np.ndarray
    learner: Learner
    learned: JointTrajectory  # the learned motion: ``trajectory`` less an approach (if any)

    def summary(self) -> dict[str, Any]:
        reduction = 1.0 - self.objective_after / self.objective_before
        return {"objective": "learned (iterative learning control, docs/closed_loop.md)",
                "objective_before": self.objective_before,
                "objective_after": self.objective_after, "reduction_percent": 100.0 * reduction,
                "evaluations": self.evaluations, "wall_time_s": self.wall_time,
                "method": "learn", "settings": settings_to_dict(self.settings),
                "metrics_after": self.metrics_after, "learning": self.learning}


def _with_feedforward(learner: Learner, traj: JointTrajectory) -> tuple[JointTrajectory, Any]:
    """``traj`` with the model's drive moments along it at its points, and that simulation."""
    return _feedforward(learner.model, traj, learner.settings.residual_time)


def _feedforward(model: Any, traj: JointTrajectory, hold: float) -> tuple[JointTrajectory, Any]:
    """``traj`` with the drive moments of ``model`` simulated along it from rest (and ``hold``
    s after) at its points, and that simulation."""
    from flexarm_ros.model.simulate import simulate_drives, time_grid
    from flexarm_ros.trajectory import commanded

    traj = traj.reordered(tuple(model.drive_names))
    t = time_grid(traj.duration + hold, model.config.integrator.step)
    sim = simulate_drives(model, t, *commanded(traj, t))
    return replace(traj, efforts=sim.moments_at(traj.t)), sim


def _kept_in_limits(learner: Learner, x: np.ndarray, z: np.ndarray, halvings: int = 12,
                    ) -> tuple[np.ndarray, float]:
    """The step from ``x`` to ``z`` shortened (by bisection, the largest share a of it found
    within ``halvings``) until the trajectory keeps the robot's and the plan's drive limits
    (:func:`~flexarm_ros.execution.validation.check_limits`, the one check before publishing):
    the learner keeps them by penalty rows only, which a step may overshoot by a hair. Returns
    (x + a (z - x), a); ``x`` itself (a = 0: the trajectory run last) was published, so it
    keeps them."""
    from flexarm_ros.execution.validation import (
        TrajectoryError,
        check_limits,
        plan_limits,
    )

    limits = plan_limits(learner.model.limits, learner.settings.limits)

    def keeps(a: float) -> bool:
        try:
            check_limits(learner.trajectory(x + a * (z - x)), limits)
        except TrajectoryError:
            return False
        return True

    if keeps(1.0):
        return z, 1.0
    low, high = 0.0, 1.0
    for _ in range(halvings):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if keeps(mid) else (low, mid)
    return x + low * (z - x), low


def learn_step(line: LearningLine, m: Measurement, run: dict[str, Any]) -> LearnedPlan:
    """The next trajectory of ``line`` after its latest one was run and measured ``m``
    (``run``: where the run was found, for the summary). The line is not changed (the learner
    is copied): a cancelled step leaves it as it was; publishing the result advances it."""
    from flexarm_ros.planner.ilc import plant_metrics

    start = time.perf_counter()
    if line.learner is None:
        learner = Learner(line.model, line.motion, line.settings, line.learning,
                          spec=line.model.config if line.learning.refit else None)
        x = learner.decision_vector(line.trajectory)
    else:
        learner, x = copy.copy(line.learner), line.x
        learner.history, learner.runs = list(learner.history), list(learner.runs)
    before = learner.cost(m)
    rms = float(np.sqrt(np.mean(np.sum(learner.measured_path_error(m) ** 2, axis=1))))
    x_next, scale = _kept_in_limits(learner, x, learner.next(x, m))
    traj, sim = _with_feedforward(learner, learner.trajectory(x_next))
    after = learner.cost(Measurement(sim.t, sim.theta, sim.theta_d, sim.moments, sim.P,
                                     tuple(sim.drive_names)))
    metrics = plant_metrics(learner.model, line.motion, traj, sim)
    outcome = ("halved back (the last run got worse)" if learner.halved else
               "a shorter step from the best run (the last run got worse)" if learner.reverted
               else
               "at the noise floor: the same trajectory again" if learner.at_floor else
               "next step")
    learning = {"from_plan": line.plan, "from_trajectory": line.number,
                "run": run, "measured_cost": before, "measured_rms_3d_error_m": rms,
                "outcome": outcome, "step_scaled_to_the_limits": scale,
                "halved": learner.halved, "at_noise_floor": learner.at_floor,
                "reverted_to_the_best_run": learner.reverted, "trust_radius": learner.radius,
                "runs_learned_from": len(learner.runs),
                "identified": learner.identified.summary() if learner.identified else None}
    return LearnedPlan(line.settings, traj, line.nominal_trajectory, before, after,
                       int(learner.learning.evaluations), time.perf_counter() - start, metrics,
                       learning, x_next, learner, traj)


def _joined(first: JointTrajectory, then: JointTrajectory) -> JointTrajectory:
    """``first``, then ``then`` from where ``first`` ends (its first point, the same as
    ``first``'s last, is dropped); both in ``first``'s joint order."""
    then = then.reordered(first.joint_names)
    return JointTrajectory(
        np.r_[first.t, first.duration + then.t[1:]],
        *(np.vstack([a, b[1:]]) for a, b in
          ((first.positions, then.positions), (first.velocities, then.velocities),
           (first.accelerations, then.accelerations), (first.efforts, then.efforts))),
        joint_names=first.joint_names)


def approached(plan: LearnedPlan, model: Any, pose: np.ndarray, approach_time: float,
               ) -> LearnedPlan:
    """``plan`` to be published from the arm resting at ``pose`` (the model's drive order):
    its trajectory (and nominal) after an approach of ``approach_time`` s (rounded up to the
    trajectory's sample step) from ``pose`` to the learned motion's first point, at rest at
    both ends (the quintic of :func:`~flexarm_ros.planner.problem.approach_offset`), with the
    model's drive moments along it; ``learned`` stays the learned motion alone."""
    from flexarm_ros.planner.problem import approach_offset
    from flexarm_ros.trajectory import sample_times

    learned = plan.learned.reordered(tuple(model.drive_names))
    step = float(learned.t[1] - learned.t[0])
    ta = float(np.ceil(approach_time / step - 1e-6) * step)
    if not ta > 0:
        raise ConfigError(f"the approach to the learned trajectory's start: {approach_time!r} s; "
                          "give the plan drive limits or an approach_time > 0")
    t = sample_times(ta, 1.0 / step)
    t[-1] = ta
    first = learned.positions[0]
    off, off_d, off_dd = approach_offset(np.asarray(pose, float) - first, t, ta)
    approach, _ = _feedforward(model, JointTrajectory(
        t, first + off, off_d, off_dd, np.zeros_like(off), learned.joint_names), 0.0)
    return replace(plan, trajectory=_joined(approach, learned),
                   nominal_trajectory=_joined(approach, plan.nominal_trajectory),
                   learning={**plan.learning, "approach_time_s": ta,
                             "approach_from": [float(v) for v in pose]})


def learnable(req: Any) -> str | None:
    """Why the plan of the request ``req`` (a
    :class:`~flexarm_ros.nodes.plan_requests.PlanRequest`) cannot be learned from, or None:
    the learner keeps the planner's spline of a motion (eq. 9), which tasks in space, filter
    mode, the learned planner's prediction and a minimum-time plan are not."""
    if req.spatial is not None and req.source != "learn":
        return "it is a task in space or a filtered trajectory (the learning keeps a motion's spline)"
    if req.predicts:
        return "it is the learned planner's prediction (method learned: no spline to learn on)"
    if req.residual_bound is not None:
        return "it is a minimum-time plan (minimise_time: its duration is not the motion's)"
    if req.motion is None:
        return "it has no motion"
    return None


def check_learning(line: LearningLine | None, why_not: str | None) -> LearningLine:
    """``line`` if there is one to learn from, else ConfigError saying why not."""
    if line is None:
        raise ConfigError("no plan to learn from yet: plan one (~/replan, ~/goal) and execute it"
                          if why_not is None else f"the latest plan cannot be learned from: "
                          f"{why_not}")
    return line
