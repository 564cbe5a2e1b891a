"""The shipped example robots (config/robots/*), each against independent truth:

* every link rigid (n = 0): mass matrix and inverse dynamics equal MuJoCo's, loading the robot's
  own URDF (its flexible links carry the rigid beams' inertials) and the published one;
* every flexible link, clamped and loaded at its tip, deflects as the discrete RFE chain must:
  F L^3 / (3 EI) (1 - 1 / (4 n^2)) exactly (sde i at x_i = (i - 1/2) L / n turns by
  F (L - x_i) / c with c = EI n / L; the tip moves by sum (L - x_i) phi_i);
* Kane, Ryan & Banerjee's spin-up beam: peak in-plane tip deflection about -0.57 m near 6.8 s;
* the two-flexible-link arm: drive work = change of energy + damper loss on a driven run.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flexarm_ros.description.motion import load_motion
from flexarm_ros.description.paths import default_config_dir
from flexarm_ros.description.spec import BeamLink, FlexibleLink, ManipulatorConfig, load_manipulator
from flexarm_ros.errors import ConfigError
from flexarm_ros.model import build_model, simulate
from flexarm_ros.model.dynamics import inverse_dynamics, mass_matrix, points
from flexarm_ros.model.publish import build_urdf
from flexarm_ros.model.statics import static_equilibrium

ROBOTS = Path(default_config_dir()) / "robots"
EXAMPLES = ["paper_arm", "spin_up_beam", "two_flexible_links", "ur5_flexible"]
OWN_URDF_HAS_THE_BEAMS = ["paper_arm", "spin_up_beam", "two_flexible_links"]  # not the UR5's


def _robot(name: str, **flexible) -> ManipulatorConfig:
    try:
        cfg = load_manipulator(ROBOTS / name / "flexible.yaml")
    except ConfigError as exc:
        if "not installed" in str(exc):  # ur5_flexible reads its URDF from example-robot-data
            pytest.skip(str(exc))
        raise
    return cfg.with_flexible(**flexible) if flexible else cfg


def _motion(model, name: str):
    path = ROBOTS / name / "motion.yaml" if name != "paper_arm" else None
    return load_motion(path, drives=model.drive_names, prismatic=model.prismatic_drives)


def _geometry_free(text: str) -> str:
    """The URDF without visual/collision elements (meshes a test machine may not have)."""
    root = ET.fromstring(text)
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for el in link.findall(tag):
                link.remove(el)
    return ET.tostring(root, encoding="unicode")


def mujoco_dynamics(text: str, model, q, qd, qdd) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's inverse dynamics and mass matrix for the URDF ``text``, in our q order."""
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_string(_geometry_free(text))
    d = mujoco.MjData(m)
    m.opt.gravity[:] = model.gravity
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT  # random states break limits
    idx = []
    for k in range(m.njnt):
        name = m.joint(k).name
        idx.append(model.q_names.index(name))
        d.qpos[m.jnt_qposadr[k]], d.qvel[m.jnt_dofadr[k]] = q[idx[-1]], qd[idx[-1]]
        d.qacc[m.jnt_dofadr[k]] = qdd[idx[-1]]
    mujoco.mj_inverse(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M) if not hasattr(d, "qM") else mujoco.mj_fullM(m, M, d.qM)
    tau = np.zeros(model.nq)
    A = np.zeros((model.nq, model.nq))
    dof = [idx[int(np.nonzero(m.jnt_dofadr == j)[0][0])] for j in range(m.nv)]
    tau[dof] = d.qfrc_inverse
    A[np.ix_(dof, dof)] = M
    return tau, A


@pytest.mark.parametrize("name", EXAMPLES)
@pytest.mark.parametrize("published", [False, True])
def test_rigid_robot_matches_mujoco_loading_its_urdf(name, published):
    """n = 0: the robot's own URDF (without the spec's payload, which the URDF does not have)
    and the published URDF (with it). The UR5's own URDF is compared without the spec at all
    (its forearm inertial is not a uniform beam's and it has no extension)."""
    cfg = _robot(name, n=0)
    if not published and name not in OWN_URDF_HAS_THE_BEAMS:
        cfg = replace(cfg, links=(), end_point=None, payload=None,
                      urdf=Path(cfg.urdf_source).read_text())
    model = build_model(cfg if published else cfg.with_payload(None))
    rng = np.random.default_rng(11)
    for text in (build_urdf(model) if published else model.config.urdf,):
        for _ in range(3):
            q, qd, qdd = (rng.uniform(-1, 1, model.nq) for _ in range(3))
            tau_ref, A_ref = mujoco_dynamics(text, model, q, qd, qdd)
            A, tau = mass_matrix(model, q), inverse_dynamics(model, q, qd, qdd)
            assert np.allclose(A, A_ref, rtol=1e-9, atol=1e-9 * np.abs(A_ref).max())
            assert np.allclose(tau, tau_ref, rtol=1e-9, atol=1e-9 * np.abs(tau_ref).max())


def _cantilever(beam: BeamLink, L: float, n: int, coordinates, load: np.ndarray):
    """The link ``beam`` clamped at its root, massless, with a point mass at its tip under the
    gravity ``load`` (N per kg: a 1 kg mass, so the tip force is ``load``)."""
    from beam import cantilever_urdf

    b = beam.beam
    light = replace(b, rhoA=1e-12, rhoI_y=0.0, rhoI_z=0.0, rhoI_p=0.0)
    cfg = ManipulatorConfig(
        urdf=cantilever_urdf(L, 1.0), links=(BeamLink("beam", light, end="tip_joint"),),
        flexible=FlexibleLink(n=n, variant="linear", coordinates=tuple(coordinates), damping=0.0),
        gravity=tuple(load), urdf_source="cantilever")
    return build_model(cfg)


@pytest.mark.parametrize("name", EXAMPLES)
def test_each_flexible_link_deflects_as_the_discrete_beam(name):
    model = build_model(_robot(name))
    F = 1e-3  # N: deflections ~1e-8 L, so the geometric nonlinearity is far below 1e-9
    for fl, spec in zip(model.flexible_links, model.config.links):
        settings = model.config.link_settings(spec)
        for coordinate, EI, direction in (("phi2", spec.beam.EI_y, np.array([0.0, 0.0, -1.0])),
                                          ("phi3", spec.beam.EI_z, np.array([0.0, -1.0, 0.0]))):
            if coordinate not in settings.coordinates:
                continue
            cant = _cantilever(spec, fl.length, fl.n, settings.coordinates, F * direction)
            phi = static_equilibrium(cant, np.zeros(1))
            q = np.zeros(cant.nq)
            q0 = q.copy()
            q[cant.flex_index] = phi
            deflection = np.linalg.norm(points(cant, q)["tip"] - points(cant, q0)["tip"])
            exact = F * fl.length**3 / (3 * EI) * (1 - 1 / (4 * fl.n**2))
            assert deflection == pytest.approx(exact, rel=1e-9), (fl.name, coordinate)


def test_spin_up_beam_reproduces_kane_ryan_banerjee():
    """Kane, Ryan & Banerjee (1987), fig. 5: the nonlinear model's in-plane tip deflection of the
    10 m beam during the spin-up to 6 rad/s reaches about -0.57 m near t = 6.8 s; step- and
    n-converged (n = 10 and 20, h = 10 ms and 5 ms agree to 1 %)."""
    peaks = {}
    for n, step in ((10, 0.01), (10, 0.005), (20, 0.01)):
        cfg = _robot("spin_up_beam", n=n).with_integrator(step=step)
        model = build_model(cfg)
        sim = simulate(model, _motion(model, "spin_up_beam"), t_end=15.0)
        y = sim.tip_deflection[:, 1]
        k = int(np.argmin(y))
        peaks[(n, step)] = (y[k], sim.t[k])
        assert sim.theta_d[-1, 0] == pytest.approx(6.0, rel=1e-9)  # the hub reached 6 rad/s
    values = np.array([v for v, _ in peaks.values()])
    assert np.ptp(values) <= 0.01 * abs(values.mean()), peaks
    for value, t in peaks.values():
        assert value == pytest.approx(-0.57, rel=0.03) and t == pytest.approx(6.8, abs=0.15), peaks


def test_two_flexible_links_drive_work_equals_energy_change_plus_damping_loss():
    """A driven run of the two-flexible-link arm (prismatic lift included): the work of the
    drive forces and moments, integral of M . theta', equals the change of kinetic, gravity and
    elastic energy plus the energy the sde dampers took (Newmark: no numerical damping)."""
    from flexarm_ros.model.dynamics import energy

    cfg = _robot("two_flexible_links").with_integrator(method="newmark", step=0.0005)
    model = build_model(cfg)
    sim = simulate(model, _motion(model, "two_flexible_links"), t_end=3.0)

    def total(k: int) -> float:
        q, qd = np.zeros(model.nq), np.zeros(model.nq)
        q[model.drive_index], qd[model.drive_index] = sim.theta[k], sim.theta_d[k]
        q[model.flex_index], qd[model.flex_index] = sim.phi[k], sim.phi_d[k]
        return energy(model, q, qd)["total"]

    work = np.trapezoid(np.sum(sim.moments * sim.theta_d, axis=1), sim.t)
    dissipated = np.trapezoid(np.sum(model.damping * sim.phi_d**2, axis=1), sim.t)
    change = total(len(sim.t) - 1) - total(0)
    assert abs(work) > 10.0  # the run does real work (J)
    assert work == pytest.approx(change + dissipated, rel=2e-3), (work, change, dissipated)


def test_payload_per_motion_adds_its_weight_to_the_lift():
    """A motion file's payload (2 kg at the tool) replaces the spec's (1 kg): holding still, the
    vertical prismatic lift carries exactly the extra 1 kg times g (static equilibrium of the
    flexible links included); the yaw joint, about the vertical, feels nothing."""
    from flexarm_ros.description.motion import parse_motion
    from flexarm_ros.description.spec import Payload

    model = build_model(_robot("two_flexible_links"))
    still = {"duration": 1.0, "drives": {"lift": 0.1, "yaw": 30.0, "shoulder": 20.0, "elbow": -40.0}}
    kw = {"drives": model.drive_names, "prismatic": model.prismatic_drives}
    base = simulate(model, parse_motion(still, **kw))
    heavy = simulate(model, parse_motion({**still, "payload": {"frame": "tool", "mass": 2.0,
                                                               "com": [0.0, 0.0, 0.05]}}, **kw))
    assert parse_motion({**still, "payload": {"frame": "tool", "mass": 2.0}}, **kw).payload == \
        Payload("tool", 2.0)
    lift, yaw = model.drive_names.index("lift"), model.drive_names.index("yaw")
    assert heavy.moments[-1, lift] - base.moments[-1, lift] == pytest.approx(9.81, rel=1e-9)
    assert abs(heavy.moments[-1, yaw] - base.moments[-1, yaw]) < 1e-9


@pytest.mark.parametrize("name", EXAMPLES)
def test_published_urdf_puts_P_where_the_model_does(name, tmp_path):
    """The published URDF of each example (flexible joints included) read by yourdfpy and by
    MuJoCo: P of the model at two deformed poses (P is a point in a frame: its frame's pose in
    the readers, plus the offset)."""
    mujoco = pytest.importorskip("mujoco")
    yourdfpy = pytest.importorskip("yourdfpy")
    model = build_model(_robot(name))
    text = _geometry_free(build_urdf(model))
    path = tmp_path / "robot.urdf"
    path.write_text(text)
    reader = yourdfpy.URDF.load(str(path), load_meshes=False, build_collision_scene_graph=False)
    m = mujoco.MjModel.from_xml_string(text)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(4)
    for _ in range(2):
        q = rng.uniform(-0.5, 0.5, model.nq)
        q[model.flex_index] *= 0.05
        P = points(model, q)["P"]
        # the frame holding P in the model: the kernel body's URDF link, then the offset in it
        link = next(n for n, f in model.frames.items() if f.body == model.p_body and not f.fixed
                    and np.allclose(f.rotation, np.eye(3)) and not np.any(f.offset))
        reader.update_cfg({n: float(v) for n, v in zip(model.q_names, q)})
        T = reader.get_transform(link, reader.base_link)
        assert np.allclose(T[:3, :3] @ model.p_offset + T[:3, 3], P, atol=1e-9), name
        for k in range(m.njnt):
            d.qpos[m.jnt_qposadr[k]] = q[model.q_names.index(m.joint(k).name)]
        mujoco.mj_kinematics(m, d)
        b = m.body(link).id
        assert np.allclose(d.xmat[b].reshape(3, 3) @ model.p_offset + d.xpos[b], P, atol=1e-9), name
