"""The planner and simulator nodes in one process, on one executor, with small fast settings.

* the simulator executes the planner's (latched) trajectory and its published P path equals the
  offline ``simulate_drives`` of the same trajectory; late subscribers get the latched topics;
* bad trajectory messages are rejected with a reason, published and recorded, and the node keeps
  executing good ones, from latched and from volatile publishers (each sample once);
* the planner re-plans through ``~/replan`` after a parameter change and plans ``~/goal`` motions;
  bad parameters and bad goals are refused.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from flexarm_ros.description.motion import DRIVES
from flexarm_ros.description.spec import load_manipulator
from flexarm_ros.execution.validation import msg_to_trajectory
from flexarm_ros.model import build_model, simulate_drives
from flexarm_ros.model.simulate import time_grid
from flexarm_ros.nodes.messages import time_to_seconds
from flexarm_ros.nodes.planner_node import PlannerNode
from flexarm_ros.nodes.recording import LATCHED
from flexarm_ros.nodes.simulator_node import SimulatorNode
from flexarm_ros.trajectory import sample

pytest.register_assert_rewrite("ros_helpers")
from ros_helpers import Inbox, executor_for, only_bag, overrides, read_bag, spin_for, spin_until

pytest_plugins = ["ros_helpers"]  # the ros_context fixture

N = 3  # sdes: small and fast
HOLD = 1.0
INITIAL = [0.0, math.radians(45.0), 0.0, 0.0, math.radians(135.0), 0.0]
VOLATILE = QoSProfile(depth=10)


def _point(t: float, positions, **fields) -> JointTrajectoryPoint:
    sec = math.floor(t)
    return JointTrajectoryPoint(positions=list(positions), time_from_start=Duration(
        sec=int(sec), nanosec=round((t - sec) * 1e9)), **fields)


def _move(theta1_deg: float, t: float = 0.5) -> JointTrajectory:
    """A positions-only move of theta1 from the current state, reached at ``t`` s."""
    target = list(INITIAL)
    target[0] = math.radians(theta1_deg)
    return JointTrajectory(joint_names=list(DRIVES), points=[_point(t, target)])


def _json(inbox: Inbox) -> list[dict]:
    return [json.loads(m.data) for m in inbox.messages]


# ----------------------------------------------------------------------------------------------
def test_simulator_executes_the_plan_like_the_offline_simulation(ros_context, tmp_path: Path):
    bags = tmp_path / "bags"
    planner = PlannerNode(context=ros_context, parameter_overrides=overrides(
        n=N, preset="paper", max_evaluations=30, bag_dir=str(bags)))
    # The plan reaches the simulator through the probe, and only once the simulator holds the
    # nominal trajectory: two latched topics are matched by discovery in no fixed order, and
    # with real_time_factor 0 a run can be over before a late nominal arrives.
    simulator = SimulatorNode(context=ros_context, parameter_overrides=overrides(
        n=N, real_time_factor=0.0, hold_time=HOLD, bag_dir=str(bags),
        trajectory_topic="/test/trajectory"))
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, simulator, probe)
    poses = Inbox(probe, PoseStamped, "/simulator/end_effector_pose")
    states = Inbox(probe, JointState, "/joint_states")
    clock = Inbox(probe, Clock, "/clock")
    tracking = Inbox(probe, String, "/simulator/tracking_summary", LATCHED)
    plans = Inbox(probe, String, "/planner/plan_summary", LATCHED)
    trajectories = Inbox(probe, JointTrajectory, "/flexarm/trajectory", LATCHED)
    relay = probe.create_publisher(JointTrajectory, "/test/trajectory", LATCHED)
    try:
        spin_until(executor, lambda: len(trajectories) >= 1 and simulator.reference is not None,
                   60, "the plan, and the nominal trajectory at the simulator")
        relay.publish(trajectories.last)
        spin_until(executor, lambda: len(tracking) >= 1, 60, "the simulator's tracking summary")
        summary = _json(tracking)[0]
        plan = _json(plans)[0]
        assert summary["status"] == "completed" and summary["trajectory"] == 1
        assert plan["ok"] and plan["evaluations"] == 30 and plan["reduction_percent"] > 50

        # the published trajectory: as specified
        msg = trajectories.last
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (0, 0)
        assert list(msg.joint_names) == list(DRIVES)
        times = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points]
        assert times[0] == 0.0 and np.all(np.diff(times) > 0)
        assert times[-1] == pytest.approx(5.0)
        for p in msg.points:
            assert len(p.positions) == len(p.velocities) == len(p.accelerations) == len(p.effort) == 6
        assert max(abs(p.effort[1]) for p in msg.points) > 10  # feedforward drive moments

        # the published P path equals the offline simulation of the same trajectory
        model = build_model(load_manipulator(None).with_flexible(n=N))
        traj = msg_to_trajectory(msg, joint_names=model.drive_names)
        t = time_grid(traj.duration + HOLD, model.config.integrator.step)
        pos, vel, acc, _ = sample(traj, t)
        vel[t > traj.duration] = 0.0
        acc[t > traj.duration] = 0.0
        offline = simulate_drives(model, t, pos, vel, acc)
        start = summary["start_stamp_s"]
        tau = np.array([time_to_seconds(m.header.stamp) for m in poses.messages]) - start
        run = (tau >= -1e-9) & (tau <= t[-1] + 1e-9)
        published = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z]
                              for m in poses.messages])[run]
        assert run.sum() >= 0.95 * (t[-1] * 50 + 1), "frames of the run were lost"
        expected = np.column_stack([np.interp(tau[run], t, offline.P[:, i]) for i in range(3)])
        assert np.abs(published - expected).max() < 1e-9
        assert np.ptp(published[:, 1]) > 1.0  # it really moved (theta1 0 -> 90 deg)
        assert summary["vs_rigid_arm"]["max_radial_error_m"] == pytest.approx(
            np.abs(offline.radius - offline.radius_rigid)[t <= traj.duration].max(), rel=1e-9)
        # against the nominal path, the simulator measures what the planner minimised
        assert summary["vs_nominal_path"]["F_paper_m2"] == pytest.approx(
            plan["objective_after"], rel=0.2)
        assert summary["vs_nominal_path"]["F_paper_m2"] < plan["objective_before"] / 4

        # joint states: drives + flexible coordinates, drive moments as effort; sim-time clock
        js = states.last
        assert list(js.name[:6]) == list(DRIVES) and list(js.name[6:]) == list(model.flex_names)
        assert len(js.effort) == 6 + 3 * N and not any(js.effort[6:]) and any(js.effort[:6])
        assert clock.messages and time_to_seconds(clock.last.clock) >= start + t[-1] - 1e-9

        # late subscribers get the latched topics
        late = Inbox(probe, JointTrajectory, "/flexarm/trajectory", LATCHED)
        late_nominal = Inbox(probe, JointTrajectory, "/flexarm/nominal_trajectory", LATCHED)
        late_plan = Inbox(probe, String, "/planner/plan_summary", LATCHED)
        spin_until(executor, lambda: len(late) and len(late_nominal) and len(late_plan), 10,
                   "the latched trajectory, nominal trajectory and plan summary")
        assert len(late.last.points) == len(msg.points)
        assert late.last.points[-1].positions[1] != late_nominal.last.points[-1].positions[1]
    finally:
        for node in (planner, simulator, probe):
            node.destroy_node()
    planner_bag = read_bag(only_bag(bags, "planner"))
    assert len(planner_bag["/flexarm/trajectory"]) == len(planner_bag["/planner/plan_summary"]) == 1
    assert json.loads(planner_bag["/planner/parameters"][0].data)["n"] == N
    sim_bag = read_bag(only_bag(bags, "simulator"))
    assert len(sim_bag["/test/trajectory"]) == 1  # what it received, recorded
    assert len(sim_bag["/simulator/end_effector_pose"]) >= len(poses)
    assert any("completed" in m.msg for m in sim_bag["/rosout"])


# ----------------------------------------------------------------------------------------------
def _bad_messages() -> dict[str, JointTrajectory]:
    names = list(DRIVES)
    good = [_point(0.5, INITIAL), _point(1.0, INITIAL)]
    nan = list(INITIAL)
    nan[2] = float("nan")
    return {
        "unknown joint": JointTrajectory(joint_names=[*names[:5], "elbow"], points=good),
        "missing joint": JointTrajectory(joint_names=names[:5], points=[
            _point(0.5, INITIAL[:5])]),
        "NaN": JointTrajectory(joint_names=names, points=[_point(0.5, INITIAL), _point(1.0, nan)]),
        "decreasing times": JointTrajectory(joint_names=names, points=[
            _point(1.0, INITIAL), _point(0.5, INITIAL)]),
        "empty points": JointTrajectory(joint_names=names, points=[]),
        "mismatched lengths": JointTrajectory(joint_names=names, points=[
            _point(0.5, INITIAL, velocities=[0.0] * 5)]),
        "velocities in some points only": JointTrajectory(joint_names=names, points=[
            _point(0.5, INITIAL, velocities=[0.0] * 6), _point(1.0, INITIAL)]),
        "too fast": JointTrajectory(joint_names=names, points=[
            _point(0.01, [math.radians(90.0), *INITIAL[1:]])]),
        "jump at the start": JointTrajectory(joint_names=names, points=[
            _point(0.0, [INITIAL[0], INITIAL[1] - math.radians(8.0), *INITIAL[2:]]),
            _point(1.0, [INITIAL[0], INITIAL[1] - math.radians(8.0), *INITIAL[2:]])]),
    }


REASONS = {
    "unknown joint": "unknown joint", "missing joint": "missing joint", "NaN": "finite",
    "decreasing times": "increase strictly", "empty points": "no points",
    "mismatched lengths": "has 5 value", "velocities in some points only": "in every point or in none",
    "too fast": "rad/s is outside the limits", "jump at the start": "would jump",
}


def test_bad_trajectories_are_rejected_and_good_ones_from_any_publisher_run(ros_context, tmp_path):
    bags = tmp_path / "bags"
    probe = rclpy.create_node("probe", context=ros_context)
    latched_pub = probe.create_publisher(JointTrajectory, "/flexarm/trajectory", LATCHED)
    volatile_pub = probe.create_publisher(JointTrajectory, "/flexarm/trajectory", VOLATILE)
    latched_pub.publish(_move(5.0))  # before the simulator exists: it must get it late
    simulator = SimulatorNode(context=ros_context, parameter_overrides=overrides(
        n=N, real_time_factor=0.0, hold_time=0.2, max_velocity=3.0, bag_dir=str(bags)))
    executor = executor_for(ros_context, simulator, probe)
    tracking = Inbox(probe, String, "/simulator/tracking_summary", LATCHED)
    rejections = Inbox(probe, String, "/simulator/rejections")
    try:
        spin_until(executor, lambda: len(tracking) >= 1, 20, "the late-joined latched trajectory")
        # the latched publisher reaches both subscriptions, the volatile one only the volatile
        spin_until(executor, lambda: latched_pub.get_subscription_count() == 2
                   and volatile_pub.get_subscription_count() == 1
                   and rejections.subscription.get_publisher_count() == 1, 10, "matching")
        for name, msg in _bad_messages().items():
            before = len(rejections)
            volatile_pub.publish(msg)
            spin_until(executor, lambda before=before: len(rejections) > before, 10,
                       f"the rejection of the {name} message")
            reason = _json(rejections)[-1]["reason"]
            assert REASONS[name] in reason, (name, reason)
        volatile_pub.publish(_move(10.0))  # still alive: a volatile publisher's good trajectory
        spin_until(executor, lambda: len(tracking) >= 2, 10, "the volatile publisher's trajectory")
        latched_pub.publish(_move(0.0))  # live on both subscriptions, must run once
        spin_until(executor, lambda: len(tracking) >= 3, 10, "the latched publisher's trajectory")
        spin_for(executor, 0.5)
        summaries = _json(tracking)
        assert [s["trajectory"] for s in summaries] == [1, 2, 3]
        assert all(s["status"] == "completed" for s in summaries)
        assert summaries[1]["max_abs_moment_Nm"]["theta1"] > 0
    finally:
        simulator.destroy_node()
        probe.destroy_node()
    bag = read_bag(only_bag(bags, "simulator"))
    recorded = [json.loads(m.data)["reason"] for m in bag["/simulator/rejections"]]
    assert len(recorded) == len(REASONS)
    for name, reason in zip(REASONS, recorded):
        assert REASONS[name] in reason
    assert len(bag["/flexarm/trajectory"]) == len(REASONS) + 3  # every sample once, as received
    assert bag["/flexarm/trajectory"][0].joint_names == list(DRIVES)
    assert sum("trajectory rejected" in m.msg for m in bag["/rosout"]) == len(REASONS)
    assert len(bag["/simulator/tracking_summary"]) == 3


# ----------------------------------------------------------------------------------------------
def test_replan_service_after_parameter_change_and_goals(ros_context, tmp_path):
    bags = tmp_path / "bags"
    planner = PlannerNode(context=ros_context, parameter_overrides=overrides(
        n=N, preset="paper", max_evaluations=20, plan_on_start=False, bag_dir=str(bags)))
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, probe)
    plans = Inbox(probe, String, "/planner/plan_summary", LATCHED)
    trajectories = Inbox(probe, JointTrajectory, "/flexarm/trajectory", LATCHED)
    rejections = Inbox(probe, String, "/planner/rejections")
    goal_pub = probe.create_publisher(String, "/planner/goal", VOLATILE)
    try:
        params = AsyncParameterClient(probe, "planner")
        spin_until(executor, params.services_are_ready, 10, "the parameter services")
        future = params.set_parameters([Parameter("theta1_end_deg", value=45.0),
                                        Parameter("knots", value=3)])
        spin_until(executor, future.done, 10, "set_parameters")
        assert all(r.successful for r in future.result().results)
        future = params.set_parameters([Parameter("preset", value="bogus")])
        spin_until(executor, future.done, 10, "set_parameters (bad)")
        (bad,) = future.result().results
        assert not bad.successful and "preset" in bad.reason
        assert planner.get_parameter("preset").value == "paper"

        client = probe.create_client(Trigger, "/planner/replan")
        spin_until(executor, client.service_is_ready, 10, "the replan service")
        first, second = client.call_async(Trigger.Request()), client.call_async(Trigger.Request())
        spin_until(executor, lambda: first.done() and second.done(), 10, "the replan answers")
        assert (first.result().success, first.result().message) == (True, "plan 1 queued")
        assert second.result().success and second.result().message.startswith("plan 2 queued")
        spin_until(executor, lambda: any(p["status"] == "done" for p in _json(plans))
                   and len(trajectories), 30, "the re-plan")
        summary = _json(plans)[-1]
        assert summary["ok"] and summary["plan"] == 2 and summary["source"] == "replan"
        assert "0->45 deg" in summary["motion"]
        assert summary["settings"]["knots"] == 3 and summary["evaluations"] == 20
        assert trajectories.last.points[-1].positions[0] == pytest.approx(math.radians(45.0), abs=1e-9)

        spin_until(executor, lambda: goal_pub.get_subscription_count() == 1
                   and rejections.subscription.get_publisher_count() == 1, 10, "goal matching")
        goal_pub.publish(String(data="duration: [unclosed"))
        goal_pub.publish(String(data='{"duration": 3.0, "drives": {"theta9": 1.0}}'))
        spin_until(executor, lambda: len(rejections) >= 2, 10, "two goal rejections")
        reasons = [r["reason"] for r in _json(rejections)]
        assert "YAML" in reasons[0] and "theta9" in reasons[1]
        goal_pub.publish(String(data=json.dumps({
            "description": "quarter turn", "duration": 3.0,
            "drives": {"theta1": {"law": "cycloidal", "start": 0.0, "end": 30.0},
                       "theta2": 45.0, "theta4y": 135.0}})))
        spin_until(executor, lambda: _json(plans)[-1]["source"] == "goal"
                   and trajectories.last.points[-1].time_from_start.sec == 3, 30,
                   "the goal's plan and trajectory")
        summary = _json(plans)[-1]
        assert summary["ok"] and summary["source"] == "goal" and summary["motion"] == "quarter turn"
        assert summary["duration_s"] == pytest.approx(3.0)
        end = trajectories.last.points[-1]
        assert (end.time_from_start.sec, end.positions[0]) == (3, pytest.approx(math.radians(30.0)))
    finally:
        planner.destroy_node()
        probe.destroy_node()
    bag = read_bag(only_bag(bags, "planner"))
    assert len(bag["/planner/goal"]) == 3 and len(bag["/planner/rejections"]) == 2
    outcomes = [json.loads(m.data) for m in bag["/planner/plan_summary"]]
    assert [(o["plan"], o["status"]) for o in outcomes] == [(1, "preempted"), (2, "done"), (3, "done")]
    assert len(bag["/flexarm/trajectory"]) == len(bag["/flexarm/nominal_trajectory"]) == 2
    parameters = [json.loads(m.data) for m in bag["/planner/parameters"]]
    assert parameters[0]["knots"] == 0 and parameters[-1]["knots"] == 3
    assert parameters[-1]["theta1_end_deg"] == 45.0


# ----------------------------------------------------------------------------------------------
def test_real_time_pacing_idle_state_and_preemption(ros_context, tmp_path):
    simulator = SimulatorNode(context=ros_context, parameter_overrides=overrides(
        n=N, real_time_factor=1.0, hold_time=0.2, bag_dir=""))
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, simulator, probe)
    states = Inbox(probe, JointState, "/joint_states")
    tracking = Inbox(probe, String, "/simulator/tracking_summary", LATCHED)
    pub = probe.create_publisher(JointTrajectory, "/flexarm/trajectory", VOLATILE)
    try:
        assert simulator.recorder.path is None  # bag_dir "" records nothing
        spin_until(executor, lambda: len(states) >= 3 and pub.get_subscription_count() == 1, 10,
                   "idle joint states")
        idle = states.last
        assert np.allclose(idle.position[:6], INITIAL)  # idle: static equilibrium at the start pose
        assert max(map(abs, idle.position[6:])) > 1e-3 and not any(idle.velocity)
        assert not probe.get_publishers_info_by_topic("/clock")  # only with real_time_factor 0
        # a 6 s move, so that under any load it is still running when the next one starts
        pub.publish(_move(20.0, t=6.0))
        spin_until(executor, lambda: abs(states.last.position[0]) > math.radians(0.5), 10, "motion")
        spin_for(executor, 0.3)
        before = np.array(states.last.position)
        pub.publish(_move(-10.0, t=0.5))  # replaces the running trajectory from the current state
        n_before = len(states)
        spin_until(executor, lambda: len(tracking) >= 2, 10, "the preempted and the new trajectory")
        first, second = _json(tracking)
        assert first["status"] == "preempted" and 0.2 < first["executed_s"] < 6.0
        assert second["status"] == "completed" and second["executed_s"] == pytest.approx(0.7)
        after = np.array(states.messages[n_before].position)
        assert np.abs(after[:6] - before[:6]).max() < math.radians(2.0)  # no jump of the drives
        target = math.radians(-10.0)
        assert states.last.position[0] == pytest.approx(target, abs=1e-9)
        # Paced: every state is the run at its own stamp (node clock, rtf 1), whatever the load
        # does to the timer: theta1 reaches the target exactly 0.5 s of stamps after the second
        # trajectory's start, never before; the timer never runs faster than publish_rate.
        stamps = np.array([time_to_seconds(m.header.stamp) for m in states.messages])
        theta1 = np.array([m.position[0] for m in states.messages])
        assert np.all(np.diff(stamps) > 0) and np.median(np.diff(stamps)) > 0.02 * 0.8
        t0 = second["start_stamp_s"]
        on_it = stamps >= t0
        at_target = np.abs(theta1 - target) < 1e-9
        assert not at_target[on_it & (stamps < t0 + 0.5 - 1e-6)].any()
        assert at_target[stamps >= t0 + 0.5 + 1e-6].all()
        assert (on_it & (stamps < t0 + 0.5)).sum() >= 5  # states were published during it
    finally:
        simulator.destroy_node()
        probe.destroy_node()
