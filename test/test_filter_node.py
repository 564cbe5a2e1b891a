"""Filter mode and goals in space through rclpy: the planner node compensates a rigid
JointTrajectory from ``~/rigid_trajectory`` (same joint names and order, same times after the
approach), plans ``nav_msgs/Path`` goals on ``~/path`` and task YAML on ``~/task``, and refuses
bad ones with a reason. The compensated trajectory as received is re-simulated here and its P
is compared with the rigid arm's P at the input's samples (closed-form geometry)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import rclpy
import yaml
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path as PathMsg
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from flexarm_ros.description.spec import load_manipulator
from flexarm_ros.execution.validation import msg_to_trajectory
from flexarm_ros.model import build_model, simulate_drives
from flexarm_ros.model.simulate import time_grid
from flexarm_ros.nodes.planner_node import PlannerNode
from flexarm_ros.nodes.recording import LATCHED
from flexarm_ros.trajectory import sample

pytest.register_assert_rewrite("ros_helpers")
from paper_geometry import closed_form_P
from ros_helpers import Inbox, executor_for, overrides, spin_until

pytest_plugins = ["ros_helpers"]  # the ros_context fixture

N = 2
APPROACH = 1.0
HOLD = 0.5
NAMES = ["theta4z", "theta2", "theta1", "theta3", "theta4y", "theta4x"]  # not the model's order
DRIVE_ORDER = ["theta1", "theta2", "theta3", "theta4x", "theta4y", "theta4z"]


def _rigid_ptp(duration: float = 2.0, rate: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """A minimum-jerk PTP in the drive order: times and (positions, rates, accelerations)."""
    t = np.linspace(0.0, duration, int(duration * rate) + 1)
    s = t / duration
    b = 10 * s**3 - 15 * s**4 + 6 * s**5
    bd = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
    bdd = (60 * s - 180 * s**2 + 120 * s**3) / duration**2
    a = np.radians([0, 60, -30, 0, 120, 0])
    d = np.radians([30, -5, 5, 0, 0, 0])
    return t, np.stack([a + np.outer(b, d), np.outer(bd, d), np.outer(bdd, d)])


def _msg(t: np.ndarray, arrays: np.ndarray) -> JointTrajectory:
    cols = [DRIVE_ORDER.index(n) for n in NAMES]
    msg = JointTrajectory(joint_names=NAMES)
    for k, tk in enumerate(t):
        sec = math.floor(tk + 1e-12)
        msg.points.append(JointTrajectoryPoint(
            positions=arrays[0, k, cols].tolist(), velocities=arrays[1, k, cols].tolist(),
            accelerations=arrays[2, k, cols].tolist(),
            time_from_start=Duration(sec=int(sec), nanosec=round((tk - sec) * 1e9))))
    return msg


def rms_against_rigid(model, traj, t_in: np.ndarray, rigid: np.ndarray, offset: float) -> float:
    """Execute ``traj`` (drive order) as the controller does and compare P at the input's
    sample times (shifted by ``offset``) with the rigid arm's P there."""
    t = time_grid(traj.duration + HOLD, model.config.integrator.step)
    pos, vel, acc, _ = sample(traj, t)
    vel[t > traj.duration] = 0.0
    acc[t > traj.duration] = 0.0
    sim = simulate_drives(model, t, pos, vel, acc)
    P = np.column_stack([np.interp(t_in + offset, t, sim.P[:, i]) for i in range(3)])
    return float(np.sqrt(np.mean(np.sum((P - rigid) ** 2, axis=1))))


@pytest.fixture
def planner(ros_context, tmp_path):
    node = PlannerNode(context=ros_context, parameter_overrides=overrides(
        n=N, plan_on_start=False, max_evaluations=150, filter_hold=HOLD,
        filter_approach_time=APPROACH, bag_dir=str(tmp_path / "bags")))
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, node, probe)
    try:
        yield node, probe, executor
    finally:
        node.destroy_node()
        probe.destroy_node()


def test_filter_mode_compensates_a_rigid_trajectory_keeping_names_and_timing(planner):
    node, probe, executor = planner
    plans = Inbox(probe, String, "/planner/plan_summary", LATCHED)
    out = Inbox(probe, JointTrajectory, "/flexarm/trajectory", LATCHED)
    pub = probe.create_publisher(JointTrajectory, "/planner/rigid_trajectory", 10)
    t_in, arrays = _rigid_ptp()
    spin_until(executor, lambda: pub.get_subscription_count() > 0, 10, "the planner's subscription")
    pub.publish(_msg(t_in, arrays))
    spin_until(executor, lambda: len(plans) >= 1 and len(out) >= 1, 120, "the compensated trajectory")
    summary = json.loads(plans.last.data)
    assert summary["ok"], summary
    assert summary["source"] == "rigid_trajectory"
    metrics = summary["path_metrics"]
    assert metrics["full"]["rms_3d_error_m"] < metrics["uncompensated"]["rms_3d_error_m"]
    msg = out.last
    assert list(msg.joint_names) == NAMES  # same names, same order
    times = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points])
    after = times >= APPROACH - 1e-9
    assert np.allclose(times[after], APPROACH + t_in, atol=1e-9)  # same timing after the approach
    assert times[0] == 0.0 and after.sum() == len(t_in)
    # re-simulate what was received, and the rigid input, on the flexible arm (n = 2, h = 5 ms)
    model = build_model(load_manipulator(None).with_flexible(n=N))
    rigid = np.array([closed_form_P(th) for th in arrays[0]])
    drives = model.drive_names  # the columns in the model's order, as the simulator reads them
    compensated = rms_against_rigid(model, msg_to_trajectory(msg, joint_names=drives), t_in,
                                     rigid, APPROACH)
    uncompensated = rms_against_rigid(model, msg_to_trajectory(_msg(t_in, arrays),
                                                                joint_names=drives),
                                       t_in, rigid, 0.0)
    assert compensated < 0.3 * uncompensated
    # the received trajectory starts at rest at the input's first point
    first = msg.points[0]
    cols = [DRIVE_ORDER.index(n) for n in NAMES]
    assert np.allclose(first.positions, arrays[0, 0, cols], atol=1e-9)
    assert np.allclose(first.velocities, 0.0, atol=1e-9)


def test_goals_as_nav_path_and_task_yaml_and_bad_ones_refused(planner):
    node, probe, executor = planner
    plans = Inbox(probe, String, "/planner/plan_summary", LATCHED)
    rejections = Inbox(probe, String, "/planner/rejections")
    path_pub = probe.create_publisher(PathMsg, "/planner/path", 10)
    task_pub = probe.create_publisher(String, "/planner/task", 10)
    spin_until(executor, lambda: path_pub.get_subscription_count() > 0
               and task_pub.get_subscription_count() > 0, 10, "the planner's subscriptions")
    # bad ones first: refused at once, with one line naming what is wrong
    bad_path = PathMsg()
    bad_path.poses = [PoseStamped()]
    path_pub.publish(bad_path)
    task_pub.publish(String(data=yaml.safe_dump({
        "start": {"position": [2.6, -0.1, 1.8]},
        "motions": [{"type": "LIN", "goal": {"position": [2.6, 0.1, 1.8]}}],
        "cartesian_limits": {"max_trans_vel": 0.0, "max_trans_acc": 1.0}})))
    spin_until(executor, lambda: len(rejections) >= 2, 10, "two rejections")
    reasons = [json.loads(m.data) for m in rejections.messages]
    assert reasons[0]["source"] == "path" and "at least two positions" in reasons[0]["reason"]
    assert reasons[1]["source"] == "task" and "must be > 0" in reasons[1]["reason"]
    assert all("\n" not in r["reason"] for r in reasons)
    # a task whose geometry is impossible fails in the worker with the reason
    task_pub.publish(String(data=yaml.safe_dump({
        "start": {"position": [2.6, -0.1, 1.8]}, "motions": [{
            "type": "CIRC", "goal": {"position": [2.6, 0.1, 1.8]}, "interim": [2.6, 0.0, 1.8],
            "duration": 1.0}]})))
    spin_until(executor, lambda: len(plans) >= 1, 30, "the failed task's outcome")
    failed = json.loads(plans.last.data)
    assert failed["status"] == "failed" and "collinear" in failed["error"]
    # a path of two waypoints: planned, P's path metrics in the summary
    good = PathMsg()
    for y in (-0.1, 0.1):
        pose = PoseStamped()
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = 2.6, y, 1.8
        good.poses.append(pose)
    path_pub.publish(good)
    spin_until(executor, lambda: len(plans) >= 2, 120, "the path's plan")
    done = json.loads(plans.last.data)
    assert done["ok"] and done["source"] == "path", done
    m = done["path_metrics"]
    assert m["full"]["rms_3d_error_m"] < m["static"]["rms_3d_error_m"] < m["uncompensated"][
        "rms_3d_error_m"]
