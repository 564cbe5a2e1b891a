"""Delivery of the latest plan to controllers that (re)connect, and the typed status.

Independent truths:

* what a controller receives: its subscription has ``joint_trajectory_controller``'s QoS
  (``SystemDefaultsQoS``: reliable-or-default, volatile) and counts the messages that arrive;
* when a plan may go to a new subscriber: JTC's ``topic_callback`` replaces the running
  trajectory with every valid message (ros2_controllers, joint_trajectory_controller.cpp), so
  a repeat is harmless only while the arm rests at the plan's start; the arm here is a fake
  ``/joint_states`` publisher, at the plan's first point or at its last;
* the status: ``diagnostic_msgs/DiagnosticArray`` decoded by rclpy from ``/diagnostics`` (the
  topic and type ``rqt_robot_monitor`` reads), its state changing with the requests.

Events, not sleeps: every wait is for a message (a delivery, a summary, a log line on
``/rosout``, a diagnostics state).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import Log
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_system_default
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from flexarm_ros.nodes.planner_node import PlannerNode

pytest.register_assert_rewrite("ros_helpers")
from ros_helpers import Inbox, executor_for, overrides, spin_until

pytest_plugins = ["ros_helpers"]  # the ros_context fixture

SUMMARIES = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
TOPIC = "/arm_controller/joint_trajectory"


def _planner(context, **values) -> PlannerNode:
    params = {"n": 3, "preset": "paper", "max_evaluations": 20, "plan_on_start": False,
              "bag_dir": "", "controller_name": "arm_controller", **values}
    return PlannerNode(context=context, parameter_overrides=overrides(**params))


class FakeArm:
    """A ``/joint_states`` publisher holding the drives at rest at ``positions``."""

    def __init__(self, node, names) -> None:
        self.pub = node.create_publisher(JointState, "/joint_states", 10)
        self.names, self.positions = list(names), None
        node.create_timer(0.02, self.publish)

    def publish(self) -> None:
        if self.positions is not None:
            self.pub.publish(JointState(name=self.names, position=list(self.positions),
                                        velocity=[0.0] * len(self.names)))


def _status(inbox: Inbox) -> dict[str, str] | None:
    for msg in reversed(inbox.messages):
        for s in msg.status:
            if s.name == "planner: planner":
                return {"level": s.level, "message": s.message, **{v.key: v.value for v in s.values}}
    return None


def test_late_and_restarted_controllers_get_the_plan_while_the_arm_rests_at_its_start(ros_context):
    planner = _planner(ros_context, preset="full", knots=2, max_evaluations=10)  # an approach
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, probe)
    plans = Inbox(probe, String, "/planner/plan_summary", SUMMARIES)
    logs = Inbox(probe, Log, "/rosout", QoSProfile(depth=1000))
    early = Inbox(probe, JointTrajectory, TOPIC, qos_profile_system_default)  # a `topic echo`
    replan = probe.create_client(Trigger, "/planner/replan")
    execute = probe.create_client(Trigger, "/planner/execute")
    arm = FakeArm(probe, ("theta1", "theta2", "theta3", "theta4x", "theta4y", "theta4z"))
    try:
        spin_until(executor, lambda: replan.service_is_ready() and planner._delivery.publisher
                   .get_subscription_count() == 1, 10, "the services and the early subscriber")
        replan.call_async(Trigger.Request())
        spin_until(executor, lambda: len(early) >= 1 and len(plans) >= 1, 30,
                   "the plan at the early subscriber, and its summary")
        plan = early.last
        assert json.loads(plans.last.data)["status"] == "done"
        arm.positions = plan.points[0].positions  # the arm rests at the plan's start
        spin_until(executor, lambda: planner.arm.follower.pose(arm.names) is not None, 5,
                   "the planner following the fake arm")
        # a controller that joins later gets the plan (the early one gets it again: one topic)
        late = Inbox(probe, JointTrajectory, TOPIC, qos_profile_system_default)
        spin_until(executor, lambda: len(late) >= 1, 10, "the plan at the late controller")
        assert late.last.points[-1].positions == plan.points[-1].positions
        assert len(early) == 2
        # the controller restarts: a new subscription (a new GID), the plan again
        probe.destroy_subscription(late.subscription)
        restarted = Inbox(probe, JointTrajectory, TOPIC, qos_profile_system_default)
        spin_until(executor, lambda: len(restarted) >= 1, 10, "the plan at the restarted one")
        assert len(early) == 3
        # the arm went to the plan's end (it executed it): a newcomer does not get it, and
        # the log says why
        arm.positions = plan.points[-1].positions
        spin_until(executor, lambda: planner.arm.follower.pose(arm.names).positions[0]
                   == plan.points[-1].positions[0], 5, "the planner seeing the arm at the end")
        another = Inbox(probe, JointTrajectory, TOPIC, qos_profile_system_default)
        spin_until(executor, lambda: any("not sent again" in m.msg for m in logs.messages), 10,
                   "the log line of a plan not sent again")
        line = next(m.msg for m in logs.messages if "not sent again" in m.msg)
        away = np.degrees(np.subtract(plan.points[-1].positions, plan.points[0].positions))
        k = int(np.argmax(np.abs(away)))  # theta1, about 90 deg: the drive farthest away
        assert f"{plan.joint_names[k]} {away[k]:.4g} deg from the plan's start" in line, line
        assert len(another) == 0 and len(early) == 3
        # ~/execute: the arm is elsewhere, so the same request is planned again from there
        answer = execute.call_async(Trigger.Request())
        spin_until(executor, lambda: answer.done() and len(plans) >= 2 and len(another) >= 1, 30,
                   "the new plan from the arm's pose")
        assert answer.result().success and "from where the arm is" in answer.result().message
        new = json.loads(plans.last.data)
        assert new["source"] == "execute" and new["status"] == "done", new
        assert list(another.last.points[0].positions) == list(plan.points[-1].positions)
    finally:
        planner.destroy_node()
        probe.destroy_node()


def test_diagnostics_decode_and_follow_the_requests(ros_context):
    planner = _planner(ros_context, controller_name="")
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, probe)
    diagnostics = Inbox(probe, DiagnosticArray, "/diagnostics", QoSProfile(depth=1000))
    goal = probe.create_publisher(String, "/planner/goal", 10)
    replan = probe.create_client(Trigger, "/planner/replan")
    try:
        spin_until(executor, lambda: replan.service_is_ready() and _status(diagnostics), 10,
                   "the services and a first status")
        first = _status(diagnostics)
        assert first["state"] == "idle" and first["level"] == DiagnosticStatus.OK
        assert diagnostics.last.status[0].hardware_id == "flexarm"
        replan.call_async(Trigger.Request())
        spin_until(executor, lambda: any(v.value == "planning" for m in diagnostics.messages
                                         for s in m.status for v in s.values), 30, "planning")
        spin_until(executor, lambda: (_status(diagnostics) or {}).get("last_plan") == "1"
                   and _status(diagnostics)["state"] == "idle", 30, "idle after the plan")
        done = _status(diagnostics)
        assert float(done["objective_after"]) > 0 and float(done["rms_3d_error_m"]) > 0
        assert "rejections" not in done
        goal.publish(String(data="[not a motion"))
        spin_until(executor, lambda: _status(diagnostics).get("rejections") == "1", 10,
                   "the rejection counted")
        warned = _status(diagnostics)
        assert warned["level"] == DiagnosticStatus.WARN and "goal rejected" in warned["message"]
        # about once a second without a change
        n = len(diagnostics)
        spin_until(executor, lambda: len(diagnostics) >= n + 2, 5, "two periodic statuses")
    finally:
        planner.destroy_node()
        probe.destroy_node()
