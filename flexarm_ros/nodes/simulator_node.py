"""The ``simulator`` node: executes joint trajectories on the RFE model of the flexible arm.

``ros2 run flexarm_ros simulator [--ros-args --params-file config/simulator.yaml -p name:=value]``

It plays the role of the arm plus its ``joint_trajectory_controller``:

* Subscribes ``trajectory_msgs/JointTrajectory`` on ``trajectory_topic`` ('' = none) and, with
  ``controller_name`` set, on ``/<controller_name>/joint_trajectory`` (reliable, volatile, as
  ``joint_trajectory_controller`` subscribes), so that it stands in for a controller of that
  name (use ``trajectory_topic: ''`` then, or it executes both copies). On ``trajectory_topic``, with
  ``trajectory_qos: both`` (default) through two reliable subscriptions, one transient local
  (gets a latched trajectory published before the simulator started) and one volatile (the only
  kind a volatile publisher can talk to: a transient-local subscription is incompatible with a
  volatile publisher); a sample reaching both is handled once. A volatile publisher logs one
  "incompatible QoS" warning about the transient-local subscription; ``transient_local`` or
  ``volatile`` keep only one subscription.
* Validates every message (:func:`flexarm_ros.execution.validation.msg_to_trajectory`: at most
  ``max_message_bytes`` before decoding and ``max_points``, joint names a permutation of the
  robot's drives (its URDF's movable joints, ``RfeModel.drive_names``), consistent lengths,
  strictly increasing times, finite values, ``max_duration``,
  the one limits check (``check_limits``: the URDF's position, velocity and effort limits,
  positions narrowed by ``position_min_deg``/``position_max_deg``, velocities and accelerations
  by ``max_velocity``/``max_acceleration``), velocities consistent with the positions within
  ``velocity_tolerance``). A bad one is rejected: a logged reason and a JSON ``{"reason", ...}``
  on ``~/rejections``; the node keeps running.
* Executes an accepted trajectory with the core (:mod:`flexarm_ros.execution.run`): the drives
  follow the trajectory (``sample()``, quintic Hermite like the controller), then stay at its last
  point for ``hold_time`` s; the flexible coordinates start from the static equilibrium for the
  first trajectory, and from the flexible state at its start for later ones. The integration
  runs in a worker thread, so the executor keeps publishing: the trajectory starts at the next
  frame (``real_time_factor: 0``: the simulated clock waits for the integration) or, paced,
  after a lead of three times the predicted integration time plus 50 ms (the prediction is
  calibrated at start and follows the last runs; if the integration is late anyway, the
  trajectory joins at the instant it should have reached by then,
  with a warning). A new trajectory replaces the
  running one from its start (the running one is reported as ``preempted``) and one that was
  still waiting to start (``preempted`` with ``executed_s`` 0).
* Every trajectory received gets exactly one outcome: a rejection on ``~/rejections``, or a
  summary with ``status`` ``completed`` or ``preempted`` on ``~/tracking_summary``.
* Publishes on a timer at ``publish_rate`` the state interpolated (linearly) in the precomputed
  run: ``/joint_states`` (drives + flexible coordinates ``model.flex_names``; efforts = drive
  moments, 0 for the flexible ones), ``~/end_effector_pose`` (P in ``base_frame``, identity
  orientation), ``~/reference_pose`` (P of the rigid arm at the same drive angles) and
  ``~/tip_deflection`` (end of the first flexible link minus its rigid position, in its
  undeformed frame ``link3_frame``, default that link's URDF frame; the paper's link 3: x along
  the link, z up-normal). While idle it publishes the resting state: at start the static
  equilibrium at ``initial_positions_deg`` -- one value per drive in the model's drive order
  (the spec's ``drives:``, else the URDF's movable joints in chain order; degrees, metres for a
  prismatic drive), or, if empty, the start pose of the robot's default motion (``motion.yaml``
  beside its spec; the paper arm: ``config/motions/paper_90.yaml``), so that the planner's
  first plan starts where the arm rests; without one, the URDF's zero pose.
* Time: ``real_time_factor`` > 0 paces the simulated time to the wall clock (stamps from the
  node's clock). ``real_time_factor: 0`` runs trajectories as fast as possible (one frame per
  millisecond timer tick, frames ``1/publish_rate`` apart in simulated time), publishes
  ``/clock`` (``rosgraph_msgs/Clock``) and stamps everything with that simulated time (from 0);
  while idle the simulated time passes at wall-clock pace.
* After each trajectory (end of the hold, or preemption): one log line and a JSON summary on
  ``~/tracking_summary`` (latched): max and RMS radial error |r_P - r_P^0| and max 3D error of P
  against the rigid arm at the commanded angles, peak residual deflection of link 3 during the
  hold (largest distance from its value at the end of the hold), peak drive moments. A
  compensated trajectory deliberately moves the rigid arm off the desired path, so the errors
  that matter for it are against the *nominal* path: the simulator also listens (latched) to
  ``reference_topic`` (default the planner's nominal trajectory) and, when the latest reference
  has the same duration as the executed trajectory, adds the same figures against the rigid arm
  at the reference angles under ``"nominal"`` (eq. 7-8 of the paper). The two arrive on
  separate topics in either order: a reference that comes after its trajectory's summary went
  out (a fast run, real_time_factor 0) makes the summary go out again, with ``"nominal"``.

Everything published and received is recorded into one bag (:mod:`.recording`).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg

from flexarm_ros.description.limits import DriveLimits
from flexarm_ros.errors import ConfigError
from flexarm_ros.execution.clock import SimClock, seconds_per_step
from flexarm_ros.execution.jobs import Job, JobQueue, Outcome
from flexarm_ros.execution.metrics import rest_state, tracking_line
from flexarm_ros.execution.plant import delayed, noisy_state, plant_model, plant_parameter
from flexarm_ros.execution.run import (
    ArmState,
    Execution,
    reference_path,
    resting_state,
    simulate_run,
)
from flexarm_ros.execution.validation import (
    StartState,
    TrajectoryRejectedError,
    msg_to_trajectory,
)
from flexarm_ros.model import SimulationError
from flexarm_ros.nodes.diagnostics import DiagnosticsPublisher, NodeStatus
from flexarm_ros.nodes.guards import guarded, guarded_parameters
from flexarm_ros.nodes.messages import (
    clock_msg,
    joint_state_msg,
    pose_msg,
    seconds_to_time,
    to_json,
    vector_msg,
)
from flexarm_ros.nodes.parameters import (
    declare,
    initial_positions,
    limits_from,
    position_limits,
)
from flexarm_ros.nodes.process import run_node
from flexarm_ros.nodes.recording import LATCHED, DuplicateFilter, NodeRecorder
from flexarm_ros.nodes.robot_models import RobotModels
from flexarm_ros.nodes.robot_state import RobotStatePublisher
from flexarm_ros.nodes.simulator_parameters import PARAMETERS
from flexarm_ros.trajectory import JointTrajectory

TRAJECTORY_QOS = ("both", "transient_local", "volatile")
FAST_TICK_S = 0.001
"""Timer period while a trajectory runs with real_time_factor 0 (one frame per tick)."""


@dataclass
class _Next:
    """An accepted trajectory waiting to start at simulated time ``start_at`` from ``state``;
    the worker fills ``execution`` (or ``error``)."""

    number: int
    traj: JointTrajectory
    start_at: float
    hold_time: float
    state: ArmState
    moved: bool
    msg_points: int
    joint_names: list[str]
    execution: Execution | None = None
    error: str | None = None


class SimulatorNode(Node):
    """Validates, simulates and replays joint trajectories; see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        """Declare parameters, build the model and the resting state, wire subscriptions,
        publishers, the integration worker and the publish timer. ``kwargs`` go to
        :class:`rclpy.node.Node`."""
        super().__init__("simulator", **kwargs)
        declare(self, PARAMETERS)
        p = {q.name: self.get_parameter(q.name).value for q in PARAMETERS}
        if p["trajectory_qos"] not in TRAJECTORY_QOS:
            raise ConfigError(f"trajectory_qos: {p['trajectory_qos']!r} is not one of {list(TRAJECTORY_QOS)}")
        self._plant = plant_parameter(p["plant"])
        spec = RobotModels().get(p)  # a URDF it cannot take: one ConfigError line
        self._model = spec if self._plant is None else plant_model(spec.config, self._plant)
        if self._plant is not None:  # recorded in the bag's parameter snapshot with the rest
            self.declare_parameter("plant_description", self._plant.text,
                                   ParameterDescriptor(read_only=True, description="the plant"))
            self._noise = self._plant.noise.rng()
        self._drives = tuple(self._model.drive_names)
        self._position_limits(p)  # fail at start on bad limits
        self.add_on_set_parameters_callback(guarded_parameters(self._check_parameters))
        self._sim_clock = SimClock(float(p["publish_rate"]), float(p["real_time_factor"]), 0.0)
        self._max_points = int(p["max_points"])
        flexible = self._model.flexible_links
        self._base_frame = p["base_frame"]
        self._link3_frame = p["link3_frame"] or (flexible[0].frame if flexible else p["base_frame"])
        self._names = (*self._model.drive_names, *self._model.flex_names)  # URDF joints + flexible
        self._rest = resting_state(self._model, initial_positions(p, self._model))
        self._active: Execution | None = None
        self._active_start = 0.0  # simulated time at tau = 0 of the active execution
        self._active_stamp = 0.0  # its header stamp (s) at tau = 0
        self._moved = False  # has any trajectory started (then the flexible state carries on)
        self._reference: JointTrajectory | None = None
        self._reference_count = 0  # references received: one that comes during an integration
        # the last summary published (execution, status, executed s), and whether it must be
        # published again because its reference (nominal) came after it
        self._finished: tuple[Execution, str, float] | None = None
        self._summarise_again = False
        self._count = 0
        self._sim_clock.step_s = seconds_per_step(self._model, self._rest)  # also compiles
        self._lock = threading.RLock()  # the state the worker and the executor share
        self._next: _Next | None = None

        self.recorder = rec = NodeRecorder(self, p["bag_dir"])
        self.status = NodeStatus("execution")  # on /diagnostics (diagnostics.py)
        self._diagnostics = DiagnosticsPublisher(self, self.status, "flexarm")
        sensor = QoSProfile(depth=100)  # 0.1 s of slack at 1 kHz (real_time_factor 0)
        depth = int(p["queue_depth"])
        self._joint_pub = rec.publisher(JointState, p["joint_states_topic"], sensor)
        self._pose_pub = rec.publisher(PoseStamped, "~/end_effector_pose", sensor)
        self._reference_pub = rec.publisher(PoseStamped, "~/reference_pose", sensor)
        self._tip_pub = rec.publisher(Vector3Stamped, "~/tip_deflection", sensor)
        self._clock_pub = rec.publisher(Clock, "/clock", sensor) if self._sim_clock.fast else None
        self._rejection_pub = rec.publisher(String, "~/rejections", QoSProfile(depth=depth))
        self._summary_pub = rec.publisher(String, "~/tracking_summary", LATCHED)
        self._robot_state = RobotStatePublisher(self, rec, self._model)
        # the reference first: a latched nominal published just before its trajectory is then
        # matched (and delivered) first when the simulator joins late, in the usual case
        if p["reference_topic"]:
            on_reference = guarded(self._on_reference, "reference", lambda reason, _args: (
                self.get_logger().warning(f"reference trajectory ignored: {reason}")))
            rec.subscription(JointTrajectoryMsg, p["reference_topic"], on_reference, LATCHED,
                             max_bytes=int(p["max_message_bytes"]),
                             on_oversize=self._on_oversize_reference)
        if p["trajectory_topic"]:
            self._subscribe(p["trajectory_topic"], p["trajectory_qos"], depth)
        controller = p["controller_name"].strip("/")
        if controller:
            self._subscribe(f"/{controller}/joint_trajectory", "volatile", depth)
        # integrations of accepted trajectories (the latest wins) and scorings of finished ones
        # against a reference that came late (all run), one at a time off the executor
        self.jobs: JobQueue[_Next | Execution] = JobQueue(
            self._integrate, self._on_integrated, name="simulator-worker",
            on_error=lambda job, err: self.get_logger().error(f"simulator worker: {err}"))
        self._timer = self.create_timer(1.0 / self._sim_clock.rate, guarded(
            self._on_tick, "tick", lambda reason, _args: self.get_logger().error(reason, once=True)))
        self.get_logger().info(
            f"simulator ready: n = {self._model.n}, {len(self._names)} joints, idle at "
            f"{np.round(np.degrees(self._rest.theta), 3).tolist()} deg, {self._sim_clock.rate:g} Hz, "
            f"real_time_factor {self._sim_clock.rtf:g}")

    # -- wiring ----------------------------------------------------------------------------
    def _subscribe(self, topic: str, kind: str, depth: int) -> None:
        """The trajectory subscription(s) for ``trajectory_qos`` (see the module docstring)."""
        latched = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        volatile = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
        bag_qos = volatile if kind == "volatile" else LATCHED
        duplicates = DuplicateFilter() if kind == "both" else None
        bound = {"max_bytes": int(self.get_parameter("max_message_bytes").value),
                 "on_oversize": self._on_oversize}
        on_trajectory = guarded(self._on_trajectory, "trajectory", lambda reason, args: (
            self._reject(reason, [], len(getattr(args[0], "points", ())))))
        if kind in ("both", "transient_local"):
            quiet = SubscriptionEventCallbacks(incompatible_qos=self._on_incompatible_qos)
            self.recorder.subscription(JointTrajectoryMsg, topic, on_trajectory, latched,
                                       bag_qos=bag_qos, duplicates=duplicates,
                                       event_callbacks=quiet if kind == "both" else None, **bound)
        if kind in ("both", "volatile"):
            self.recorder.subscription(JointTrajectoryMsg, topic, on_trajectory, volatile,
                                       bag_qos=bag_qos, duplicates=duplicates, **bound)

    def _on_incompatible_qos(self, _event: Any) -> None:
        """Expected with trajectory_qos 'both': a volatile publisher cannot serve the
        transient-local subscription; the volatile one receives its messages."""
        self.get_logger().debug("volatile trajectory publisher: served by the volatile subscription")

    def _position_limits(self, values: dict[str, Any]) -> DriveLimits:
        """The URDF's limits with the positions narrowed by ``position_min_deg`` /
        ``position_max_deg``."""
        return position_limits(values, self._model.limits)

    def _check_parameters(self, params: list[Any]) -> Any:
        """Refuse position limits that are not finite, ordered and one (or one per drive)."""
        from rcl_interfaces.msg import SetParametersResult

        values = {q: self.get_parameter(q).value for q in ("position_min_deg", "position_max_deg")}
        values.update({q.name: q.value for q in params if q.name in values})
        try:
            self._position_limits(values)
        except ConfigError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _stamp_seconds(self, sim_time: float) -> float:
        """The header stamp (s) of the frame at simulated time ``sim_time``."""
        return self._sim_clock.stamp_seconds(
            sim_time, lambda: self.get_clock().now().nanoseconds * 1e-9)

    # -- states ----------------------------------------------------------------------------
    def _state_at(self, sim_time: float) -> ArmState:
        """The state the arm will be in at ``sim_time`` if nothing else arrives."""
        if self._active is None:
            return self._rest
        return self._active.state(sim_time - self._active_start)

    # -- trajectories in -------------------------------------------------------------------
    def _on_reference(self, msg: JointTrajectoryMsg) -> None:
        """Keep the latest reference (nominal) trajectory for the tracking summary."""
        try:
            reference = msg_to_trajectory(msg, joint_names=self._drives,
                                          max_points=self._max_points)
        except TrajectoryRejectedError as err:
            self.get_logger().warning(f"reference trajectory ignored: {err}")
            return
        with self._lock:
            self._reference = reference
            self._reference_count += 1
            # every execution that still lacks its nominal path: the running one (it came just
            # after its trajectory), the last one summarised (it came after the run ended: a fast
            # run), one integrated and waiting to start; one being integrated picks it up itself
            waiting = self._next.execution if self._next is not None else None
            for ex in {id(e): e for e in (self._active, self._finished and self._finished[0],
                                          waiting) if e is not None}.values():
                if ex.path is None:
                    self.jobs.submit(ex, preempting=False)

    def _on_oversize_reference(self, size: int) -> None:
        self.get_logger().warning(f"reference trajectory ignored: {size} bytes exceed "
                                  "max_message_bytes")

    def _on_oversize(self, size: int) -> None:
        """A trajectory sample larger than ``max_message_bytes``: refused without decoding."""
        limit = self.get_parameter("max_message_bytes").value
        self._reject(f"message: {size} bytes exceed max_message_bytes ({limit}); send the "
                     "trajectory at a lower sample rate", [], None)

    def _on_trajectory(self, msg: JointTrajectoryMsg) -> None:
        """Validate a trajectory against the state at its start and queue it for the worker
        (replacing one still waiting), or reject it."""
        hold = float(self.get_parameter("hold_time").value)
        last = msg.points[-1].time_from_start if len(msg.points) else None
        duration = 0.0 if last is None else last.sec + last.nanosec * 1e-9
        start_at = self._sim_clock.start_time(self._model, min(duration, 1e4), hold)
        with self._lock:
            state = self._state_at(start_at)
        try:
            traj = msg_to_trajectory(
                msg, joint_names=self._drives,
                limits=self._position_limits({q: self.get_parameter(q).value for q in (
                    "position_min_deg", "position_max_deg")}).with_rates(*limits_from(
                        self.get_parameter("max_velocity").value,
                        self.get_parameter("max_acceleration").value).per_drive(self._drives)),
                max_duration=self.get_parameter("max_duration").value,
                start_tolerance=math.radians(self.get_parameter("start_tolerance_deg").value),
                start=StartState(state.theta, state.theta_d, state.theta_dd),
                max_points=self._max_points,
                velocity_tolerance=float(self.get_parameter("velocity_tolerance").value))
        except (TrajectoryRejectedError, ConfigError, ValueError) as err:
            self._reject(str(err), list(msg.joint_names), len(msg.points))
            return
        with self._lock:
            self._count += 1
            job = _Next(self._count, traj, start_at, hold, state, self._moved, len(msg.points),
                        list(msg.joint_names))
            replaced, self._next = self._next, job
            self.jobs.submit(job)  # preempts the integration of the one it replaces
        if replaced is not None:
            self._outcome_unstarted(replaced, f"replaced by trajectory {job.number} before it started")
        if self._sim_clock.fast:
            self._timer.timer_period_ns = int(FAST_TICK_S * 1e9)

    def _reject(self, reason: str, joint_names: list[str], points: int | None) -> None:
        """Log a rejected trajectory and publish the reason on ``~/rejections``."""
        reason = reason if len(reason) <= 500 else reason[:500] + "..."
        self.get_logger().warning(f"trajectory rejected: {reason}")
        self.status.count("rejections", warning=f"trajectory rejected: {reason[:80]}")
        self._rejection_pub.publish(String(data=to_json({
            "reason": reason, "source": "trajectory", "joint_names": [n[:40] for n in joint_names[:20]],
            "points": points})))

    def _outcome_unstarted(self, job: _Next, reason: str) -> None:
        """The outcome of an accepted trajectory that never started."""
        self.get_logger().info(f"trajectory {job.number} preempted: {reason}")
        self._summary_pub.publish(String(data=to_json({
            "trajectory": job.number, "status": "preempted", "reason": reason,
            "duration_s": job.traj.duration, "executed_s": 0.0, "points": job.msg_points})))

    # -- the integration worker ------------------------------------------------------------
    @property
    def reference(self) -> JointTrajectory | None:
        """The latest reference (nominal) trajectory received, or None: what the tracking
        summaries also measure against."""
        with self._lock:
            return self._reference

    def _integrate(self, job: Job[_Next | Execution]) -> Any:
        """The worker's work: an accepted trajectory's run (its Execution and the reference
        count it was scored against), or a finished run's reference path (a late reference)."""
        item = job.request
        with self._lock:
            reference = self._reference
        if isinstance(item, Execution):
            return self._path(reference, item.traj, item.sim.t)
        delay = self._plant.delay if self._plant is not None else 0.0
        sim = simulate_run(self._model, delayed(item.traj, delay), max(item.hold_time - delay, 0.0),
                           item.state if item.moved else None)
        with self._lock:  # the latest: it may have come during the integration
            reference, seen = self._reference, self._reference_count
            self._sim_clock.observe(sim.wall_time, len(sim.t))
        rest = rest_state(self._model, sim.theta[-1])  # where it settles: the residual metrics
        return Execution(item.number, item.traj, sim, self._path(reference, item.traj, sim.t),
                         rest), seen

    def _on_integrated(self, job: Job[_Next | Execution], outcome: Outcome) -> None:
        """Hand a finished integration to the tick (``execution`` or ``error`` of its _Next),
        or a reference path to its execution. A preempted integration needs nothing: its
        trajectory's outcome went out when it was replaced."""
        item = job.request
        if isinstance(item, Execution):
            if outcome.status == "done" and outcome.result is not None:
                with self._lock:
                    item.path = item.path if item.path is not None else outcome.result
                    if self._finished is not None and self._finished[0] is item:
                        self._summarise_again = True  # its summary went out without it
            return
        if outcome.status == "failed":
            err = outcome.error
            with self._lock:
                item.error = (str(err) if isinstance(err, (SimulationError, ValueError))
                              else f"simulation failed: {err}")
        elif outcome.status == "done":
            execution, seen = outcome.result
            with self._lock:
                item.execution = execution
                if execution.path is None and self._reference_count != seen:
                    self.jobs.submit(execution, preempting=False)  # one came since: score it

    def _path(self, reference: JointTrajectory | None, traj: JointTrajectory,
              t: np.ndarray) -> np.ndarray | None:
        """The reference P path on ``t`` if the reference has the duration of ``traj``."""
        if reference is None or abs(reference.duration - traj.duration) > 1e-6:
            return None
        return reference_path(self._model, reference, t)

    def _finish(self, ex: Execution, status: str, executed: float) -> None:
        """Log and publish the tracking summary of ``ex``."""
        summary = ex.summary(status, executed)
        summary["start_stamp_s"] = self._active_stamp
        self.get_logger().info(f"trajectory {ex.number} {status}: {tracking_line(summary)}")
        nominal = summary["vs_nominal_path"] or {}
        self.status.set("idle" if status == "completed" else None, warning="", trajectory=ex.number,
                        outcome=status, **{f"{k}_vs_nominal_path": nominal.get(k) for k in
                                           ("rms_3d_error_m", "max_3d_error_m") if k in nominal},
                        peak_residual_deflection_m=summary.get("peak_residual_deflection_m"))
        self._summary_pub.publish(String(data=to_json(summary)))
        with self._lock:
            self._finished = (ex, status, executed)

    # -- states out ------------------------------------------------------------------------
    def _switch(self, job: _Next) -> bool:
        """Start ``job`` if its integration is done and its time has come; a failed one is
        rejected. Returns False while the clock must wait for it (real_time_factor 0)."""
        if job.error is not None:
            with self._lock:
                if self._next is job:
                    self._next = None
            self._reject(job.error, job.joint_names, job.msg_points)
            return True
        if job.execution is None:
            return not self._sim_clock.fast  # paced: the old state carries on; fast: the clock waits
        with self._lock:
            if self._next is not job:
                return True
            self._next = None
        if self._active is not None:
            self._finish(self._active, "preempted", job.start_at - self._active_start)
        late = self._sim_clock.now() - job.start_at
        if late > 1.0 / self._sim_clock.rate:
            self.get_logger().warning(f"trajectory {job.number} started {late:.3f} s late (the "
                                      "integration took longer than predicted)")
        with self._lock:
            self._active, self._active_start = job.execution, job.start_at
            self._moved = True
        self.status.set("executing", trajectory=job.number, outcome="running")
        self._active_stamp = self._stamp_seconds(job.start_at)
        self.get_logger().info(
            f"trajectory {job.number} accepted: {len(job.traj.t)} points, {job.traj.duration:g} s "
            f"+ {job.execution.end - job.traj.duration:g} s hold, simulated in "
            f"{job.execution.sim.wall_time * 1e3:.0f} ms")
        return True

    def _on_tick(self) -> None:
        """Advance the simulated time and publish the state; start a queued trajectory whose
        time has come, end a finished one."""
        upcoming = self._sim_clock.upcoming()
        with self._lock:
            job = self._next
            again, self._summarise_again = self._summarise_again, False
            finished = self._finished
        if again and finished is not None:  # the nominal came late: the summary again, with it
            self._finish(*finished)
        if job is not None and upcoming >= job.start_at - 1e-9 and not self._switch(job):
            return  # real_time_factor 0: the clock waits for the integration
        if self._sim_clock.fast:
            self._sim_clock.ticks += 1
        now = self._sim_clock.now()
        ex = self._active
        if ex is None:
            self._publish(self._rest, now)
            return
        tau = now - self._active_start
        if tau < ex.end - 1e-9:
            self._publish(ex.state(tau), now)
            return
        final = ex.state(ex.end)
        self._publish(final, now)
        with self._lock:
            self._active = None
            self._rest = final
        self._finish(ex, "completed", ex.end)
        if self._sim_clock.fast and self._next is None:
            self._timer.timer_period_ns = int(1e9 / self._sim_clock.rate)

    def _publish(self, f: ArmState, sim_time: float) -> None:
        """Publish one state (and /clock with real_time_factor 0), all with one stamp: the
        node-clock time of ``sim_time``, the instant the state is of (paced, the clock read
        when publishing lagged it by the tick's work: under load a state stamped just after a
        trajectory's end still showed the arm before it); on a plant, as its sensors measure
        it."""
        if self._plant is not None:
            f = noisy_state(f, self._plant.noise, self._noise)
        stamp = seconds_to_time(self._stamp_seconds(sim_time))
        if self._sim_clock.fast:
            self._clock_pub.publish(clock_msg(stamp))
        self._joint_pub.publish(joint_state_msg(
            stamp, self._names, np.r_[f.theta, f.phi], np.r_[f.theta_d, f.phi_d],
            np.r_[f.moments, np.zeros_like(f.phi)]))
        self._pose_pub.publish(pose_msg(stamp, self._base_frame, f.P))
        self._reference_pub.publish(pose_msg(stamp, self._base_frame, f.P_rigid))
        self._tip_pub.publish(vector_msg(stamp, self._link3_frame, f.tip))
        self._robot_state.publish(stamp, f)

    # -- shutdown --------------------------------------------------------------------------
    def destroy_node(self) -> None:
        """Stop the worker (an integration in progress is abandoned), close the bag, destroy."""
        self.jobs.close()
        self.recorder.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Run the simulator node until Ctrl-C / SIGTERM / external shutdown; exit 2 on bad
    parameters."""
    run_node("simulator", __doc__, PARAMETERS, SimulatorNode, args)


if __name__ == "__main__":
    main()
