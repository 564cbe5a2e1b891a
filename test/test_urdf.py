"""The URDFs: the shipped paper_arm.urdf and the published URDF of the discretised robot load in
three independent readers (urdfdom's urdf_parser_py, yourdfpy, MuJoCo) and agree with the model
(masses, P at several poses); /tf as a tree composes to the model's kinematics (issue 9)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

urdf = pytest.importorskip("urdf_parser_py.urdf")

from flexarm_ros.cli import main
from flexarm_ros.description.paths import default_config_dir
from flexarm_ros.model import build_model
from flexarm_ros.model.dynamics import frame_pose, points
from flexarm_ros.model.publish import build_urdf, tf_transforms

PAPER_URDF = Path(default_config_dir()) / "robots" / "paper_arm" / "paper_arm.urdf"


def _rot(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _rpy(r, p, y):
    return _rot([0, 0, 1], y) @ _rot([0, 1, 0], p) @ _rot([1, 0, 0], r)


def _urdf_pose(robot, q_by_name, link):
    """Walk the URDF chain from the root to ``link`` with urdf_parser_py's joints."""
    R, p = np.eye(3), np.zeros(3)
    for name in robot.get_chain(robot.get_root(), link, links=False):
        j = robot.joint_map[name]
        p = p + R @ np.array(j.origin.xyz)
        R = R @ _rpy(*j.origin.rpy)
        if j.type in ("revolute", "continuous"):
            R = R @ _rot(j.axis, q_by_name[name])
    return R, p


def _random_q(model, rng):
    q = rng.uniform(-0.5, 0.5, model.nq)
    q[model.flex_index] *= 0.2
    return q


@pytest.mark.parametrize("n", [0, 4])
def test_published_urdf_matches_the_model(n, paper_cfg):
    model = build_model(paper_cfg.with_flexible(n=n))
    robot = urdf.URDF.from_xml_string(build_urdf(model))
    movable = [j.name for j in robot.joints if j.type in ("revolute", "continuous")]
    assert sorted(movable) == sorted(model.q_names)  # one joint per JointState name
    masses = [link.inertial.mass for link in robot.links if link.inertial]
    assert sum(masses) == pytest.approx(model.total_mass, rel=1e-9)
    rng = np.random.default_rng(n)
    for _ in range(3):
        q = _random_q(model, rng)
        _, P = _urdf_pose(robot, dict(zip(model.q_names, q)), "P")
        assert np.allclose(P, points(model, q)["P"], atol=1e-9)


def test_tf_tree_follows_the_urdf_and_composes_to_the_model(paper_cfg):
    """Each transform is a child frame in its URDF parent's frame (as robot_state_publisher
    sends it); composing them from the root gives every frame's pose of the model; the fixed
    joints go to /tf_static; link3 (the tip-deflection frame) exists."""
    model = build_model(paper_cfg.with_flexible(n=3))
    robot = urdf.URDF.from_xml_string(build_urdf(model))
    urdf_edges = {(j.parent, j.child) for j in robot.joints}
    q = _random_q(model, np.random.default_rng(5))
    moving, static = tf_transforms(model, q, fixed=False), tf_transforms(model, q, fixed=True)
    edges = [(parent, child) for parent, child, _, _ in moving + static]
    assert set(edges) == urdf_edges and len(edges) == len(urdf_edges)
    assert {(j.parent, j.child) for j in robot.joints if j.type == "fixed"} == {
        (p, c) for p, c, _, _ in static}
    assert "link3" in robot.link_map
    pose = {model.root: (np.eye(3), np.zeros(3))}
    todo = moving + static
    while todo:  # compose parent -> child until every frame is reached
        rest = []
        for parent, child, t, quat in todo:
            if parent not in pose:
                rest.append((parent, child, t, quat))
                continue
            x, y, z, w = quat
            Rq = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                           [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                           [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
            Rp, pp = pose[parent]
            pose[child] = (Rp @ Rq, pp + Rp @ t)
        assert len(rest) < len(todo)
        todo = rest
    for name in model.frames:
        R, p = frame_pose(model, name, q)
        assert np.allclose(pose[name][0], R, atol=1e-12) and np.allclose(pose[name][1], p, atol=1e-12)
    assert np.allclose(pose["P"][1], points(model, q)["P"], atol=1e-12)


def _mujoco_P(text: str, model, q) -> tuple[float, np.ndarray]:
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_string(text)
    d = mujoco.MjData(m)
    for name, value in zip(model.q_names, q):
        if name in [m.joint(k).name for k in range(m.njnt)]:
            d.qpos[m.joint(name).qposadr[0]] = value
    mujoco.mj_kinematics(m, d)
    b = m.body("link4").id
    return float(m.body_mass.sum()), d.xpos[b] + d.xmat[b].reshape(3, 3) @ np.array([0.6, 0.0, 0.0])


@pytest.mark.parametrize("published", [False, True])
def test_mujoco_loads_the_urdf_as_is(published, paper_cfg):
    """Issue 9: MuJoCo rejected frame links without inertial; the shipped URDF and the published
    one load, with the model's mass and P at two poses."""
    model = build_model(paper_cfg.with_flexible(n=3 if published else 0))
    text = build_urdf(model) if published else PAPER_URDF.read_text()
    for q in (np.zeros(model.nq), _random_q(model, np.random.default_rng(2))):
        if not published:
            q[model.flex_index] = 0.0
        mass, P = _mujoco_P(text, model, q)
        assert mass == pytest.approx(model.total_mass, rel=1e-9)
        assert np.allclose(P, points(model, q)["P"], atol=1e-9)


def test_yourdfpy_reads_the_published_urdf(tmp_path, paper_cfg):
    yourdfpy = pytest.importorskip("yourdfpy")
    model = build_model(paper_cfg.with_flexible(n=2))
    path = tmp_path / "arm.urdf"
    path.write_text(build_urdf(model))
    robot = yourdfpy.URDF.load(str(path), load_meshes=False, build_collision_scene_graph=False)
    q = _random_q(model, np.random.default_rng(3))
    robot.update_cfg({name: float(v) for name, v in zip(model.q_names, q)})
    T = robot.get_transform("P", "base")
    assert np.allclose(T[:3, 3], points(model, q)["P"], atol=1e-9)


def test_cli_urdf_writes_a_file(tmp_path, capsys):
    out = tmp_path / "arm.urdf"
    assert main(["urdf", "--n", "2", "--out", str(out)]) == 0
    assert out.read_text().startswith("<?xml") and "link3_sde2_phi3" in out.read_text()


def test_nodes_take_the_urdf_as_a_robot_description_string(paper_cfg):
    """The nodes' ``robot_description`` parameter (a URDF string, as robot_state_publisher takes
    it) replaces the URDF the spec names: here the paper arm with 1 kg more on link 4."""
    pytest.importorskip("rclpy")
    from flexarm_ros.nodes.parameters import manipulator_from

    text = PAPER_URDF.read_text().replace('<mass value="16.850160000000006"/>',
                                          '<mass value="17.850160000000006"/>')
    values = {"manipulator_config": "", "robot_description": text, "n": 2, "variant": ""}
    heavier = build_model(manipulator_from(values))
    shipped = build_model(manipulator_from({**values, "robot_description": ""}))
    assert heavier.total_mass - shipped.total_mass == pytest.approx(1.0, rel=1e-12)
    assert heavier.config.urdf_source == "<robot_description>"
