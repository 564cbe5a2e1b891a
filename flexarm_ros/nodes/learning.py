"""The planner's ``~/learn`` service (``std_srvs/Trigger``): the next feedforward of its latest
plan from the measured error of P in that plan's last run (iterative learning control,
:mod:`flexarm_ros.planner.ilc`; docs/closed_loop.md, "On the ROS graph").

:class:`RunMeasurements` keeps what the sensors said lately (the drives of
``joint_states_topic``, fed by :class:`~flexarm_ros.nodes.delivery.ArmWatch`, and P on
``measured_pose_topic``, ``geometry_msgs/PoseStamped`` in the base frame: the simulator's
``/simulator/end_effector_pose``, a tracker on a real arm), bounded by a share of
``memory_budget`` (:mod:`flexarm_ros.execution.measured`: there also where a run starts and
ends). :class:`LearnService` follows the latest published plan (a
:class:`~flexarm_ros.planner.ilc_plan.LearningLine`); a call finds that trajectory's last
run and queues the learning step in the planner's job queue (like a plan: it preempts and is
preempted, ``~/cancel`` stops it, one outcome on ``~/plan_summary``); the answer comes at once,
or a one-line refusal: no plan, a plan that cannot learn, no completed run of it, a run too
short, the arm moving. The next trajectory starts where the arm rests (at the motion's end
after a run): an approach from there to the learned motion's start, as plans have
(:func:`~flexarm_ros.nodes.arm_state.approach_time`;
:func:`~flexarm_ros.planner.ilc_plan.approached`), but at least as long as the learned
trajectory, so the loop repeats without a move back.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile

from flexarm_ros.errors import ConfigError
from flexarm_ros.execution.measured import MeasuredSamples, last_run, sample_capacity
from flexarm_ros.nodes.arm_state import POSE_TOLERANCE, approach_time
from flexarm_ros.nodes.parameters import Param
from flexarm_ros.nodes.recording import NodeRecorder
from flexarm_ros.planner.ilc import LearningSettings
from flexarm_ros.planner.ilc_plan import (
    LearnedPlan,
    LearningLine,
    approached,
    check_learning,
    learn_step,
    learnable,
)

LEARN_PARAMETERS = (
    Param("measured_pose_topic", "/simulator/end_effector_pose", "geometry_msgs/PoseStamped of "
          "the measured end point P in the base frame (the simulator's; a tracker on a real arm), "
          "what ~/learn learns from with joint_states_topic; '' = no ~/learn", read_only=True),
    Param("learn_noise", 1e-4, "standard deviation of the measured P, m (the tracker's): near "
          "this noise floor ~/learn's steps shrink, then it repeats the trajectory; 0 = none",
          low=0.0, high=1.0),
    Param("learn_refit", "ei,damping,payload", "comma-separated spec parameters ~/learn "
          "identifies again from every run before each step (ei, gj, damping, payload, "
          "joint_stiffness, joint_damping): the learning matrix of the fitted model (with the "
          "spec's alone the loop diverges where the arm differs: docs/closed_loop.md); '' = the "
          "planner's model", read_only=False),
    Param("learn_trust", 0.0, "> 0: ~/learn's step judged by the measured cost (a trust region, "
          "its first radius this share of the measured error; a run that got worse is not "
          "built on: docs/closed_loop.md); 0 = the step halved back after a worse run",
          low=0.0, high=10.0),
    Param("learn_smooth", 0, "with learn_trust: the first steps within this many values per "
          "drive (a low-pass on the update); 0 = all the knots", low=0, high=1000),
    Param("learn_rms", False, "with learn_trust: a run counts as better than the best only if "
          "its measured RMS 3D error of P fell too (as learn --rms)"),
)
"""The planner's parameters of ``~/learn`` (appended to its own)."""


def learning_settings(values: dict[str, Any]) -> LearningSettings:
    """The ``learn_*`` parameters' values as the learner's settings (refit names checked)."""
    return LearningSettings(noise=float(values["learn_noise"]),
                            refit=refit_names(values["learn_refit"]),
                            trust=float(values["learn_trust"]),
                            smooth=int(values["learn_smooth"]), rms=bool(values["learn_rms"]))


def refit_names(text: str) -> tuple[str, ...]:
    """``learn_refit`` as names, each checked (ConfigError naming the parameter)."""
    from flexarm_ros.identify import PARAMETERS

    names = tuple(n.strip() for n in text.split(",") if n.strip())
    bad = [n for n in names if n not in PARAMETERS]
    if bad:
        raise ConfigError(f"learn_refit: {bad} are not parameters; name some of "
                          f"{sorted(PARAMETERS)} or ''")
    return names


class RunMeasurements:
    """The bounded buffer of measured samples of a node with :data:`LEARN_PARAMETERS` and
    ``memory_budget``; joint states come from :meth:`on_joint_state` (the node's one
    subscription of ``joint_states_topic``), poses from its own subscription."""

    def __init__(self, node: Node, recorder: NodeRecorder, drives: tuple[str, ...]) -> None:
        self._node = node
        budget = float(node.get_parameter("memory_budget").value)
        self.samples = MeasuredSamples(drives, sample_capacity(budget, len(drives)))
        self.topic = node.get_parameter("measured_pose_topic").value
        self._said: set[str] = set()
        if self.topic:
            recorder.subscription(PoseStamped, self.topic, self._on_pose, QoSProfile(depth=50))

    def _refused(self, what: str, reason: str | None) -> None:
        if reason is not None and what not in self._said:  # said once per kind
            self._said.add(what)
            self._node.get_logger().warning(f"{what} not kept for ~/learn: {reason} (said once)")

    def on_joint_state(self, msg: Any) -> None:
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        self._refused("joint state", self.samples.add_joint_state(
            stamp, list(msg.name), msg.position, msg.velocity, msg.effort))

    def _on_pose(self, msg: PoseStamped) -> None:
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        p = msg.pose.position
        self._refused("measured pose", self.samples.add_pose(stamp, (p.x, p.y, p.z)))


class LearnService:
    """``~/learn`` of the planner node (module docstring). ``submit(request)`` queues a
    request in the node's job queue and returns (success, message); ``make_request(model,
    label, settings, work)`` builds one whose work is ``work(model, progress)``; ``pose(model)``
    is where the arm rests (:meth:`~flexarm_ros.nodes.delivery.ArmWatch.pose`: ArmMovingError
    while it moves, None before a joint state)."""

    def __init__(self, node: Node, measurements: RunMeasurements,
                 make_request: Callable[..., Any], submit: Callable[[Any], tuple[bool, str]],
                 pose: Callable[[Any], Any] = lambda _model: None) -> None:
        self._node = node
        self._pose = pose
        self._measurements = measurements
        self._make_request = make_request
        self._submit = submit
        self._lock = threading.Lock()
        self._line: LearningLine | None = None
        self._why_not: str | None = None

    def published(self, number: int, req: Any, result: Any) -> None:
        """Plan ``number`` of ``req`` went out: a learned one advances the line, any other
        starts a new one (or none, with the reason it cannot learn)."""
        with self._lock:
            line = self._line
            if (isinstance(result, LearnedPlan) and line is not None
                    and result.learning["from_plan"] == line.plan):
                line.number, line.trajectory = number, result.learned
                line.x, line.learner = result.x, result.learner
                return
            why = learnable(req)
            self._why_not = why
            self._line = None if why is not None else LearningLine(
                number, req.model, req.motion, result.settings, result.nominal_trajectory,
                number, result.trajectory)

    def serve(self, _request: Any, response: Any) -> Any:
        """The service: find the run, queue the step; answer at once."""
        try:
            learning = learning_settings({p.name: self._node.get_parameter(p.name).value
                                          for p in LEARN_PARAMETERS if p.name.startswith("learn_")})
            with self._lock:  # a consistent copy: the worker advances the line when it publishes
                line = replace(check_learning(self._line, self._why_not), learning=learning)
            if not self._measurements.topic:
                raise ConfigError("measured_pose_topic is '': no measured P to learn from")
            tolerance = math.radians(float(self._node.get_parameter("start_tolerance_deg").value))
            found = last_run(self._measurements.samples, line.trajectory, line.window, tolerance,
                             f"plan {line.number}")
            pose = self._pose(line.model)
            if pose is not None and line.settings.boundary != "rest":
                raise ConfigError("the paper's natural spline (boundary 'natural', preset "
                                  "'paper') plans no approach from where the arm rests: use "
                                  "preset 'full'")
        except ConfigError as err:
            response.success, response.message = False, str(err)
            return response
        run = {"start_stamp_s": found.start_stamp, "drives_rms_misfit_rad": found.misfit,
               "samples": len(found.measurement.t)}

        def work(_model: Any, _progress: Any) -> tuple[LearnedPlan, None]:
            plan = learn_step(line, found.measurement, run)
            drives = tuple(line.model.drive_names)
            delta = pose - plan.learned.reordered(drives).positions[0] if pose is not None else 0
            if np.all(np.abs(delta) <= POSE_TOLERANCE):
                return plan, None  # the arm rests at the start: the learned motion alone
            # the plans' rule, but no faster than the way there: a plan's approach is
            # compensated, this one is not (in 2 s it left the paper arm vibrating ~70 mm)
            ta = max(approach_time(delta, line.settings.limits, drives,
                                   line.settings.approach_time), plan.learned.duration)
            return approached(plan, line.model, pose, ta), None

        label = f"learned from the run of plan {line.number} at {found.start_stamp:.3f} s"
        req = self._make_request(line.model, label, line.settings, work)
        ok, message = self._submit(req)
        response.success, response.message = ok, f"{message}: {label}" if ok else message
        return response
