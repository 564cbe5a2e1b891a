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
