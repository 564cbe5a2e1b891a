"""The planner's view of the arm (:class:`ArmWatch`) and its delivery of the latest plan to a
``joint_trajectory_controller`` (:class:`ControllerDelivery`).

:class:`ArmWatch` follows ``joint_states_topic`` (:class:`~flexarm_ros.nodes.arm_state.ArmFollower`;
the logic of where a plan starts is in :mod:`flexarm_ros.nodes.arm_state`).

The controller subscribes ``/<controller_name>/joint_trajectory`` reliable and volatile
(``SystemDefaultsQoS``), so a plan published before it (re)starts never reaches it, and a
volatile publisher cannot address one subscriber: every sample goes to every matched one.
:class:`ControllerDelivery` therefore

* sends a finished plan at once to every matched subscriber (positions, velocities,
  accelerations; effort only with ``include_effort``), and its feedforward moments on
  ``feedforward_topic`` (effort only, same times);
* watches the compatible subscribers of the controller topic (all but transient local, by
  endpoint GID, so a controller that restarts between two looks is a new one) and sends the
  latest plan again whenever a new one is matched -- **but only while the arm rests at that
  plan's start** (``ready``, from the followed joint states). ``joint_trajectory_controller``
  has no duplicate check: its ``topic_callback`` replaces the running trajectory with every
  valid message ("always replace old msg with new one", ros2_controllers
  joint_trajectory_controller.cpp), so a repeat would restart a plan that runs or command a
  controller that already executed it back to the start. At the start, a repeat to a
  controller that has the plan and has not moved means: execute it (the simulator does the
  same; away from the start it rejects the trajectory with the reason). Without joint states the
  plan goes to every new subscriber;
* sends again on ``~/execute`` (:meth:`resend`).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg

from flexarm_ros.errors import ConfigError
from flexarm_ros.nodes.arm_state import ArmFollower, moving_reason, resting_pose, start_reason
from flexarm_ros.nodes.diagnostics import NodeStatus
from flexarm_ros.nodes.guards import guarded
from flexarm_ros.nodes.messages import trajectory_to_msg
from flexarm_ros.nodes.parameters import Param
from flexarm_ros.nodes.recording import NodeRecorder
from flexarm_ros.trajectory import JointTrajectory

CONTROLLER_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.VOLATILE)
"""What ``joint_trajectory_controller`` subscribes with (system default: reliable, volatile)."""

MATCH_POLL_S = 0.1
"""How often the controller topic is checked for newly matched subscriptions."""

DELIVERY_PARAMETERS = (
    Param("controller_name", "", "joint_trajectory_controller to deliver to: publishes on "
          "/<controller_name>/joint_trajectory (reliable, volatile) to every subscriber, to new "
          "ones while the arm rests at the plan's start, and on ~/execute; '' = none",
          read_only=True),
    Param("include_effort", False, "put the feedforward moments in the controller's message too "
          "(only for a controller with the effort command interface)", read_only=True),
    Param("feedforward_topic", "/flexarm/feedforward", "feedforward drive moments (effort only, "
          "same times), sent with every controller delivery (reliable, volatile)", read_only=True),
    Param("joint_states_topic", "/joint_states", "sensor_msgs/JointState of the arm (or the "
          "controller's state topic): every request is planned from there (an approach to the "
          "motion's start; a ~/goal starts there); '' = plan from the motion's start",
          read_only=True),
    Param("rest_velocity", 1e-3, "fastest drive rate (rad/s; m/s) at which the arm counts as "
          "resting; a request while it moves faster is refused", low=0.0, high=1e3),
    Param("start_tolerance_deg", 0.5, "largest distance (deg; mm for a prismatic drive) of the "
          "arm from a plan's start at which the plan still goes to a new controller or on "
          "~/execute; farther, ~/execute plans again from where the arm is", low=0.0,
          high=360.0),
)
"""The planner's parameters of delivery and of following the arm (appended to its own)."""


class ArmWatch:
    """Follows the arm's joint states for a node with :data:`DELIVERY_PARAMETERS`; ``model()``
    is the robot of the current parameters. Remembers the latest request's maker, so that
    ``~/execute`` can plan it again from elsewhere (:meth:`request_again`)."""

    def __init__(self, node: Node, recorder: NodeRecorder, model: Callable[[], Any],
                 status: NodeStatus) -> None:
        self._node = node
        self._model = model
        self._status = status
        self._drives = tuple(model().drive_names)
        self._resting: bool | None = None
        self._latest: tuple[Any, Callable[[np.ndarray | None, str], Any]] | None = None
        self.follower = ArmFollower()
        self.listeners: list[Callable[[JointState], None]] = []  # every joint state, first
        self._said_no_state = False
        self.topic = node.get_parameter("joint_states_topic").value
        if self.topic:  # a joint state larger than max_message_bytes is not decoded
            limit = int(node.get_parameter("max_message_bytes").value)
            recorder.subscription(JointState, self.topic, guarded(
                                      self._on_joint_state, self.topic, self._log_refusal),
                                  QoSProfile(depth=10), max_bytes=limit,
                                  on_oversize=lambda size: self._node.get_logger().warning(
                                      f"joint state of {size} bytes ignored (max_message_bytes "
                                      f"{limit})", throttle_duration_sec=10.0))

    def _log_refusal(self, reason: str, _args: tuple[Any, ...]) -> None:
        """A joint state the follower could not take: one warning line, the node goes on."""
        self._node.get_logger().warning(f"joint state ignored: {reason}")

    def _on_joint_state(self, msg: JointState) -> None:
        """Follow the arm; the status says when it came to rest or started moving (``arm``,
        ``arm_since_s``: the joint state's stamp). The :attr:`listeners` get it first."""
        for listener in self.listeners:
            listener(msg)
        if (warning := self.follower.update(msg.name, msg.position, msg.velocity)) is not None:
            self._node.get_logger().warning(warning)
        try:
            pose = self.follower.pose(self._drives)
        except ConfigError:
            return
        if pose is None:
            return
        resting = moving_reason(pose, self._drives, self._param("rest_velocity")) is None
        if resting != self._resting:
            self._resting = resting
            stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            self._status.set(arm="resting" if resting else "moving", arm_since_s=stamp)

    def _param(self, name: str) -> Any:
        return self._node.get_parameter(name).value

    def pose(self, model: Any) -> np.ndarray | None:
        """Where the arm rests (:class:`~flexarm_ros.nodes.arm_state.ArmMovingError` while it
        moves); None, said once, before the first joint state: plans then start at the
        motion's start."""
        self._drives = tuple(model.drive_names)
        pose = resting_pose(self.follower, model.drive_names, self._param("rest_velocity"))
        if pose is None and not self._said_no_state:
            self._said_no_state = True
            self._node.get_logger().warning(
                f"no joint state on {self.topic or '(joint_states_topic is empty)'} yet: "
                "planning from the motion's start")
        return pose

    def request(self, model: Any, make: Callable[[np.ndarray | None, str], Any],
                source: str) -> Any:
        """``make(pose, source)``: the request from where the arm rests; remembered."""
        req = make(self.pose(model), source)
        self._latest = (model, make)
        return req

    def request_again(self, source: str) -> Any:
        """The latest request made again from where the arm rests now (ConfigError if none)."""
        if self._latest is None:
            raise ConfigError("no request to plan again")
        model, make = self._latest
        return make(self.pose(model), source)

    def not_at_start(self, trajectory: JointTrajectory) -> str | None:
        """Why ``trajectory`` should not go to a controller now (the arm is not at its start,
        or moves), or None."""
        model = self._model()
        try:
            pose = self.follower.pose(model.drive_names)
        except ConfigError as err:
            return str(err)
        return start_reason(pose, trajectory, model.drive_names, model.prismatic_drives,
                            self._param("start_tolerance_deg"), self._param("rest_velocity"))


class ControllerDelivery:
    """See the module docstring. ``ready(trajectory)`` says why a plan may not go to a new
    subscriber now (None: it may)."""

    @classmethod
    def of(cls, node: Node, recorder: NodeRecorder,
           ready: Callable[[JointTrajectory], str | None]) -> ControllerDelivery | None:
        """The delivery of ``node``'s :data:`DELIVERY_PARAMETERS`; None without a controller."""
        controller = node.get_parameter("controller_name").value.strip("/")
        if not controller:
            return None
        return cls(node, recorder, controller, node.get_parameter("feedforward_topic").value,
                   bool(node.get_parameter("include_effort").value), ready)

    def __init__(self, node: Node, recorder: NodeRecorder, controller: str,
                 feedforward_topic: str, include_effort: bool,
                 ready: Callable[[JointTrajectory], str | None]) -> None:
        self._node = node
        self._include_effort = include_effort
        self._ready = ready
        self.publisher = recorder.publisher(
            JointTrajectoryMsg, f"/{controller}/joint_trajectory", CONTROLLER_QOS)
        self.feedforward = recorder.publisher(JointTrajectoryMsg, feedforward_topic,
                                              CONTROLLER_QOS)
        self.topic = self.publisher.topic
        self._lock = threading.Lock()
        self._latest: tuple[int, JointTrajectory] | None = None
        self._served: set[bytes] = set()  # subscribers (GIDs) that had the latest plan
        self._fresh = False  # the latest plan has not gone out yet
        self.deliveries = 0
        self._timer = node.create_timer(MATCH_POLL_S, guarded(
            self._poll, "controller delivery",
            lambda reason, _args: node.get_logger().error(reason)))

    def _subscribers(self) -> set[bytes]:
        """GIDs of the subscriptions the publisher can serve: all but transient-local ones
        (incompatible with a volatile publisher). Reliability is not asked for: Fast DDS
        reports a system-default subscription (JTC's) as best effort."""
        return {bytes(info.endpoint_gid)
                for info in self._node.get_subscriptions_info_by_topic(self.topic)
                if info.qos_profile.durability != DurabilityPolicy.TRANSIENT_LOCAL}

    def offer(self, number: int, trajectory: JointTrajectory) -> None:
        """A new plan: send it to every subscriber now (and to those that join)."""
        with self._lock:
            self._latest = (number, trajectory)
            self._served = set()
            self._fresh = True
        self._poll()

    def _poll(self) -> None:
        """Send the latest plan to the subscribers that are new since it went out, once
        every one seen is matched (discovery can list a subscription before it is matched)."""
        current = self._subscribers()
        with self._lock:
            new = current - self._served
            if not new or self._latest is None:
                self._served &= current  # forget the gone (a restart comes back new)
                return
            if self.publisher.get_subscription_count() < len(current):
                return  # not matched yet: the next look
            number, traj = self._latest
            first, self._fresh = self._fresh, False
            self._served = current
        reason = None if first else self._ready(traj)
        if reason is not None:
            self._node.get_logger().info(
                f"{len(new)} new subscriber(s) on {self.topic}: plan {number} not sent again "
                f"({reason}; ~/execute plans it from where the arm is)")
            return
        self._send(number, traj, "new subscriber(s)" if not first else "")

    def resend(self) -> tuple[bool, str]:
        """``~/execute``: send the latest plan to every matched subscriber."""
        with self._lock:
            latest = self._latest
            if latest is not None:
                self._served = self._subscribers()
                self._fresh = False
        if latest is None:
            return False, "no plan yet"
        matched = self.publisher.get_subscription_count()
        self._send(*latest, "~/execute")
        return matched > 0, f"plan {latest[0]} sent to {self.topic} ({matched} subscriber(s))"

    def _send(self, number: int, traj: JointTrajectory, why: str) -> None:
        self.publisher.publish(trajectory_to_msg(traj, effort=self._include_effort))
        self.feedforward.publish(trajectory_to_msg(traj, kinematics=False))
        self.deliveries += 1
        self._node.get_logger().info(
            f"plan {number} sent to {self.topic} ({self.publisher.get_subscription_count()} "
            f"subscriber(s){'; ' + why if why else ''}), moments on {self.feedforward.topic}")

    def latest(self) -> Any:
        """(number, trajectory) of the latest plan, or None."""
        with self._lock:
            return self._latest
