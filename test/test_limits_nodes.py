"""The one limits check in both nodes, through rclpy: the planner node refuses a filter-mode
trajectory beyond the URDF and publishes nothing (issue 24: it published theta2 at 3.676 rad;
the check of what it would publish is test_limits_everywhere's) and checks
its ``drives`` parameter; the simulator refuses on receipt an effort beyond ``<limit effort>``
and a velocity beyond ``<limit velocity>`` (both read here by urdf_parser_py)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Duration
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from urdf_parser_py.urdf import URDF

from flexarm_ros.description.motion import DRIVES
from flexarm_ros.description.paths import default_config_dir
from flexarm_ros.nodes.planner_node import PlannerNode
from flexarm_ros.nodes.recording import LATCHED
from flexarm_ros.nodes.simulator_node import SimulatorNode

pytest.register_assert_rewrite("ros_helpers")
from ros_helpers import Inbox, executor_for, overrides, spin_until

pytest_plugins = ["ros_helpers"]  # the ros_context fixture

URDF_PATH = default_config_dir() / "robots" / "paper_arm" / "paper_arm.urdf"
INITIAL = [0.0, math.radians(45.0), 0.0, 0.0, math.radians(135.0), 0.0]


def _limit(joint: str):
    robot = URDF.from_xml_string(URDF_PATH.read_bytes())
    return next(j for j in robot.joints if j.name == joint).limit


def _duration(t: float) -> Duration:
    sec = math.floor(t + 1e-12)
    return Duration(sec=int(sec), nanosec=round((t - sec) * 1e9))


def _move(k: int, start: float, end: float, duration: float = 1.0, rate: float = 50.0,
          effort: float | None = None, base: list[float] = INITIAL) -> JointTrajectory:
    """A minimum-jerk move of drive ``k`` (DRIVES order) from ``start`` to ``end`` rad, the
    others at ``base``; with ``effort``: that effort on drive k at every point."""
    msg = JointTrajectory(joint_names=list(DRIVES))
    for t in np.linspace(0.0, duration, int(duration * rate) + 1):
        s = t / duration
        pos, vel, acc = list(base), [0.0] * 6, [0.0] * 6
        d = end - start
        pos[k] = start + d * (10 * s**3 - 15 * s**4 + 6 * s**5)
        vel[k] = d * (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
        acc[k] = d * (60 * s - 180 * s**2 + 120 * s**3) / duration**2
        point = JointTrajectoryPoint(positions=pos, velocities=vel, accelerations=acc,
                                     time_from_start=_duration(float(t)))
        if effort is not None:
            point.effort = [0.0] * 6
            point.effort[k] = effort
        msg.points.append(point)
    return msg


def test_planner_node_refuses_to_publish_a_filter_result_beyond_the_urdf(ros_context):
    node = PlannerNode(context=ros_context, parameter_overrides=overrides(
        n=1, plan_on_start=False, max_evaluations=2, filter_hold=0.2, filter_approach_time=0.5,
        bag_dir=""))
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, node, probe)
    try:
        plans = Inbox(probe, String, "/planner/plan_summary", LATCHED)
        out = Inbox(probe, JointTrajectory, "/flexarm/trajectory", LATCHED)
        pub = probe.create_publisher(JointTrajectory, "/planner/rigid_trajectory", 10)
        spin_until(executor, lambda: pub.get_subscription_count() > 0, 10, "the subscription")
        upper = _limit("theta2").upper
        base = list(np.radians([0.0, 60.0, -30.0, 0.0, 120.0, 0.0]))  # as test_filter_node
        pub.publish(_move(1, base[1], 3.3, duration=1.0, rate=20.0, base=base))  # beyond pi
        spin_until(executor, lambda: len(plans) >= 1, 120, "the outcome")
        summary = json.loads(plans.last.data)
        assert summary["status"] == "failed" and summary["source"] == "rigid_trajectory"
        assert "rigid_trajectory: position of joint theta2" in summary["error"]
        assert f"{upper:.6g}] rad" in summary["error"]
        executor.spin_once(timeout_sec=0.2)
        assert len(out) == 0  # nothing was published
        # the drives parameter: URDF joint names of this robot, checked at set time
        bad = node.set_parameters([Parameter("drives", value="lift")])[0]
        assert not bad.successful and "lift" in bad.reason and "theta1" in bad.reason
        assert node.set_parameters([Parameter("drives", value="theta2,theta3")])[0].successful
    finally:
        node.destroy_node()
        probe.destroy_node()


def test_simulator_refuses_efforts_and_velocities_beyond_the_urdf(ros_context):
    simulator = SimulatorNode(context=ros_context, parameter_overrides=overrides(
        n=1, real_time_factor=0.0, hold_time=0.2, bag_dir=""))
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, simulator, probe)
    try:
        rejections = Inbox(probe, String, "/simulator/rejections")
        pub = probe.create_publisher(JointTrajectory, "/flexarm/trajectory", QoSProfile(depth=10))
        spin_until(executor, lambda: pub.get_subscription_count() == 1
                   and rejections.subscription.get_publisher_count() == 1, 10, "matching")
        effort = _limit("theta2").effort  # 10000 N m
        pub.publish(_move(1, INITIAL[1], INITIAL[1] + 0.1, effort=1.01 * effort))
        velocity = _limit("theta1").velocity  # 10 rad/s: 15/8 * 6 rad / 1 s = 11.25 rad/s
        pub.publish(_move(0, 0.0, 6.0))
        spin_until(executor, lambda: len(rejections) >= 2, 20, "two refusals")
        reasons = [json.loads(m.data)["reason"] for m in rejections.messages]
        assert "effort of joint theta2" in reasons[0] and f"{effort:.6g}] N m" in reasons[0]
        assert "velocity of joint theta1" in reasons[1]
        assert f"{velocity:.6g}] rad/s" in reasons[1]
    finally:
        simulator.destroy_node()
        probe.destroy_node()
