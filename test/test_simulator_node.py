"""The simulator node under load and with wrong-but-well-formed trajectories, and as a stand-in
for a joint_trajectory_controller.

* a burst of 100 valid trajectories: 100 recorded, 100 outcomes (each preempted or completed,
  one summary per trajectory number);
* the integration runs beside the executor: during a 60 s hold's integration the joint states
  keep coming at the publish rate;
* a 1e6-point trajectory (24 MB of CDR) is refused unread by ``max_message_bytes``, a message
  over ``max_points`` by its count, both within deadlines;
* positions beyond the URDF's joint limits (read from the URDF the node publishes) or beyond
  ``position_max_deg``, and velocities that contradict the positions, are refused with a reason;
  the same motion with consistent velocities runs;
* with ``controller_name`` the simulator executes what arrives on
  ``/<controller_name>/joint_trajectory`` from a publisher with joint_trajectory_controller's
  QoS (system default: reliable, volatile).
"""

from __future__ import annotations

import json
import math
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Duration
from rcl_interfaces.msg import Log
from rclpy.qos import QoSProfile, qos_profile_system_default
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from flexarm_ros.description.motion import DRIVES
from flexarm_ros.nodes.recording import LATCHED
from flexarm_ros.nodes.simulator_node import SimulatorNode

pytest.register_assert_rewrite("ros_helpers")
from ros_helpers import Inbox, big_trajectory_cdr, executor_for, only_bag, overrides, read_bag, spin_until

pytest_plugins = ["ros_helpers"]  # the ros_context fixture

N = 3
INITIAL = [0.0, math.radians(45.0), 0.0, 0.0, math.radians(135.0), 0.0]
SUMMARIES = QoSProfile(depth=200, reliability=LATCHED.reliability, durability=LATCHED.durability)


def _duration(t: float) -> Duration:
    sec = math.floor(t)
    return Duration(sec=int(sec), nanosec=round((t - sec) * 1e9))


def _move(theta1_deg: float, t: float = 0.5) -> JointTrajectory:
    """A positions-only move of theta1 from the current state, reached at ``t`` s."""
    target = list(INITIAL)
    target[0] = math.radians(theta1_deg)
    return JointTrajectory(joint_names=list(DRIVES), points=[
        JointTrajectoryPoint(positions=target, time_from_start=_duration(t))])


def _sampled(theta1_deg: float, duration: float = 1.0, rate: float = 100.0,
             velocity_scale: float = 1.0) -> JointTrajectory:
    """A dense cycloidal move of theta1 from INITIAL with exact velocities and accelerations
    (times ``velocity_scale`` on the velocities: 0 contradicts the positions)."""
    span = math.radians(theta1_deg)
    points = []
    for t in np.linspace(0.0, duration, int(duration * rate) + 1):
        s = t / duration
        pos, vel, acc = list(INITIAL), [0.0] * 6, [0.0] * 6
        pos[0] = span * (s - math.sin(2 * math.pi * s) / (2 * math.pi))
        vel[0] = velocity_scale * span / duration * (1 - math.cos(2 * math.pi * s))
        acc[0] = span / duration**2 * 2 * math.pi * math.sin(2 * math.pi * s)
        points.append(JointTrajectoryPoint(positions=pos, velocities=vel, accelerations=acc,
                                           time_from_start=_duration(float(t))))
    return JointTrajectory(joint_names=list(DRIVES), points=points)


def _simulator(context, bags: Path | None = None, **values) -> SimulatorNode:
    params = {"n": N, "real_time_factor": 0.0, "hold_time": 0.2,
              "bag_dir": "" if bags is None else str(bags), **values}
    return SimulatorNode(context=context, parameter_overrides=overrides(**params))


def _json(inbox: Inbox) -> list[dict]:
    return [json.loads(m.data) for m in inbox.messages]


def test_a_burst_of_100_trajectories_gives_100_records_and_100_outcomes(ros_context, tmp_path):
    bags = tmp_path / "bags"
    simulator = _simulator(ros_context, bags)
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, simulator, probe)
    tracking = Inbox(probe, String, "/simulator/tracking_summary", SUMMARIES)
    rejections = Inbox(probe, String, "/simulator/rejections")
    pub = probe.create_publisher(JointTrajectory, "/flexarm/trajectory", QoSProfile(depth=100))
    try:
        spin_until(executor, lambda: pub.get_subscription_count() == 1, 10, "matching")
        for k in range(100):
            pub.publish(_move(0.1 * (k + 1)))
        spin_until(executor, lambda: any(s["status"] == "completed" for s in _json(tracking)),
                   60, "the last trajectory's completion")
    finally:
        simulator.destroy_node()
        probe.destroy_node()
    assert not rejections.messages
    bag = read_bag(only_bag(bags, "simulator"))
    assert len(bag["/flexarm/trajectory"]) == 100
    outcomes = [json.loads(m.data) for m in bag["/simulator/tracking_summary"]]
    assert sorted(o["trajectory"] for o in outcomes) == list(range(1, 101))  # one each
    assert [o["trajectory"] for o in outcomes if o["status"] == "completed"] == [100]
    assert all(o["status"] == "preempted" for o in outcomes if o["trajectory"] != 100)
    from flexarm_ros.report import write_report

    report = write_report(only_bag(bags, "simulator"), tmp_path / "report")  # reads that bag
    assert "trajectory 100 (completed)" in report.text


def test_states_keep_coming_while_a_long_run_is_integrated(ros_context):
    # states at 1 kHz: three of them take 3 ms against the ~40 ms or more of the integration
    # below (at 50 Hz the 60 ms three states took outlasted it once the kernels got faster)
    simulator = _simulator(ros_context, real_time_factor=1.0, hold_time=60.0,
                           publish_rate=1000.0)
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, simulator, probe)
    states = Inbox(probe, JointState, "/joint_states")
    logs = Inbox(probe, Log, "/rosout")
    pub = probe.create_publisher(JointTrajectory, "/flexarm/trajectory", QoSProfile(depth=10))

    def accepted() -> list[str]:  # "trajectory 1 accepted: ..., simulated in 812 ms"
        return [m.msg for m in logs.messages if m.name == "simulator" and " accepted: " in m.msg]

    try:
        spin_until(executor, lambda: pub.get_subscription_count() == 1 and len(states) > 3, 10,
                   "matching")
        pub.publish(_move(10.0, t=1.0))  # 61 s of simulated time: 12201 integrator steps
        # counted, not timed: the states that arrive while the worker integrates (a blocking
        # integration would let none through, however fast or slow the machine is)
        spin_until(executor, lambda: simulator.jobs.running is not None, 20,
                   "the integration to start")
        during = len(states)
        spin_until(executor, lambda: simulator.jobs.running is None or len(states) >= during + 3,
                   60, "states during the integration")
        if simulator.jobs.running is not None:
            during = -1  # three states came while the worker was still integrating
        spin_until(executor, lambda: abs(states.last.position[0]) > 1e-6 and accepted(), 60,
                   "the motion to start after the integration")
        assert during == -1, "no states while the worker integrated: it starved the publishers"
    finally:
        simulator.destroy_node()
        probe.destroy_node()


def test_oversized_and_overlong_trajectories_are_refused_quickly(ros_context):
    simulator = _simulator(ros_context, max_points=50)
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, simulator, probe)
    rejections = Inbox(probe, String, "/simulator/rejections")
    tracking = Inbox(probe, String, "/simulator/tracking_summary", SUMMARIES)
    pub = probe.create_publisher(JointTrajectory, "/flexarm/trajectory", QoSProfile(depth=10))
    try:
        spin_until(executor, lambda: pub.get_subscription_count() == 1
                   and rejections.subscription.get_publisher_count() == 1, 10, "matching")
        start = time.monotonic()
        pub.publish(big_trajectory_cdr(list(DRIVES), 1_000_000))
        spin_until(executor, lambda: len(rejections) >= 1, 20, "the refusal of 1e6 points")
        assert time.monotonic() - start < 20
        assert "bytes exceed max_message_bytes" in _json(rejections)[0]["reason"]
        pub.publish(_sampled(10.0, duration=1.0, rate=100.0))  # 101 points > max_points 50
        spin_until(executor, lambda: len(rejections) >= 2, 10, "the refusal of 101 points")
        assert "101 points exceed max_points (50)" in _json(rejections)[1]["reason"]
        pub.publish(_move(5.0))  # alive: the next valid trajectory runs
        spin_until(executor, lambda: len(tracking) >= 1, 20, "the valid trajectory")
        assert _json(tracking)[0]["status"] == "completed"
    finally:
        simulator.destroy_node()
        probe.destroy_node()


def test_positions_beyond_the_limits_and_contradicting_velocities_are_refused(ros_context,
                                                                              tmp_path):
    bags = tmp_path / "bags"
    simulator = _simulator(ros_context, bags, position_max_deg=[30.0, 180.0, 180.0, 180.0, 180.0, 180.0])
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, simulator, probe)
    rejections = Inbox(probe, String, "/simulator/rejections")
    tracking = Inbox(probe, String, "/simulator/tracking_summary", SUMMARIES)
    description = Inbox(probe, String, "/robot_description", LATCHED)
    pub = probe.create_publisher(JointTrajectory, "/flexarm/trajectory", QoSProfile(depth=10))
    try:
        spin_until(executor, lambda: pub.get_subscription_count() == 1 and len(description)
                   and rejections.subscription.get_publisher_count() == 1, 10, "matching")
        joint = next(j for j in ET.fromstring(description.last.data).iter("joint")
                     if j.get("name") == "theta2")
        upper = float(joint.find("limit").get("upper"))  # what robot_state_publisher's model says
        beyond_urdf = list(INITIAL)
        beyond_urdf[1] = upper + math.radians(5.0)
        pub.publish(JointTrajectory(joint_names=list(DRIVES), points=[
            JointTrajectoryPoint(positions=beyond_urdf, time_from_start=_duration(2.0))]))
        pub.publish(_move(40.0, t=2.0))  # beyond position_max_deg (30 deg)
        pub.publish(_sampled(20.0, velocity_scale=0.0))  # moves 20 deg with zero velocities
        pub.publish(_sampled(20.0, velocity_scale=math.degrees(1.0)))  # deg/s for rad/s
        spin_until(executor, lambda: len(rejections) >= 4, 10, "four refusals")
        reasons = [r["reason"] for r in _json(rejections)]
        assert "position of joint theta2" in reasons[0] and "outside the limits" in reasons[0]
        assert f"{upper:.6g}] rad" in reasons[0]
        assert "position of joint theta1" in reasons[1] and "outside the limits" in reasons[1]
        assert "velocities (theta1)" in reasons[2] and "velocity_tolerance" in reasons[2]
        assert "velocities (theta1)" in reasons[3]
        pub.publish(_sampled(20.0))  # the same motion with its true velocities runs
        spin_until(executor, lambda: len(tracking) >= 1, 20, "the consistent trajectory")
        assert _json(tracking)[0]["status"] == "completed" and len(rejections) == 4
    finally:
        simulator.destroy_node()
        probe.destroy_node()
    bag = read_bag(only_bag(bags, "simulator"))
    assert len(bag["/flexarm/trajectory"]) == 5 and len(bag["/simulator/rejections"]) == 4


def test_stands_in_for_a_controller_by_name(ros_context):
    simulator = _simulator(ros_context, controller_name="arm_controller", trajectory_topic="")
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, simulator, probe)
    tracking = Inbox(probe, String, "/simulator/tracking_summary", SUMMARIES)
    states = Inbox(probe, JointState, "/joint_states")
    pub = probe.create_publisher(JointTrajectory, "/arm_controller/joint_trajectory",
                                 qos_profile_system_default)
    try:
        assert not probe.get_publishers_info_by_topic("/flexarm/trajectory")
        spin_until(executor, lambda: pub.get_subscription_count() == 1, 10, "matching")
        assert not probe.get_subscriptions_info_by_topic("/flexarm/trajectory")
        pub.publish(_sampled(15.0))
        spin_until(executor, lambda: len(tracking) >= 1, 20, "the execution")
        assert _json(tracking)[0]["status"] == "completed"
        assert states.last.position[0] == pytest.approx(math.radians(15.0), abs=1e-9)
    finally:
        simulator.destroy_node()
        probe.destroy_node()


def test_an_hour_of_hold_is_refused_at_start_and_at_set_time(ros_context):
    from rclpy.exceptions import InvalidParameterValueException
    from rclpy.parameter import Parameter

    with pytest.raises(InvalidParameterValueException, match="hold_time"):
        _simulator(ros_context, hold_time=3600.0)
    simulator = _simulator(ros_context)
    try:
        (result,) = simulator.set_parameters([Parameter("hold_time", value=3600.0)])
        assert not result.successful and simulator.get_parameter("hold_time").value == 0.2
    finally:
        simulator.destroy_node()


def _with_nominal_topic(context, **values):
    """A simulator with a probe that publishes trajectories and nominals (the planner's two
    topics) and collects the tracking summaries; returned once both publishers are matched."""
    simulator = _simulator(context, **values)
    probe = rclpy.create_node("probe", context=context)
    executor = executor_for(context, simulator, probe)
    tracking = Inbox(probe, String, "/simulator/tracking_summary", SUMMARIES)
    traj_pub = probe.create_publisher(JointTrajectory, "/flexarm/trajectory", 10)
    ref_pub = probe.create_publisher(JointTrajectory, "/flexarm/nominal_trajectory", LATCHED)
    try:
        spin_until(executor, lambda: traj_pub.get_subscription_count() == 1
                   and ref_pub.get_subscription_count() == 1, 10, "matching")
    except BaseException:
        simulator.destroy_node()
        probe.destroy_node()
        raise
    return simulator, probe, executor, tracking, traj_pub, ref_pub


def test_a_nominal_that_comes_after_its_trajectory_ended_is_still_summarised(ros_context):
    """The planner publishes the nominal (reference) and the compensated trajectory on separate
    topics; a fast simulator may finish the trajectory before the nominal arrives. Then the
    tracking summary goes out again with the nominal figures, and those are the errors of P
    against the rigid arm at the nominal angles (here the reference is the trajectory itself:
    the same figures as against the commanded angles)."""
    simulator, probe, executor, tracking, traj_pub, ref_pub = _with_nominal_topic(ros_context)
    try:
        motion = _sampled(15.0)
        traj_pub.publish(motion)
        spin_until(executor, lambda: len(tracking) >= 1, 20, "the execution")
        first = _json(tracking)[0]
        assert first["status"] == "completed" and first["vs_nominal_path"] is None
        ref_pub.publish(motion)
        spin_until(executor, lambda: len(tracking) >= 2, 20, "the summary with the nominal")
        again = _json(tracking)[1]
        assert again["trajectory"] == first["trajectory"] and again["status"] == "completed"
        nominal = again["vs_nominal_path"]
        assert nominal is not None
        for key in ("max_radial_error_m", "F_paper_m2", "rms_3d_error_m"):  # the nominal is itself
            assert nominal[key] == pytest.approx(first["vs_rigid_arm"][key], rel=1e-6), key
    finally:
        simulator.destroy_node()
        probe.destroy_node()


def test_a_nominal_that_comes_during_the_integration_is_summarised(ros_context):
    """The nominal arrives while its trajectory is still being integrated (before it runs): the
    execution is scored against it all the same (the worker reads the latest nominal when the
    integration ends)."""
    simulator, probe, executor, tracking, traj_pub, ref_pub = _with_nominal_topic(
        ros_context, n=10, hold_time=60.0, publish_rate=5.0)  # an integration of ~0.3 s
    try:
        motion = _sampled(15.0)
        traj_pub.publish(motion)
        spin_until(executor, lambda: simulator.jobs.running is not None, 10,
                   "the trajectory accepted and its integration started")
        ref_pub.publish(motion)
        spin_until(executor, lambda: simulator.reference is not None, 10, "the nominal")
        integrating = simulator.jobs.running is not None
        assert integrating, "the integration was over before the nominal came: lengthen the hold"
        spin_until(executor, lambda: len(tracking) >= 1, 60, "the execution")
        summary = _json(tracking)[-1]
        assert summary["status"] == "completed" and summary["vs_nominal_path"] is not None
        assert summary["vs_nominal_path"]["max_radial_error_m"] == pytest.approx(
            summary["vs_rigid_arm"]["max_radial_error_m"], rel=1e-6)
    finally:
        simulator.destroy_node()
        probe.destroy_node()
