"""The URDF of the discretised arm: parses, names its joints like /joint_states, carries the
model's masses and inertias, and puts P where the model does."""

from __future__ import annotations

import numpy as np
import pytest

urdf = pytest.importorskip("urdf_parser_py.urdf")

from flexarm_ros.cli import main
from flexarm_ros.model import build_model
from flexarm_ros.model.dynamics import points
from flexarm_ros.urdf import build_urdf


def _rot(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _urdf_point(robot, q_by_name, link="P"):
    """Walk the URDF chain from the base to ``link`` (origins have rpy = 0 here)."""
    chain = robot.get_chain(robot.get_root(), link, links=False)
    R, p = np.eye(3), np.zeros(3)
    for name in chain:
        j = robot.joint_map[name]
        assert j.origin.rpy == [0.0, 0.0, 0.0]
        p = p + R @ np.array(j.origin.xyz)
        if j.type == "revolute":
            R = R @ _rot(j.axis, q_by_name[name])
    return p


@pytest.mark.parametrize("n", [0, 4])
def test_urdf_matches_the_model(n, paper_cfg):
    model = build_model(paper_cfg.with_flexible(n=n))
    robot = urdf.URDF.from_xml_string(build_urdf(model))
    revolute = [j.name for j in robot.joints if j.type == "revolute"]
    assert sorted(revolute) == sorted(model.q_names)  # one joint per JointState name
    masses = [link.inertial.mass for link in robot.links if link.inertial]
    assert sum(masses) == pytest.approx(model.total_mass, rel=1e-9)
    traces = sum(np.trace(np.array(link.inertial.inertia.to_matrix())) for link in robot.links
                 if link.inertial)
    assert traces == pytest.approx(float(np.trace(model.kernel.inertia, axis1=1, axis2=2).sum()),
                                   rel=1e-9)
    rng = np.random.default_rng(n)
    q = rng.uniform(-0.5, 0.5, model.nq)
    assert np.allclose(_urdf_point(robot, dict(zip(model.q_names, q))), points(model, q)["P"],
                       atol=1e-9)


def test_cli_urdf_writes_a_file(tmp_path, capsys):
    out = tmp_path / "arm.urdf"
    assert main(["urdf", "--n", "2", "--out", str(out)]) == 0
    assert out.read_text().startswith("<?xml") and "sde2_phi3" in out.read_text()
