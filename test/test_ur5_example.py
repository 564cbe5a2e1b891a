"""The UR5 of example-robot-data with a flexible forearm and a 1 m flexible tool extension
(``config/robots/ur5_flexible``), planned and executed through the generic path:

* ``flexarm plan --robot config/robots/ur5_flexible --motion config/motions/ur5_flexible_move.yaml``
  writes trajectories named by the UR5's URDF joints; read back from the CSV files (the csv
  module) and executed again here as the simulator does (quintic interpolation, then at rest),
  with the integrator step halved until P's error changes by less than 2 %, the compensated
  trajectory keeps P much closer to the rigid arm's path at the nominal angles than the
  uncompensated motion does, and it stays within the URDF's joint limits;
* the planner and simulator nodes take the UR5 the ROS way (``robot_description`` = the URDF
  text, plus the flexible spec): the planner plans the motion file, the simulator executes the
  plan from its default rest pose (the start of the robot's motion.yaml), publishes
  ``/joint_states`` with the URDF joint names plus the flexible coordinates and the URDF with
  the flexible joints; P as it publishes it (``~/end_effector_pose``) stays much closer to the
  rigid arm's path at the nominal angles, over the motion, than P of an offline execution of
  the uncompensated trajectory.

Small and fast: n = 2 sdes per flexible link, a 1.5 s motion, four knots per drive.
"""

from __future__ import annotations

import csv
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg

from flexarm_ros.description.motion import load_motion
from flexarm_ros.description.paths import default_config_dir
from flexarm_ros.description.spec import load_manipulator
from flexarm_ros.errors import ConfigError
from flexarm_ros.execution.run import simulate_run
from flexarm_ros.execution.validation import check_limits, msg_to_trajectory
from flexarm_ros.model import build_model
from flexarm_ros.model.dynamics import points
from flexarm_ros.nodes.planner_node import PlannerNode
from flexarm_ros.nodes.recording import LATCHED
from flexarm_ros.nodes.simulator_node import SimulatorNode
from flexarm_ros.trajectory import JointTrajectory, sample

pytest.register_assert_rewrite("ros_helpers")
from ros_helpers import Inbox, executor_for, overrides, spin_until

pytest_plugins = ["ros_helpers"]  # the ros_context fixture

CONFIG = Path(default_config_dir())
SPEC = CONFIG / "robots" / "ur5_flexible" / "flexible.yaml"
MOTION = CONFIG / "motions" / "ur5_flexible_move.yaml"
UR5_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
              "wrist_2_joint", "wrist_3_joint")
N = 2


@pytest.fixture(scope="module")
def cfg():
    try:
        return load_manipulator(SPEC).with_flexible(n=N)
    except ConfigError as exc:
        if "not installed" in str(exc):  # the URDF is read from example-robot-data
            pytest.skip(str(exc))
        raise


def _read_csv(path: Path) -> JointTrajectory:
    """A trajectory CSV of ``flexarm plan`` (t_s, then <joint>_pos_rad, _vel, _acc, _effort)."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    header, data = rows[0], np.array(rows[1:], dtype=float)
    names = tuple(h.removesuffix("_pos_rad") for h in header if h.endswith("_pos_rad"))
    nj = len(names)
    blocks = [data[:, 1 + k * nj:1 + (k + 1) * nj] for k in range(4)]
    return JointTrajectory(data[:, 0], *blocks, names)


def _rigid_path(model, traj: JointTrajectory, t: np.ndarray) -> np.ndarray:
    """P of the rigid arm (flexible coordinates zero) at the angles of ``traj`` on ``t``."""
    q = np.zeros(model.nq)
    out = []
    for theta in sample(traj, t)[0]:
        q[model.drive_index] = theta
        out.append(points(model, q)["P"])
    return np.array(out)


def _path_error(cfg, traj: JointTrajectory, nominal: JointTrajectory, window: tuple[float, float],
                hold: float = 1.0) -> float:
    """RMS distance of P from the rigid arm's P at the nominal angles over ``window``, executing
    ``traj`` as the simulator does, the step halved from 5 ms until it changes by < 2 %."""
    previous, step = None, 0.005
    while True:
        model = build_model(cfg.with_integrator(step=step))
        sim = simulate_run(model, traj, hold)
        inside = (sim.t >= window[0] - 1e-9) & (sim.t <= window[1] + 1e-9)
        e = np.linalg.norm(sim.P[inside] - _rigid_path(model, nominal, sim.t[inside]), axis=1)
        rms = float(np.sqrt(np.mean(e**2)))
        if previous is not None and abs(rms - previous) <= 0.02 * rms:
            return rms
        assert step > 3e-4, f"P's error does not converge with the step ({previous} -> {rms} m)"
        previous, step = rms, step / 2


def test_cli_plans_the_ur5_and_the_plan_reduces_the_error_of_P(cfg, tmp_path):
    from flexarm_ros.cli import main

    out = tmp_path / "plan"
    assert main(["plan", "--robot", str(SPEC.parent), "--motion", str(MOTION), "--preset", "full",
                 "--n", str(N), "--knots", "4", "--residual-time", "1.0", "--step", "0.01",
                 "--max-evaluations", "60", "--no-baseline", "--out", str(out)]) == 0
    summary = json.loads((out / "result.json").read_text())
    assert summary["settings"]["drives"] == list(UR5_JOINTS[:3])  # the robot's first three
    traj, nominal = _read_csv(out / "trajectory.csv"), _read_csv(out / "nominal_trajectory.csv")
    assert traj.joint_names == nominal.joint_names == UR5_JOINTS
    model = build_model(cfg)
    assert model.drive_names == UR5_JOINTS
    for tr in (traj, nominal):  # rest to rest, within the UR5's joint limits
        assert np.abs(tr.velocities[[0, -1]]).max() < 1e-9
        check_limits(tr, model.limits)
    ta = summary["settings"]["approach_time"]
    motion = load_motion(MOTION, model.drive_names, model.prismatic_drives)
    window = (ta, ta + motion.duration)
    before = _path_error(cfg, nominal, nominal, window)
    after = _path_error(cfg, traj, nominal, window)
    assert before > 1e-3  # the extension sags and lags by millimetres
    assert after < 0.2 * before


def test_planner_and_simulator_nodes_run_the_ur5_from_its_robot_description(cfg, ros_context,
                                                                          tmp_path):
    urdf = Path(cfg.urdf_source).read_text()  # the UR5's own URDF, as robot_state_publisher takes
    robot = {"manipulator_config": str(SPEC), "robot_description": urdf, "n": N}
    bags = str(tmp_path / "bags")
    planner = PlannerNode(context=ros_context, parameter_overrides=overrides(
        **robot, motion_file=str(MOTION), preset="full", knots=4, max_evaluations=30,
        bag_dir=bags))
    simulator = SimulatorNode(context=ros_context, parameter_overrides=overrides(
        **robot, real_time_factor=0.0, hold_time=1.0, bag_dir=bags,
        trajectory_topic="/test/trajectory"))
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, simulator, probe)
    states = Inbox(probe, JointState, "/joint_states")
    poses = Inbox(probe, PoseStamped, "/simulator/end_effector_pose")
    tracking = Inbox(probe, String, "/simulator/tracking_summary", LATCHED)
    plans = Inbox(probe, String, "/planner/plan_summary", LATCHED)
    trajectories = Inbox(probe, JointTrajectoryMsg, "/flexarm/trajectory", LATCHED)
    nominals = Inbox(probe, JointTrajectoryMsg, "/flexarm/nominal_trajectory", LATCHED)
    descriptions = Inbox(probe, String, "/robot_description", LATCHED)
    relay = probe.create_publisher(JointTrajectoryMsg, "/test/trajectory", LATCHED)
    try:
        spin_until(executor, lambda: len(trajectories) >= 1 and len(nominals) >= 1
                   and len(plans) >= 1 and simulator.reference is not None, 120,
                   "the plan and its summary, and the nominal trajectory at the simulator")
        plan = json.loads(plans.last.data)
        assert plan["ok"], plan
        assert list(trajectories.last.joint_names) == list(UR5_JOINTS)
        relay.publish(trajectories.last)
        spin_until(executor, lambda: len(tracking) >= 1, 120, "the simulator's tracking summary")
        summary = json.loads(tracking.last.data)
        assert summary["status"] == "completed" and summary["vs_nominal_path"] is not None, summary
        assert set(summary["max_abs_moment_Nm"]) == set(UR5_JOINTS)
        spin_until(executor, lambda: len(states) >= 1 and len(descriptions) >= 1, 10,
                   "/joint_states and /robot_description")
    finally:
        for node in (planner, simulator, probe):
            node.destroy_node()
    model = build_model(cfg)
    assert list(states.last.name) == list(UR5_JOINTS) + list(model.flex_names)
    published = {j.get("name") for j in ET.fromstring(descriptions.last.data).iter("joint")}
    assert set(UR5_JOINTS) | set(model.flex_names) <= published
    # P over the motion (after the approach) against the rigid arm at the nominal angles: as
    # published by the simulator, and for the uncompensated trajectory executed offline
    nominal = msg_to_trajectory(nominals.last, joint_names=model.drive_names)
    ta = plan["settings"]["approach_time"]
    motion = load_motion(MOTION, model.drive_names, model.prismatic_drives)
    tau = np.array([p.header.stamp.sec + 1e-9 * p.header.stamp.nanosec for p in poses.messages])
    tau -= summary["start_stamp_s"]
    inside = (tau >= ta) & (tau <= ta + motion.duration)
    assert inside.sum() >= 50  # 1.5 s at 50 Hz
    P = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                  for p in poses.messages])[inside]
    compensated = np.sqrt(np.mean(np.sum((P - _rigid_path(model, nominal, tau[inside])) ** 2, 1)))
    sim = simulate_run(model, nominal, 1.0)
    window = (sim.t >= ta) & (sim.t <= ta + motion.duration)
    e = np.linalg.norm(sim.P[window] - _rigid_path(model, nominal, sim.t[window]), axis=1)
    uncompensated = np.sqrt(np.mean(e**2))
    assert uncompensated > 1e-3
    assert compensated < 0.3 * uncompensated
