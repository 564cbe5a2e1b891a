"""The ``planner`` node: plans compensated drive trajectories and delivers them.

``ros2 run flexarm_ros planner [--ros-args --params-file config/planner.yaml -p name:=value]``

Plans (``flexarm_ros.planner.plan``, 1-5 s) run in one worker thread, never in the executor,
and log a progress line about once a second. Each finished plan publishes

* the compensated trajectory on ``trajectory_topic`` and the uncompensated (nominal) one on
  ``nominal_topic``, both ``trajectory_msgs/JointTrajectory``, latched (reliable, transient
  local, depth 1), header.stamp zero, positions/velocities/accelerations/effort (feedforward
  drive moments) for the six drives: for tools that join late (simulator, recorder, Foxglove);
* with ``controller_name`` set, the trajectory for a ``joint_trajectory_controller`` on
  ``/<controller_name>/joint_trajectory`` (positions, velocities, accelerations; effort only with
  ``include_effort``) and its feedforward moments on ``feedforward_topic``: to every subscriber
  at once, to every one that joins later while the arm rests at its start, and on ``~/execute``
  (:mod:`flexarm_ros.nodes.delivery`);
* a summary (``std_msgs/String``, JSON; latched) on ``~/plan_summary`` and one log line: motion,
  objective before/after, reduction, evaluations, wall time.

Every request gets exactly one outcome on ``~/plan_summary``: ``"status"`` is ``done``,
``failed`` (with ``error``), ``preempted`` (a newer request replaced it, as a new goal replaces
the running one in ``joint_trajectory_controller``), ``cancelled`` (``~/cancel``) or
``interrupted`` (the node was stopped, SIGINT/SIGTERM). Its state, last figures and rejections
count go on ``/diagnostics`` (:mod:`flexarm_ros.nodes.diagnostics`).

Every request is planned from where the arm rests (``joint_states_topic``; a request while it
moves is refused; :mod:`flexarm_ros.nodes.arm_state`): ``~/replan``, tasks, filter mode and a
new plan on ``~/execute`` (the arm elsewhere than the latest plan's start) approach the motion's
start from there; a ``~/goal`` starts there (goals are ends).

Requests: the ``~/replan`` service (``std_srvs/Trigger``) plans the motion and settings of the
*current* parameters (change them first with the parameter API; invalid values are refused at
set time); the ``~/goal`` topic (``std_msgs/String`` holding a YAML or JSON motion mapping as in
``config/motions/*.yaml``, angles in degrees) plans that motion with the current settings. A new
request preempts the running plan (stopped within one chunk of its computation: about
0.1 s of integration, :mod:`flexarm_ros.cancel`) and a queued one; every call is answered at
once ("plan N queued; it preempts plan(s) [M]").
``~/cancel`` (Trigger) stops the running and the queued plan. A goal that does not parse or
breaks a bound (``max_goal_bytes``, ``max_goal_depth``, ``max_goal_aliases``, durations up to
10^4 s, see :mod:`flexarm_ros.nodes.motions`) is refused: a logged reason and a JSON
``{"reason", "source", "data"}`` on ``~/rejections`` (``data`` cut to 200 characters).
Everything is recorded (:mod:`flexarm_ros.nodes.recording`).

Learning from each run (:mod:`flexarm_ros.nodes.learning`): ``~/learn`` (Trigger) takes the
last completed run of the latest published plan as measured on the graph (``joint_states_topic``
and P on ``measured_pose_topic``; the run found in the joint states, docs/closed_loop.md) and
queues the next iterative-learning trajectory like a plan; it is published as a plan is.

Tasks in space and filter mode (:mod:`flexarm_ros.planner.path_compensation`): the node also
compensates a rigid ``trajectory_msgs/JointTrajectory`` from an upstream planner (MoveIt, ...)
received on ``~/rigid_trajectory``: it publishes its compensated version on ``trajectory_topic``
(and to the controller) with the same joint names, in the same order, at the same times shifted
by ``filter_approach_time`` (the approach from rest at its first point, whose samples come
first); the rigid one (with the approach, at rest) goes on ``nominal_topic``. Goals in space: a
``nav_msgs/Path`` on ``~/path`` (positions of P in the base frame; LINs through them,
``path_max_velocity``/``path_max_acceleration``), a task YAML (``config/tasks/*.yaml``) as
``std_msgs/String`` on ``~/task``. These requests share the worker, preemption and outcomes with
the motion goals; their summary adds ``path_metrics`` (max/RMS 3-D error of P against the path,
residual vibration) for uncompensated, static-only and full compensation.
"""

from __future__ import annotations

import threading
from dataclasses import replace
from typing import Any

import numpy as np
from nav_msgs.msg import Path as PathMsg
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg

from flexarm_ros.description.motion import Motion
from flexarm_ros.errors import ConfigError
from flexarm_ros.execution.jobs import Job, JobQueue, Outcome, Submitted
from flexarm_ros.execution.validation import TrajectoryRejectedError, msg_to_trajectory
from flexarm_ros.model import RfeModel
from flexarm_ros.nodes.arm_state import ArmMovingError, approach_settings, reanchor, start_of
from flexarm_ros.nodes.delivery import ArmWatch, ControllerDelivery
from flexarm_ros.nodes.diagnostics import DiagnosticsPublisher, NodeStatus
from flexarm_ros.nodes.guards import (
    guarded,
    guarded_parameters,
    guarded_service,
    quoted_input,
)
from flexarm_ros.nodes.learning import LearnService, RunMeasurements, refit_names
from flexarm_ros.nodes.messages import to_json, trajectory_to_msg
from flexarm_ros.nodes.motions import (
    MAX_DURATION_S,
    InputBounds,
    load_mapping,
    motion_from,
    motion_from_text,
    quote,
)
from flexarm_ros.nodes.parameters import (
    LEARNED_METHODS,
    declare,
    settings_from,
)
from flexarm_ros.nodes.plan_requests import (
    Delivery,
    LearnedPlanners,
    PlanRequest,
    done_summary,
    learned_summary,
    minimum_time_task,
    run_request,
    spatial_settings,
    stopped_summary,
)
from flexarm_ros.nodes.planner_parameters import PARAMETERS
from flexarm_ros.nodes.process import run_node
from flexarm_ros.nodes.recording import LATCHED, NodeRecorder
from flexarm_ros.nodes.robot_models import RobotModels
from flexarm_ros.planner import PlanResult
from flexarm_ros.planner.cycle_path import minimum_time_path
from flexarm_ros.planner.path_compensation import (
    check_task,
    compensate_trajectory,
    plan_path,
    reference_from_trajectory,
)
from flexarm_ros.planner.settings import corrected_drives
from flexarm_ros.planner.tasks import TaskError, build_reference, parse_task, task_from_points


class PlannerNode(Node):
    """Plans in a worker thread; publishes latched trajectories, delivers to a controller."""

    def __init__(self, **kwargs: Any) -> None:
        """Declare parameters, wire publishers, the goal subscription, the services, the plan
        worker and (with ``plan_on_start``) a one-shot timer that starts the first plan once
        spinning. ``kwargs`` go to :class:`rclpy.node.Node` (e.g. ``context``,
        ``parameter_overrides``)."""
        super().__init__("planner", **kwargs)
        declare(self, PARAMETERS)
        self._learned, self._models = LearnedPlanners(), RobotModels()
        self._bounds = InputBounds(*(int(self.get_parameter(name).value) for name in (
            "max_goal_bytes", "max_goal_depth", "max_goal_aliases", "max_file_bytes")))
        self._request(self._values(), "check")  # fail at start on bad parameters
        self.add_on_set_parameters_callback(guarded_parameters(self._check_parameters))
        self._lock = threading.Lock()  # guards _latest (the worker and the executor)
        self._latest: Delivery | None = None
        self.recorder = NodeRecorder(self, self.get_parameter("bag_dir").value)
        rec = self.recorder
        depth = int(self.get_parameter("queue_depth").value)
        self._trajectory_pub = rec.publisher(
            JointTrajectoryMsg, self.get_parameter("trajectory_topic").value, LATCHED)
        self._nominal_pub = rec.publisher(
            JointTrajectoryMsg, self.get_parameter("nominal_topic").value, LATCHED)
        self._summary_pub = rec.publisher(String, "~/plan_summary", LATCHED)
        self._rejection_pub = rec.publisher(String, "~/rejections", QoSProfile(depth=depth))
        self.status = NodeStatus("planner")
        self._diagnostics = DiagnosticsPublisher(self, self.status, "flexarm")
        self.arm = ArmWatch(self, rec, lambda: self._models.get(self._values()), self.status)
        self._delivery = ControllerDelivery.of(self, rec, self.arm.not_at_start)
        measured = RunMeasurements(self, rec, tuple(self._models.get(self._values()).drive_names))
        self.arm.listeners.append(measured.on_joint_state)
        self.learning = LearnService(self, measured, lambda model, label, settings, work: PlanRequest(
            model, None, label, settings, "learn", spatial=work), self._submit, self.arm.pose)
        rec.subscription(String, "~/goal", self._guard(self._on_goal, "goal"),
                         QoSProfile(depth=depth))
        self._max_points = int(self.get_parameter("max_points").value)
        max_bytes = int(self.get_parameter("max_message_bytes").value)
        for topic, msg_type, callback in (
                ("~/rigid_trajectory", JointTrajectoryMsg, self._on_rigid_trajectory),
                ("~/path", PathMsg, self._on_path)):
            rec.subscription(msg_type, topic, self._guard(callback, topic[2:]), QoSProfile(depth=depth),
                             max_bytes=max_bytes, on_oversize=self._oversize(topic, max_bytes))
        rec.subscription(String, "~/task", self._guard(self._on_task, "task"),
                         QoSProfile(depth=depth))
        services = QoSProfile(depth=depth)
        for name, serve in (("~/replan", self._on_replan), ("~/cancel", self._on_cancel),
                            ("~/execute", self._on_execute), ("~/learn", self.learning.serve)):
            self.create_service(Trigger, name, guarded_service(
                serve, name[2:], lambda text: self.get_logger().error(text)), qos_profile=services)
        self.jobs: JobQueue[PlanRequest] = JobQueue(
            self._run, self._on_outcome, name="planner-worker", on_error=self._on_outcome_error)
        self._start_timer = None
        if self.get_parameter("plan_on_start").value:
            self._start_timer = self.create_timer(0.0, self._guard(self._on_start, "start"))

    # -- parameters ------------------------------------------------------------------------
    def _values(self, changes: list[Parameter] | None = None) -> dict[str, Any]:
        """Current parameter values, with ``changes`` (a pending set) applied."""
        values = {p.name: self.get_parameter(p.name).value for p in PARAMETERS}
        values.update({p.name: p.value for p in changes or [] if p.name in values})
        return values

    def _request(self, values: dict[str, Any], source: str, motion: Motion | None = None,
                 label: str = "", model: RfeModel | None = None,
                 pose: np.ndarray | None = None) -> PlanRequest:
        """Build (and so validate) a plan request with its model (built here once unless
        given), approaching the motion's start from the arm's ``pose``; raises ConfigError
        naming the parameter."""
        model = model or self._models.get(values)  # parsed once per robot
        cfg = model.config
        if motion is None:
            motion, label = motion_from(values, self._bounds, model.drive_names,
                                        model.prismatic_drives)
        plain = settings_from(values)
        corrected_drives(model, plain)  # a preset's drive the robot lacks: refused here
        refit_names(values["learn_refit"])  # ~/learn's: refused at set time too
        settings = approach_settings(plain, start_of(motion, model.drive_names), pose,
                                     model.drive_names, model.prismatic_drives)
        learned = None
        if values["method"] in LEARNED_METHODS:
            if settings is not plain:
                raise ConfigError("method: the learned planner plans from the motion's start, "
                                  "and the arm rests elsewhere; send the motion as a ~/goal")
            learned = self._learned.get(values, cfg, motion)
        bound = None
        if values["minimise_time"]:
            if settings is not plain or learned is not None:
                raise ConfigError("minimise_time: plans from rest at the motion's start with the "
                                  "preset's optimiser; the arm rests elsewhere (send the motion "
                                  "as a ~/goal) or method is learned (set method '')")
            bound = float(values["residual_bound"])
        return PlanRequest(model, motion, label, settings, source, learned=learned,
                           residual_bound=bound)

    def _check_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Refuse a change that would make the next plan fail to set up."""
        try:
            values = self._values(params)
            if self._models.read_later(values, self._robot_read):  # parsed off the executor
                return SetParametersResult(successful=True)
            req = self._request(values, "check")
            if (values["learned_model"] and req.learned is None
                    and any(p.name == "learned_model" for p in params)):
                self._learned.load(values["learned_model"], req.model.config)  # read it now
        except ConfigError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _robot_read(self, error: ConfigError | None) -> None:
        """A robot_description read off the executor: a bad one is refused on ~/rejections."""
        if error is not None:
            self._reject(str(error), "robot_description", "robot_description")

    # -- requests --------------------------------------------------------------------------
    def _on_start(self) -> None:
        """One-shot: the first plan (``plan_on_start``), once the node spins."""
        self._start_timer.cancel()
        try:
            self._submit(self._from_here(self._values(), "start"))
        except ConfigError as err:  # e.g. the motion file vanished since the start check
            self.get_logger().error(f"no plan at start: {err}")

    def _on_replan(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """``~/replan``: queue a plan of the current parameters; answer at once."""
        try:
            req = self._from_here(self._values(), "replan")
        except ConfigError as err:
            moving = isinstance(err, ArmMovingError)
            response.success, response.message = False, f"{'' if moving else 'invalid parameters: '}{err}"
            return response
        response.success, response.message = self._submit(req)
        return response

    def _on_cancel(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """``~/cancel``: stop the running and the queued plan; answer at once."""
        stopped = self.jobs.cancel("cancelled by ~/cancel")
        response.success = bool(stopped)
        response.message = (f"cancelled plan(s) {stopped}" if stopped
                            else "nothing to cancel: no plan running or queued")
        return response

    def _on_goal(self, msg: String) -> None:
        """``~/goal``: queue the motion in the message (YAML/JSON), or refuse it."""
        try:
            values = self._values()
            model = self._models.get(values)
            motion, label = motion_from_text(msg.data, self._bounds, model.drive_names,
                                             model.prismatic_drives)
            req = self._from_here(values, "goal", model, lambda pose, source: self._request(
                values, source, *reanchor(motion, pose, model.drive_names, label), model, pose))
        except ConfigError as err:
            self._reject(str(err), msg.data)
            return
        self._submit(req)

    def _guard(self, callback: Any, source: str) -> Any:
        """``callback`` whose exceptions are refusals on ~/rejections naming ``source``."""
        return guarded(callback, source,
                       lambda reason, args: self._reject(reason, quoted_input(args), source))

    def _from_here(self, values: dict[str, Any], source: str, model: RfeModel | None = None,
                   make: Any = None) -> PlanRequest:
        """``make(pose, source)`` (default: the parameters' motion) from the arm's pose."""
        model = model or self._models.get(values)
        return self.arm.request(model, make or (
            lambda pose, src: self._request(values, src, model=model, pose=pose)), source)

    def _oversize(self, topic: str, limit: int) -> Any:
        """The refusal of a ``topic`` sample larger than ``max_message_bytes`` (not decoded)."""
        source = topic.removeprefix("~/")

        def refuse(size: int) -> None:
            self._reject(f"{source}: {size} bytes exceed max_message_bytes ({limit})",
                         f"{size} bytes", source)
        return refuse

    def _reject(self, reason: str, data: str, source: str = "goal") -> None:
        """Log a refused goal and publish the reason on ``~/rejections``."""
        reason = quote(reason, 500)
        self.get_logger().warning(f"{source} rejected: {reason}")
        self.status.count("rejections", warning=f"{source} rejected: {quote(reason, 80)}")
        self._rejection_pub.publish(String(data=to_json(
            {"reason": reason, "source": source, "data": quote(data)})))

    # -- tasks in space and filter mode ---------------------------------------------------
    @staticmethod
    def _spatial_settings(values: dict[str, Any], reference: Any, hold: float,
                          task_limits: tuple[float, float] | None, model: RfeModel,
                          pose: Any) -> Any:
        """:func:`spatial_settings`, approaching the reference's start from the arm's
        ``pose`` (of ``model``'s drives)."""
        return approach_settings(spatial_settings(values, reference, hold, task_limits),
                                 start_of(reference, model.drive_names), pose,
                                 model.drive_names, model.prismatic_drives)

    def _submit_spatial(self, source: str, label: str, work: Any) -> None:
        """Queue a task/filter job; ``work(model, values, pose, progress)`` -> (result,
        extras), ``pose`` where the arm rests."""
        values = self._values()

        def make(pose: Any, src: str) -> PlanRequest:
            return PlanRequest(model, None, label, settings_from(values), src,
                               spatial=lambda m, progress: work(m, values, pose, progress))
        try:
            model = self._models.get(values)
            req = self._from_here(values, source, model, make)
        except ConfigError as err:
            self._reject(str(err), label, source)
            return
        self._submit(req)

    def _on_rigid_trajectory(self, msg: JointTrajectoryMsg) -> None:
        """``~/rigid_trajectory``: compensate an upstream rigid trajectory (filter mode)."""
        try:
            traj = msg_to_trajectory(msg, max_duration=MAX_DURATION_S, max_points=self._max_points)
        except TrajectoryRejectedError as err:
            self._reject(str(err), f"JointTrajectory with {len(msg.points)} points",
                         "rigid_trajectory")
            return
        names = list(msg.joint_names)

        def work(model: Any, values: dict[str, Any], pose: Any, progress: Any,
                 ) -> tuple[PlanResult, dict]:
            hold = float(values["filter_hold"])
            settings = self._spatial_settings(values, reference_from_trajectory(model, traj), hold,
                                              None, model, pose)
            out, p = compensate_trajectory(model, traj, hold=hold, settings=settings,
                                           progress=progress)
            return replace(p.result, trajectory=out.reordered(names)), p.summary()["path_metrics"]

        self._submit_spatial("rigid_trajectory", f"rigid trajectory, {len(msg.points)} points, "
                             f"{traj.duration:.3g} s", work)

    def _on_path(self, msg: PathMsg) -> None:
        """``~/path``: P through the poses' positions (LINs) and, where the robot has the
        drives, their orientations, compensated."""
        if len(msg.poses) > self._max_points:
            self._reject(f"path: {len(msg.poses)} poses exceed max_points ({self._max_points})",
                         f"Path with {len(msg.poses)} poses", "path")
            return
        values = self._values()
        points = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                           for p in msg.poses], dtype=float).reshape(-1, 3)
        quats = np.array([[p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z,
                           p.pose.orientation.w] for p in msg.poses], dtype=float).reshape(-1, 4)
        try:
            task = task_from_points(points, max_trans_vel=values["path_max_velocity"],
                                    max_trans_acc=values["path_max_acceleration"],
                                    hold=float(values["filter_hold"]), orientations=quats)
        except TaskError as err:
            self._reject(str(err), f"Path with {len(msg.poses)} poses", "path")
            return
        self._submit_task(task, "path", f"path of {len(points)} waypoints")

    def _on_task(self, msg: String) -> None:
        """``~/task``: a task YAML (as ``config/tasks/*.yaml``), compensated."""
        try:
            data = load_mapping(msg.data, "task", self._bounds)
            task = parse_task(data, "task")
        except (ConfigError, TaskError) as err:
            self._reject(str(err), msg.data, "task")
            return
        self._submit_task(task, "task", task.description or f"task of {len(task.commands)} motions")

    def _submit_task(self, task: Any, source: str, label: str) -> None:
        def work(model: Any, values: dict[str, Any], pose: Any, progress: Any,
                 ) -> tuple[PlanResult, dict]:
            check_task(model, task, values["memory_budget"])  # before the inverse kinematics
            reference = build_reference(model, task).reference()
            limits = (task.max_velocity, task.max_acceleration)

            def plan_for(ref: Any) -> Any:
                settings = self._spatial_settings(values, ref, task.hold, limits, model, pose)
                return plan_path(model, ref, hold=task.hold, settings=settings, progress=progress)
            if task.path_error_bound is not None:  # the shortest LIN/CIRC (issue 22)
                best, search = minimum_time_path(model, task, plan_for, task.minimise_time,
                                                 task.path_error_bound)
                return best.plan.result, {**best.plan.summary()["path_metrics"],
                                          "minimise_time": search}
            if task.minimise_time is not None:  # the shortest PTP (issue 22)
                return minimum_time_task(model, reference, values, pose, limits,
                                         task.minimise_time, progress)
            p = plan_for(reference)
            return p.result, p.summary()["path_metrics"]

        self._submit_spatial(source, label, work)

    # -- the plan worker -------------------------------------------------------------------
    def _submit(self, req: PlanRequest) -> tuple[bool, str]:
        """Queue ``req`` for the worker; it preempts the running and the queued plan. Returns
        the answer for a service caller."""
        message = ""

        def announce(submitted: Submitted) -> None:  # logged before the plan can start
            nonlocal message
            preempted = submitted.preempts
            message = f"plan {submitted.job.number} queued" + (
                f"; it preempts plan(s) {preempted}" if preempted else "")
            self.get_logger().info(f"{message} ({req.source}: {req.label})")

        if self.jobs.submit(req, announce=announce) is None:
            return False, "shutting down"
        return True, message

    def _progress(self, job: Job[PlanRequest]) -> Any:
        """The progress callback for plan(): stops the plan when asked to (raises
        JobCancelledError), and logs."""
        def report(evaluation: int, best: float, elapsed: float) -> None:
            job.check()
            self.get_logger().info(f"planning {job.number} ({job.request.label}): evaluation "
                                   f"{evaluation}, best F {best:.4g}, {elapsed:.1f} s")
        return report

    def _run(self, job: Job[PlanRequest]) -> Any:
        """The work of one plan (in the worker): :func:`run_request` with this node's progress
        reports (which stop it when asked to) and log."""
        req = job.request
        self.get_logger().info(f"plan {job.number} ({req.source}) started: {req.label}")
        self.status.set("planning", plan=job.number, source=req.source, motion=req.label)
        return run_request(req, self._progress(job),
                           lambda text: self.get_logger().warning(f"plan {job.number}: {text}"))

    def _on_outcome(self, job: Job[PlanRequest], outcome: Outcome) -> None:
        """Publish a plan's outcome: the trajectories and summary of a finished one, the
        summary of one that failed or was stopped. Once shutting down (SIGINT, SIGTERM) only
        the summary, status ``interrupted`` (see :meth:`destroy_node`)."""
        req = job.request
        self.status.set("idle")
        if self.jobs.closed:
            self._stopped(job, "interrupted", "the planner node was shut down (SIGINT/SIGTERM) "
                          + ("while planning" if outcome.started else "before the plan started"))
            return
        if outcome.status == "done":
            if req.spatial is not None:
                result, extras = outcome.result
                self._publish(job, result, extras)
            elif req.predicts:
                self._publish_learned(job, outcome.result)
            else:
                self._publish(job, outcome.result)
            return
        if outcome.status == "failed":
            self.get_logger().error(f"plan {job.number} ({req.source}) failed: {outcome.error}")
            self._stopped(job, "failed", str(outcome.error))
            return
        reason = (f"preempted by plan {outcome.by}" if outcome.status == "preempted"
                  else outcome.reason)
        self._stopped(job, outcome.status, reason + ("" if outcome.started
                                                     else " before it started"))

    def _on_outcome_error(self, job: Job[PlanRequest], err: BaseException) -> None:
        """Publishing an outcome raised: log it (the worker carries on)."""
        self.get_logger().error(f"plan {job.number}: publishing its outcome failed: {err}")

    def _publish_learned(self, job: Job[PlanRequest], a: Any) -> None:
        """Publish the prediction ``a`` of method ``learned`` and its summary."""
        req = job.request
        self._nominal_pub.publish(trajectory_to_msg(a.nominal_trajectory))
        self._trajectory_pub.publish(trajectory_to_msg(a.trajectory))
        with self._lock:
            self._latest = Delivery(job.number, a)
        self.learning.published(job.number, req, a)
        if self._delivery is not None:
            self._delivery.offer(job.number, a.trajectory)
        self.get_logger().info(f"plan {job.number} ({req.source}) done: {req.label}: learned, "
                               f"inference {1e3 * a.inference_time:.1f} ms")
        self._summary_pub.publish(String(data=to_json(
            learned_summary(job.number, req, a, self._trajectory_pub.topic))))

    def _stopped(self, job: Job[PlanRequest], status: str, reason: str) -> None:
        """Publish the summary of a plan that did not finish (``status`` and why)."""
        if status != "failed":
            self.get_logger().info(f"plan {job.number} ({job.request.source}) {status}: {reason}")
        else:
            self.status.set(warning=f"plan {job.number} failed: {quote(reason, 80)}")
        self._summary_pub.publish(String(data=to_json(
            stopped_summary(job.number, job.request, status, reason))))

    def _publish(self, job: Job[PlanRequest], result: PlanResult, extras: dict | None = None) -> None:
        """Publish the trajectories (latched; to the controller if matched), then the summary
        (with ``extras``: the path metrics of a task or filter job)."""
        req, number = job.request, job.number
        # the nominal first: a simulator pairs the trajectory with the latest nominal
        self._nominal_pub.publish(trajectory_to_msg(result.nominal_trajectory))
        self._trajectory_pub.publish(trajectory_to_msg(result.trajectory))
        with self._lock:
            self._latest = Delivery(number, result)
        self.learning.published(number, req, result)
        if self._delivery is not None:
            self._delivery.offer(number, result.trajectory)
        topics = {"trajectory_topic": self._trajectory_pub.topic,
                  "nominal_topic": self._nominal_pub.topic,
                  "controller_topic": None if self._delivery is None else self._delivery.topic}
        summary = done_summary(number, req, result, topics, extras)
        after = result.metrics_after
        self.status.set(warning="", last_plan=number, objective_after=result.objective_after,
                        reduction_percent=summary["reduction_percent"],
                        **{k: after[k] for k in ("rms_3d_error_m", "peak_residual_deflection_m")
                           if k in after})
        self.get_logger().info(
            f"plan {number} ({req.source}) done: {req.label}: objective {summary['objective']} "
            f"F {result.objective_before:.4g} -> {result.objective_after:.4g} "
            f"({summary['reduction_percent']:.1f} % reduction), {result.evaluations} evaluations, "
            f"{result.wall_time:.2f} s")
        self._summary_pub.publish(String(data=to_json(summary)))

    # -- delivery (:mod:`flexarm_ros.nodes.delivery`) -------------------------------------
    def _on_execute(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """``~/execute``: send the latest plan again (to the controller, or on the latched
        trajectory topic when there is no ``controller_name``); if the arm is not at its start,
        plan that request again from where the arm is (sent when done)."""
        with self._lock:
            latest = self._latest
        if latest is None:
            response.success, response.message = False, "no plan yet: call ~/replan or send a ~/goal"
            return response
        reason = self.arm.not_at_start(latest.result.trajectory)
        if reason is not None:
            try:
                req = self.arm.request_again("execute")
            except ConfigError as err:
                response.success, response.message = False, f"{reason}; no new plan: {err}"
                return response
            ok, message = self._submit(req)
            response.success = ok
            response.message = (f"plan {latest.number}: {reason}; {message}: the same request "
                                "from where the arm is, sent when done")
            return response
        if self._delivery is not None:
            response.success, response.message = self._delivery.resend()
            return response
        self._trajectory_pub.publish(trajectory_to_msg(latest.result.trajectory))
        response.success = True
        response.message = f"plan {latest.number} published again on {self._trajectory_pub.topic}"
        return response

    # -- shutdown --------------------------------------------------------------------------
    def destroy_node(self) -> None:
        """Stop a running plan (within one chunk; its summary says ``interrupted`` and is
        awaited by the subscribers, up to 2 s), close the bag, destroy."""
        self.jobs.close("shutdown")
        self._summary_pub.publisher.wait_for_all_acked(Duration(seconds=2.0))
        self.recorder.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Run the planner node until Ctrl-C / SIGTERM / external shutdown; exit 2 on bad
    parameters."""
    run_node("planner", __doc__, PARAMETERS, PlannerNode, args)


if __name__ == "__main__":
    main()
