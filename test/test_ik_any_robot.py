"""Inverse kinematics for any chain, checked against an independent engine: Pinocchio loads the
same URDF text as the model (the spec's attachments included), and its forward kinematics of
every IK solution puts the end point P on the target to 1e-6 m -- with the tool orientation
asked for, with the redundancy rule each robot's spec declares (the paper arm and the UR5: the
tool axis straight down; two_flexible_links: the lift at 0.25 m), within the URDF's position
limits as Pinocchio reads them. The paper arm, the UR5 example and two_flexible_links."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexarm_ros.description.paths import default_config_dir
from flexarm_ros.description.spec import load_manipulator
from flexarm_ros.model import build_model
from flexarm_ros.planner import ik

pin = pytest.importorskip("pinocchio")

ROBOTS = ("paper_arm", "ur5_flexible", "two_flexible_links")


class Engine:
    """Pinocchio's model of the robot's URDF and the frame + offset of P."""

    def __init__(self, model):
        self.pm = pin.buildModelFromXML(model.config.urdf)
        self.data = self.pm.createData()
        ep = model.config.end_point
        self.frame = self.pm.getFrameId(ep.frame)
        self.offset = np.array(ep.offset, float)
        self.names = model.drive_names

    def q(self, theta):
        q = pin.neutral(self.pm)
        for name, v in zip(self.names, theta):
            j = self.pm.joints[self.pm.getJointId(name)]
            if j.nq == 2:  # a continuous joint: (cos, sin)
                q[j.idx_q:j.idx_q + 2] = (math.cos(v), math.sin(v))
            else:
                q[j.idx_q] = v
        return q

    def pose(self, theta):
        """P (m) and the rotation of P's frame in the base frame."""
        pin.framesForwardKinematics(self.pm, self.data, self.q(theta))
        M = self.data.oMf[self.frame]
        return M.translation + M.rotation @ self.offset, M.rotation.copy()

    def joint_origin(self):
        """The origin of the joint that carries P's frame (after :meth:`pose`)."""
        return self.data.oMi[self.pm.frames[self.frame].parentJoint].translation.copy()

    def limits(self):
        """(drives, 2) position limits as Pinocchio reads the URDF (continuous: unbounded)."""
        out = []
        for name in self.names:
            j = self.pm.joints[self.pm.getJointId(name)]
            if j.nq == 2:
                out.append((-math.inf, math.inf))
            else:
                out.append((self.pm.lowerPositionLimit[j.idx_q], self.pm.upperPositionLimit[j.idx_q]))
        return np.array(out)


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request):
    spec = default_config_dir() / "robots" / request.param / "flexible.yaml"
    model = build_model(load_manipulator(spec).with_flexible(n=0))
    return request.param, model, Engine(model)


def _rule_pose(name, rng):
    """Drive angles whose P the robot's redundancy rule can reach: a random pose of the arm
    obeying the rule (checked with Pinocchio below)."""
    if name == "paper_arm":  # elbow up, link 4 vertical: theta4y = theta2 + theta3 + 90 deg
        t2, t3 = rng.uniform(0.4, 1.2), rng.uniform(-1.0, -0.2)
        return np.array([rng.uniform(-2.0, 2.0), t2, t3, 0.0, t2 + t3 + math.pi / 2, 0.0])
    if name == "ur5_flexible":  # lift + elbow + wrist_1 = -pi/2, wrist_2 = -pi/2: tool down
        lift, elbow = rng.uniform(-2.0, -1.2), rng.uniform(0.8, 1.8)
        return np.array([rng.uniform(-2.0, 2.0), lift, elbow, -math.pi / 2 - lift - elbow,
                         -math.pi / 2, 0.0])
    # two_flexible_links: the lift at its posture, the elbow branch of the seed
    return np.array([0.25, rng.uniform(-2.0, 2.0), rng.uniform(0.0, 1.0), rng.uniform(-2.0, -0.5)])


def test_ik_reaches_the_target_with_the_robots_redundancy_rule(robot):
    name, model, engine = robot
    rng = np.random.default_rng(11)
    lim = engine.limits()
    for _ in range(8):
        theta = _rule_pose(name, rng)
        x, R = engine.pose(theta)
        sol = ik.solve(model, x)
        P, Rs = engine.pose(sol)
        assert np.linalg.norm(P - x) < 1e-6
        assert np.all(sol >= lim[:, 0] - 1e-12) and np.all(sol <= lim[:, 1] + 1e-12)
        rule = model.config.planning
        if rule.tool_axis is not None:  # the tool axis: from P's body origin (its joint) to P
            axis = P - engine.joint_origin()
            assert np.allclose(axis / np.linalg.norm(axis), rule.tool_axis, atol=1e-6)
        for drive, value in rule.posture:
            assert sol[model.drive_names.index(drive)] == pytest.approx(value, abs=1e-6)


@pytest.mark.parametrize("name", ["paper_arm", "ur5_flexible"])
def test_ik_reaches_position_and_orientation_where_the_robot_has_six_drives(name):
    spec = default_config_dir() / "robots" / name / "flexible.yaml"
    model = build_model(load_manipulator(spec).with_flexible(n=0))
    engine = Engine(model)
    rng = np.random.default_rng(5)
    lim = engine.limits()
    for _ in range(6):
        theta = _rule_pose(name, rng) + rng.uniform(-0.3, 0.3, 6)  # any orientation
        x, R = engine.pose(theta)
        sol = ik.solve(model, x, rotation=R, theta0=theta + rng.uniform(-0.1, 0.1, 6))
        P, Rs = engine.pose(sol)
        assert np.linalg.norm(P - x) < 1e-6
        assert np.linalg.norm(pin.log3(Rs.T @ R)) < 1e-6  # the same orientation
        assert np.all(sol >= lim[:, 0] - 1e-12) and np.all(sol <= lim[:, 1] + 1e-12)


def test_ik_keeps_the_urdf_limits_and_names_the_nearest_point():
    """two_flexible_links: a point straight above the reach of the lift's top position needs a
    lift beyond its 0.5 m limit; the IK stops at the limit and names the nearest point, which
    Pinocchio's forward kinematics at the lift's upper limit confirms is as high as P gets."""
    spec = default_config_dir() / "robots" / "two_flexible_links" / "flexible.yaml"
    model = build_model(load_manipulator(spec).with_flexible(n=0))
    engine = Engine(model)
    # the top of the workspace: lift at 0.5 m, the arm straight up
    top, _ = engine.pose(np.array([0.5, 0.0, math.pi / 2, 0.0]))
    with pytest.raises(ik.UnreachableError, match="nearest point reached") as err:
        ik.solve(model, top + [0.0, 0.0, 0.3])
    stated = float(str(err.value).split("P stays ")[1].split(" m")[0])
    assert stated == pytest.approx(0.3, abs=1e-4)


def test_an_orientation_is_refused_where_the_robot_lacks_the_drives():
    spec = default_config_dir() / "robots" / "two_flexible_links" / "flexible.yaml"
    model = build_model(load_manipulator(spec).with_flexible(n=0))
    with pytest.raises(ik.UnreachableError, match="orientation: the robot's drives turn"):
        ik.solve(model, np.array([1.5, 0.0, 1.2]), rotation=np.eye(3))


def test_path_orientations_are_honoured_where_the_robot_has_the_drives():
    """A nav_msgs/Path-like list of poses (tasks.task_from_points): on the UR5 the reference ends
    at the last pose's position and orientation (Pinocchio's forward kinematics of its last
    drive angles); on two_flexible_links (four drives) the orientations are dropped and the
    positions still reached."""
    from scipy.spatial.transform import Rotation

    from flexarm_ros.planner.tasks import build_reference, task_from_points

    rng = np.random.default_rng(2)
    for name in ("ur5_flexible", "two_flexible_links"):
        spec = default_config_dir() / "robots" / name / "flexible.yaml"
        model = build_model(load_manipulator(spec).with_flexible(n=0))
        engine = Engine(model)
        a = _rule_pose(name, rng)
        b = a + np.r_[0.2, 0.1, -0.1, 0.15, 0.1, 0.2][:a.size] * (1 if a.size == 6 else 0.5)
        poses = [engine.pose(a), engine.pose(b)]
        pts = np.array([p for p, _ in poses])
        quats = np.array([Rotation.from_matrix(R).as_quat() for _, R in poses])
        task = task_from_points(pts, max_trans_vel=0.5, max_trans_acc=1.0, orientations=quats)
        ref = build_reference(model, task)
        P, R = engine.pose(ref.end)
        assert np.linalg.norm(P - pts[1]) < 1e-6
        if name == "ur5_flexible":
            assert np.linalg.norm(pin.log3(R.T @ poses[1][1])) < 1e-6


@pytest.mark.parametrize("planning,field", [
    ({"static_drives": ["theta9"]}, "planning.static_drives"),
    ({"corrected_drives": {"task": ["theta1", "theta1"]}}, "planning.corrected_drives.task"),
    ({"tool_axis": [0, 0, 0]}, "planning.tool_axis"),
    ({"ik_seed_deg": {"elbow": 10}}, "planning.ik_seed_deg"),
    ({"redundancy": 1}, "planning"),
])
def test_a_bad_planning_block_is_refused_naming_the_field(planning, field, tmp_path):
    import yaml

    from flexarm_ros.errors import ConfigError

    src = default_config_dir() / "robots" / "paper_arm" / "flexible.yaml"
    data = yaml.safe_load(src.read_text())
    data["urdf"] = str(src.parent / data["urdf"])
    data.pop("motion", None)
    data["planning"] = planning
    spec = tmp_path / "flexible.yaml"
    spec.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as err:
        load_manipulator(spec)
    assert str(err.value).startswith(field) and "\n" not in str(err.value)
