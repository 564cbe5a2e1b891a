"""Tasks in space on every shipped robot through ``flexarm plan --robot ... --task ...``: the
UR5 example's LIN, two_flexible_links' LIN and the paper arm's PTP from its stretched rest pose
(``config/tasks/``) exit 0 and write the trajectories in the robot's URDF joint names. The
nominal (rigid) trajectory is checked with an independent engine: Pinocchio's forward kinematics
of its samples puts P on the task's straight line, with the robot's redundancy rule (the UR5's
extension vertical; two_flexible_links' lift at 0.25 m), and the PTP's ends are the task's
joint angles. Small: n = 2, 3 knots, 2 simulations of search."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace

import numpy as np
import pytest
import yaml

from flexarm_ros.cli import main
from flexarm_ros.description.paths import default_config_dir
from flexarm_ros.description.spec import load_manipulator

pin = pytest.importorskip("pinocchio")
CONFIG = default_config_dir()


def _plan(robot, task, tmp_path):
    out = tmp_path / "out"
    code = main(["plan", "--robot", str(CONFIG / "robots" / robot), "--task",
                 str(CONFIG / "tasks" / f"{task}.yaml"), "--n", "2", "--step", "0.01",
                 "--knots", "3", "--max-evaluations", "2", "--out", str(out)])
    assert code == 0
    return out


def _columns(path):
    with path.open() as f:
        return next(csv.reader(f))


@pytest.mark.parametrize("robot,task", [("ur5_flexible", "ur5_lin"),
                                        ("two_flexible_links", "two_links_lin")])
def test_lin_on_another_robot(robot, task, tmp_path):
    out = _plan(robot, task, tmp_path)
    cfg = load_manipulator(CONFIG / "robots" / robot / "flexible.yaml")
    pm = pin.buildModelFromXML(cfg.urdf)
    data = pm.createData()
    joints = [pm.names[i] for i in range(1, pm.njoints)]
    header = _columns(out / "trajectory.csv")
    assert all(f"{j}_pos_rad" in header for j in joints)  # the URDF's joint names
    cols = {j: header.index(f"{j}_pos_rad") for j in joints}
    spec = yaml.safe_load((CONFIG / "tasks" / f"{task}.yaml").read_text())
    a = np.array(spec["start"]["position"])
    b = np.array(spec["motions"][0]["goal"]["position"])
    frame = pm.getFrameId(cfg.end_point.frame)
    offset = np.array(cfg.end_point.offset)
    with (out / "nominal_trajectory.csv").open() as f:
        rows = list(csv.reader(f))[1:]
    for r in rows[:: max(1, len(rows) // 25)]:
        q = np.array([float(r[cols[j]]) for j in joints])
        pin.framesForwardKinematics(pm, data, q)
        M = data.oMf[frame]
        P = M.translation + M.rotation @ offset
        s = np.clip((P - a) @ (b - a) / np.dot(b - a, b - a), 0.0, 1.0)
        assert np.linalg.norm(P - (a + s * (b - a))) < 1e-6  # on the line
        if robot == "ur5_flexible":  # the extension hangs vertically
            axis = P - data.oMi[pm.frames[frame].parentJoint].translation
            assert np.allclose(axis / np.linalg.norm(axis), [0, 0, -1], atol=1e-6)
        else:  # the lift at its posture
            assert q[joints.index("lift")] == pytest.approx(0.25, abs=1e-6)
    result = json.loads((out / "result.json").read_text())
    m = result["path_metrics"]
    assert m["static"]["final_P_offset_m"] < 0.1 * m["uncompensated"]["final_P_offset_m"]


def test_ptp_from_the_paper_arms_rest_pose(tmp_path):
    out = _plan("paper_arm", "ptp", tmp_path)
    header = _columns(out / "nominal_trajectory.csv")
    spec = yaml.safe_load((CONFIG / "tasks" / "ptp.yaml").read_text())
    with (out / "nominal_trajectory.csv").open() as f:
        rows = list(csv.reader(f))[1:]
    for row, given in ((rows[0], spec["start"]["joints_deg"]),
                       (rows[-1], spec["motions"][0]["goal"]["joints_deg"])):
        for name, deg in given.items():
            col = header.index(f"{name}_pos_rad")
            assert float(row[col]) == pytest.approx(math.radians(deg), abs=1e-9)
    assert json.loads((out / "result.json").read_text())["path_metrics"]["full"]


def test_filter_mode_from_the_paper_arms_rest_pose():
    """A rigid quintic PTP starting at the paper arm's rest pose (link 3 stretched) is
    compensated (static compensation at the stretched pose included); the compensated
    trajectory, executed again, keeps P nearer the rigid arm's P (Pinocchio, from the URDF) at
    the input's samples than the input itself does."""
    from flexarm_ros.description.spec import paper_config
    from flexarm_ros.model import build_model, simulate_drives
    from flexarm_ros.model.simulate import time_grid
    from flexarm_ros.planner.path_compensation import TASK_SETTINGS, compensate_trajectory
    from flexarm_ros.trajectory import JointTrajectory, sample

    cfg = paper_config()
    model = build_model(cfg.with_flexible(n=2))
    names = model.drive_names
    t = np.linspace(0.0, 2.0, 41)
    s = t / 2.0
    b, bd, bdd = (10 * s**3 - 15 * s**4 + 6 * s**5, (30 * s**2 - 60 * s**3 + 30 * s**4) / 2.0,
                  (60 * s - 180 * s**2 + 120 * s**3) / 4.0)
    a, d = np.radians([0, 45, 0, 0, 135, 0]), np.radians([30, -5, 10, 0, 5, 0])
    pos = a + np.outer(b, d)
    traj = JointTrajectory(t, pos, np.outer(bd, d), np.outer(bdd, d), np.zeros_like(pos), names)
    settings = replace(TASK_SETTINGS, approach_time=1.0, knots=6, residual_time=0.5, step=0.01)
    out, p = compensate_trajectory(model, traj, hold=0.5, settings=settings)
    assert out.joint_names == names and np.allclose(out.positions[0], pos[0], atol=1e-9)
    pm = pin.buildModelFromXML(cfg.urdf)
    data = pm.createData()
    frame = pm.getFrameId(cfg.end_point.frame)

    def rigid_P(th):
        q = pin.neutral(pm)
        for name, v in zip(names, th):
            j = pm.joints[pm.getJointId(name)]
            if j.nq == 2:
                q[j.idx_q:j.idx_q + 2] = (math.cos(v), math.sin(v))
            else:
                q[j.idx_q] = v
        pin.framesForwardKinematics(pm, data, q)
        return data.oMf[frame].translation.copy()

    rigid = np.array([rigid_P(th) for th in pos])

    def rms(tr, offset):
        tt = time_grid(tr.duration + 0.5, model.config.integrator.step)
        ps, vs, acs, _ = sample(tr, tt)
        vs[tt > tr.duration], acs[tt > tr.duration] = 0.0, 0.0
        P = simulate_drives(model, tt, ps, vs, acs).P
        Pi = np.column_stack([np.interp(t + offset, tt, P[:, i]) for i in range(3)])
        return float(np.sqrt(np.mean(np.sum((Pi - rigid) ** 2, axis=1))))

    assert rms(out, 1.0) < 0.5 * rms(traj, 0.0)
