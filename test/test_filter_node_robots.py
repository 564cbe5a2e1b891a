"""Filter mode and tasks through the planner node on a robot other than the paper arm: the UR5
example (``manipulator_config`` = its spec). ``~/rigid_trajectory`` with the UR5's joint names
(in another order) comes back compensated with the same names, order and timing after the
approach; a ``~/task`` LIN of the extension's tip is planned. The compensated trajectory as
received is executed again here on the flexible model and its P compared with the rigid arm's P
at the input's samples, computed by Pinocchio from the URDF (an independent engine)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import rclpy
import yaml
from builtin_interfaces.msg import Duration
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from flexarm_ros.description.paths import default_config_dir
from flexarm_ros.description.spec import load_manipulator
from flexarm_ros.execution.validation import msg_to_trajectory
from flexarm_ros.model import build_model
from flexarm_ros.nodes.planner_node import PlannerNode
from flexarm_ros.nodes.recording import LATCHED

pytest.register_assert_rewrite("ros_helpers")
from ros_helpers import Inbox, executor_for, overrides, spin_until
from test_filter_node import rms_against_rigid  # the same execution and comparison

pytest_plugins = ["ros_helpers"]  # the ros_context fixture
pin = pytest.importorskip("pinocchio")

SPEC = default_config_dir() / "robots" / "ur5_flexible" / "flexible.yaml"
N = 2
APPROACH = 1.0
HOLD = 0.5


def _rigid_ptp(names, duration=1.5, rate=20.0):
    """A minimum-jerk PTP of the UR5 (pan 0 -> 30 deg, lift -90 -> -80, elbow 90 -> 80, the
    extension kept vertical) in ``names``' order: times and (positions, rates, accelerations)."""
    t = np.linspace(0.0, duration, int(duration * rate) + 1)
    s = t / duration
    b = 10 * s**3 - 15 * s**4 + 6 * s**5
    bd = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
    bdd = (60 * s - 180 * s**2 + 120 * s**3) / duration**2
    start = {"shoulder_pan_joint": 0, "shoulder_lift_joint": -90, "elbow_joint": 90,
             "wrist_1_joint": -90, "wrist_2_joint": -90, "wrist_3_joint": 0}
    move = {"shoulder_pan_joint": 30, "shoulder_lift_joint": 10, "elbow_joint": -10}
    a = np.radians([start[n] for n in names])
    d = np.radians([move.get(n, 0.0) for n in names])
    return t, np.stack([a + np.outer(b, d), np.outer(bd, d), np.outer(bdd, d)])


def _msg(names, t, arrays):
    msg = JointTrajectory(joint_names=list(names))
    for k, tk in enumerate(t):
        sec = math.floor(tk + 1e-12)
        msg.points.append(JointTrajectoryPoint(
            positions=arrays[0, k].tolist(), velocities=arrays[1, k].tolist(),
            accelerations=arrays[2, k].tolist(),
            time_from_start=Duration(sec=int(sec), nanosec=round((tk - sec) * 1e9))))
    return msg


def _pinocchio_P(cfg, names, positions):
    pm = pin.buildModelFromXML(cfg.urdf)
    data = pm.createData()
    frame = pm.getFrameId(cfg.end_point.frame)
    out = []
    for row in positions:
        q = pin.neutral(pm)
        for name, v in zip(names, row):
            q[pm.joints[pm.getJointId(name)].idx_q] = v
        pin.framesForwardKinematics(pm, data, q)
        M = data.oMf[frame]
        out.append(M.translation + M.rotation @ np.array(cfg.end_point.offset))
    return np.array(out)


def test_ur5_filter_mode_and_task_through_the_planner_node(ros_context, tmp_path):
    cfg = load_manipulator(SPEC)
    node = PlannerNode(context=ros_context, parameter_overrides=overrides(
        manipulator_config=str(SPEC), n=N, plan_on_start=False, max_evaluations=400,
        filter_hold=HOLD, filter_approach_time=APPROACH, bag_dir=str(tmp_path / "bags")))
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, node, probe)
    try:
        plans = Inbox(probe, String, "/planner/plan_summary", LATCHED)
        out = Inbox(probe, JointTrajectory, "/flexarm/trajectory", LATCHED)
        rigid_pub = probe.create_publisher(JointTrajectory, "/planner/rigid_trajectory", 10)
        task_pub = probe.create_publisher(String, "/planner/task", 10)
        spin_until(executor, lambda: rigid_pub.get_subscription_count() > 0
                   and task_pub.get_subscription_count() > 0, 10, "the planner's subscriptions")
        names = ["wrist_3_joint", "elbow_joint", "shoulder_pan_joint", "wrist_1_joint",
                 "shoulder_lift_joint", "wrist_2_joint"]  # not the model's order
        t_in, arrays = _rigid_ptp(names)
        rigid_pub.publish(_msg(names, t_in, arrays))
        spin_until(executor, lambda: len(plans) >= 1 and len(out) >= 1, 300, "the compensation")
        summary = json.loads(plans.last.data)
        assert summary["ok"] and summary["source"] == "rigid_trajectory", summary
        msg = out.last
        assert list(msg.joint_names) == names
        times = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec
                          for p in msg.points])
        after = times >= APPROACH - 1e-9
        assert np.allclose(times[after], APPROACH + t_in, atol=1e-9)
        model = build_model(cfg.with_flexible(n=N))
        rigid = _pinocchio_P(cfg, names, arrays[0])
        drives = model.drive_names
        compensated = rms_against_rigid(model, msg_to_trajectory(msg, joint_names=drives), t_in, rigid,
                           APPROACH)
        uncompensated = rms_against_rigid(model, msg_to_trajectory(_msg(names, t_in, arrays),
                                                      joint_names=drives), t_in, rigid, 0.0)
        assert compensated < 0.5 * uncompensated
        # a task in space on the UR5: a short LIN of the extension's tip
        task_pub.publish(String(data=yaml.safe_dump({
            "start": {"position": [0.45, -0.05, -0.55]},
            "motions": [{"type": "LIN", "goal": {"position": [0.45, 0.05, -0.55]},
                         "duration": 1.0, "profile": "cycloidal"}], "hold": HOLD})))
        spin_until(executor, lambda: len(plans) >= 2, 300, "the task's plan")
        done = json.loads(plans.last.data)
        assert done["ok"] and done["source"] == "task", done
        m = done["path_metrics"]
        assert m["full"]["rms_3d_error_m"] < m["uncompensated"]["rms_3d_error_m"]
    finally:
        node.destroy_node()
        probe.destroy_node()
