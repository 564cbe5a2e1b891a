"""The exported URDF is the model (issue 20): MuJoCo loading ``build_urdf`` of every shipped robot
at n = 3 (and of one with elastic drives, spec ``flexible_joints``), with the sde joints' and
the elastic drives' stiffness read from the export itself (the SDFormat extension
``<gazebo reference><springStiffness>``, as Gazebo reads it) and its gravity, finds the model's
static sag of P (to 1e-6 relative) and its first natural frequency about that equilibrium, drives
held (to 1e-4). MuJoCo's side uses only MuJoCo: its inverse dynamics (gravity and the joint
springs) solved for the equilibrium by Newton's method, its tangent by central differences, its
mass matrix. The payload on the UR5's extension sits on the rfe holding its centre (the sag of a
payload lumped at the flange would be a quarter of it). The UR5's ``package://`` meshes resolve to
installed files, and MuJoCo loads the export with them as plain paths.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from flexarm_ros.description.paths import default_config_dir
from flexarm_ros.description.spec import load_manipulator
from flexarm_ros.errors import ConfigError
from flexarm_ros.model import build_model
from flexarm_ros.model.dynamics import gravity_forces, mass_matrix, points
from flexarm_ros.model.publish import build_urdf
from flexarm_ros.model.statics import static_equilibrium

mujoco = pytest.importorskip("mujoco")

ROBOTS = Path(default_config_dir()) / "robots"
SHIPPED = sorted(p.name for p in ROBOTS.iterdir() if (p / "flexible.yaml").is_file())
GRAVITY = (0.0, -9.81, 0.0)  # for a robot specified without gravity: the spin-up beam, which
# bends in its horizontal plane only, then sags in that plane


def _model(name: str, n: int = 3):
    try:
        cfg = load_manipulator(ROBOTS / name / "flexible.yaml")
    except ConfigError as exc:
        if "not installed" in str(exc):  # the UR5's URDF comes from example-robot-data
            pytest.skip(str(exc))
        raise
    cfg = cfg.with_flexible(n=n, variant="nonlinear")  # MuJoCo's gravity is the nonlinear one
    if not np.any(cfg.gravity):
        from dataclasses import replace

        cfg = replace(cfg, gravity=GRAVITY)
    return build_model(cfg)


class MujocoArm:
    """The export loaded in MuJoCo, its sde springs set from the export's own extension."""

    def __init__(self, text: str, model) -> None:
        root = ET.fromstring(text)
        springs = {g.get("reference"): float(g.findtext("springStiffness"))
                   for g in root.findall("gazebo") if g.find("springStiffness") is not None}
        self.m = m = mujoco.MjModel.from_xml_string(text)
        self.d = mujoco.MjData(m)
        m.opt.gravity[:] = model.gravity
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT  # the sdes' +-0.5 rad limits
        names = [m.joint(k).name for k in range(m.njnt)]
        for k, name in enumerate(names):
            m.jnt_stiffness[k] = springs.get(name, 0.0)
        m.qpos_spring[:] = 0.0
        self.dof = {name: int(m.jnt_dofadr[k]) for k, name in enumerate(names)}
        self.flex = [self.dof[c] for c in model.flex_names]
        self.springs = springs
        self.q = np.zeros(m.nq)
        self.drive = [self.dof[d] for d in model.drive_names]

    def hold(self, phi: np.ndarray) -> np.ndarray:
        """The generalised forces on the flexible dofs needed to hold phi at rest (zero at
        an equilibrium): MuJoCo's inverse dynamics with its gravity and joint springs."""
        self.d.qpos[:] = self.q
        self.d.qpos[self.flex] = phi
        self.d.qvel[:] = 0.0
        self.d.qacc[:] = 0.0
        mujoco.mj_inverse(self.m, self.d)
        return self.d.qfrc_inverse[self.flex].copy()

    def tangent(self, phi: np.ndarray, eps: float = 1e-6) -> np.ndarray:
        cols = []
        for i in range(phi.size):
            e = np.zeros_like(phi)
            e[i] = eps
            cols.append((self.hold(phi + e) - self.hold(phi - e)) / (2 * eps))
        return np.column_stack(cols)

    def equilibrium(self, theta: np.ndarray) -> np.ndarray:
        self.q[:] = 0.0
        self.q[self.drive] = theta
        phi = np.zeros(len(self.flex))
        for _ in range(30):
            step = np.linalg.solve(self.tangent(phi), self.hold(phi))
            phi -= step
            if np.abs(step).max() < 1e-13:
                return phi
        raise AssertionError("MuJoCo's equilibrium did not converge")

    def mass(self, phi: np.ndarray) -> np.ndarray:
        self.d.qpos[:] = self.q
        self.d.qpos[self.flex] = phi
        mujoco.mj_forward(self.m, self.d)
        M = np.zeros((self.m.nv, self.m.nv))
        if hasattr(self.d, "qM"):  # MuJoCo < 3.4
            mujoco.mj_fullM(self.m, M, self.d.qM)
        else:
            mujoco.mj_fullM(self.m, self.d, M)
        return M[np.ix_(self.flex, self.flex)]

    def point(self, link: str, offset: np.ndarray, phi: np.ndarray) -> np.ndarray:
        self.d.qpos[:] = self.q
        self.d.qpos[self.flex] = phi
        mujoco.mj_kinematics(self.m, self.d)
        b = self.m.body(link).id
        return self.d.xpos[b] + self.d.xmat[b].reshape(3, 3) @ offset


def _first_frequency(K: np.ndarray, M: np.ndarray) -> float:
    """Hz: the lowest of K v = omega^2 M v (drives held)."""
    w2 = np.linalg.eigvals(np.linalg.solve(M, K)).real
    return float(np.sqrt(w2.min()) / (2 * np.pi))


def _model_tangent(model, q: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """C + d G_f / d phi of the model at q (central differences of its gravity forces)."""
    f = model.flex_index
    cols = []
    for i in f:
        e = np.zeros(model.nq)
        e[i] = eps
        cols.append((gravity_forces(model, q + e) - gravity_forces(model, q - e))[f] / (2 * eps))
    return np.diag(model.stiffness) + np.column_stack(cols)


def _sag_and_first_mode(model, text: str) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The static sag of P and the first natural frequency about the equilibrium (drives held)
    at random drive angles: the model's, and MuJoCo's loading the export ``text``."""
    arm = MujocoArm(text, model)
    assert sorted(arm.springs) == sorted(model.flex_names)  # every spring joint carries its c
    theta = np.random.default_rng(3).uniform(-0.6, 0.6, len(model.drive_names))
    # the model: its equilibrium, sag of P, tangent and mass matrix
    phi = static_equilibrium(model, theta)
    q, q0 = np.zeros(model.nq), np.zeros(model.nq)
    q[model.drive_index] = q0[model.drive_index] = theta
    q[model.flex_index] = phi
    sag = points(model, q)["P"] - points(model, q0)["P"]
    f = model.flex_index
    f1 = _first_frequency(_model_tangent(model, q), mass_matrix(model, q)[np.ix_(f, f)])
    # MuJoCo
    link = next(n for n, fr in model.frames.items() if fr.body == model.p_body and not fr.fixed
                and np.allclose(fr.rotation, np.eye(3)) and not np.any(fr.offset))
    phi_mj = arm.equilibrium(theta)
    sag_mj = arm.point(link, model.p_offset, phi_mj) - arm.point(link, model.p_offset, 0 * phi_mj)
    f1_mj = _first_frequency(arm.tangent(phi_mj), arm.mass(phi_mj))
    return sag, sag_mj, f1, f1_mj


@pytest.mark.parametrize("name", SHIPPED)
def test_mujoco_loading_the_export_has_the_models_sag_and_first_mode(name):
    model = _model(name)
    sag, sag_mj, f1, f1_mj = _sag_and_first_mode(model, build_urdf(model, meshes="drop"))
    assert np.linalg.norm(sag) > 1e-4  # a sag worth comparing (m)
    assert np.linalg.norm(sag_mj - sag) <= 1e-6 * np.linalg.norm(sag), (name, sag, sag_mj)
    assert f1_mj == pytest.approx(f1, rel=1e-4), name


def test_elastic_drives_are_exported_as_motor_and_spring_joints():
    """Joint elasticity (spec ``flexible_joints``) on two_flexible_links' prismatic lift and on
    its elbow, which sits on the flexible upper arm: the export has the motor links and the
    ``<joint>_elastic`` joints of the drives' types, and MuJoCo loading it finds the model's
    sag and first mode. The springs are soft enough to matter: the first mode is 1.37 Hz with
    both (the elbow's spring), 5.98 Hz with the lift's alone, 6.56 Hz with neither (the links),
    and the lift's spring lowers P by about 1 mm, so a spring left out or misplaced fails."""
    from dataclasses import replace

    from flexarm_ros.description.spec import ElasticJoint

    base = _model("two_flexible_links", n=2)
    elastic = (ElasticJoint("lift", 3.0e4, 5.0), ElasticJoint("elbow", 150.0, 0.5))
    model = build_model(replace(base.config, elastic_joints=elastic))
    text = build_urdf(model, meshes="drop")
    joints = {j.get("name"): j for j in ET.fromstring(text).findall("joint")}
    for e, kind in zip(elastic, ("prismatic", "revolute")):
        spring = joints[f"{e.joint}_elastic"]
        assert spring.get("type") == kind
        assert spring.find("parent").get("link") == f"{e.joint}_motor"
        assert joints[e.joint].find("child").get("link") == f"{e.joint}_motor"
        assert float(spring.find("dynamics").get("damping")) == e.damping
    sag, sag_mj, f1, f1_mj = _sag_and_first_mode(model, text)
    assert np.linalg.norm(sag_mj - sag) <= 1e-6 * np.linalg.norm(sag), (sag, sag_mj)
    assert f1_mj == pytest.approx(f1, rel=1e-4)


def test_ur5_payload_sits_on_the_rfe_holding_its_centre():
    """The spec's 0.5 kg at the extension's free end joins ``extension_rfe3`` (the last rfe) in
    the export, not the flange-side ``extension``; the moving links weigh the model's mass."""
    model = _model("ur5_flexible")
    root = ET.fromstring(build_urdf(model, meshes="drop"))
    mass = {el.get("name"): float(el.find("inertial/mass").get("value"))
            for el in root.findall("link") if el.find("inertial") is not None}
    fl = next(f for f in model.flexible_links if f.name == "extension")
    rfe_mass = [fl.rfe_inertials[i][0] for i in range(4)]
    assert mass["extension_rfe3"] == pytest.approx(rfe_mass[3] + 0.5, rel=1e-12)
    assert mass["extension"] == pytest.approx(rfe_mass[0], rel=1e-12)
    moving = [m for name, m in mass.items() if name in model.frames and model.frames[name].body >= 0]
    assert sum(moving) == pytest.approx(model.total_mass, rel=1e-9)


def test_ur5_meshes_resolve_to_installed_files(tmp_path):
    """``package://`` meshes become file:// URIs of files that exist (``resolve``) or plain
    paths MuJoCo opens (``path``); ``drop`` leaves no mesh."""
    model = _model("ur5_flexible", n=2)
    for mode in ("resolve", "path", "drop"):
        root = ET.fromstring(build_urdf(model, meshes=mode))
        files = [m.get("filename") for m in root.iter("mesh")]
        if mode == "drop":
            assert files == []
            continue
        assert files and not any(f.startswith("package://") for f in files)
        for f in files:
            path = Path(f[len("file://"):] if mode == "resolve" else f)
            assert path.is_absolute() and path.is_file(), f
    path = tmp_path / "ur5.urdf"
    path.write_text(build_urdf(model, meshes="path"))
    m = mujoco.MjModel.from_xml_path(str(path))
    assert m.nmesh > 0 and m.body_mass.sum() == pytest.approx(model.total_mass, rel=1e-9)
