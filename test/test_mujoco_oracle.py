"""Our inverse dynamics and mass matrix against MuJoCo, an independent rigid-body engine.

The MJCF is generated from ``describe(model)`` (what ``flexarm model --json`` prints), so this
also checks that the JSON is enough to rebuild the arm elsewhere.
"""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from flexarm_ros.description.motion import paper_motion
from flexarm_ros.model import build_model, describe, simulate
from flexarm_ros.model.dynamics import inverse_dynamics, mass_matrix


def _nums(values) -> str:
    return " ".join(f"{float(v):.17g}" for v in values)


def mjcf(model) -> tuple[str, list[str]]:
    data = describe(model)
    children: dict[str, list[dict]] = {}
    for b in data["bodies"]:
        children.setdefault(b["parent"], []).append(b)
    order: list[str] = []

    def body_xml(b: dict, indent: str) -> str:
        pos = _nums(b["joints"][0]["origin_in_parent"])
        I = np.array(b["inertia"])
        full = _nums([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])
        lines = [f'{indent}<body name="{b["name"]}" pos="{pos}">']
        for j in b["joints"]:
            order.append(j["coordinate"])
            axis = _nums(j["axis"])
            lines.append(f'{indent}  <joint name="{j["coordinate"]}" type="hinge" axis="{axis}"/>')
        com = _nums(b["com"])
        lines.append(f'{indent}  <inertial pos="{com}" mass="{float(b["mass"]):.17g}" fullinertia="{full}"/>')
        for c in children.get(b["name"], []):
            lines.append(body_xml(c, indent + "  "))
        lines.append(f"{indent}</body>")
        return "\n".join(lines)

    g = _nums(data["gravity"])
    xml = (f'<mujoco><compiler angle="radian" inertiafromgeom="false"/>'
           f'<option gravity="{g}"/><worldbody>\n'
           + "\n".join(body_xml(b, "  ") for b in children["base"])
           + "\n</worldbody></mujoco>")
    return xml, order


def mujoco_inverse(model, q, qd, qdd):
    xml, order = mjcf(model)
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    idx = [model.q_names.index(name) for name in order]  # MuJoCo dof k <-> our coordinate idx[k]
    d.qpos[:] = q[idx]
    d.qvel[:] = qd[idx]
    d.qacc[:] = qdd[idx]
    mujoco.mj_inverse(m, d)
    tau = np.zeros(model.nq)
    tau[idx] = d.qfrc_inverse
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M) if not hasattr(d, "qM") else mujoco.mj_fullM(m, M, d.qM)
    A = np.zeros((model.nq, model.nq))
    A[np.ix_(idx, idx)] = M
    return tau, A


@pytest.mark.parametrize("n", [0, 3])
def test_inverse_dynamics_and_mass_matrix_match_mujoco(n, paper_cfg):
    model = build_model(paper_cfg.with_flexible(n=n))
    rng = np.random.default_rng(n)
    for _ in range(5):
        q = rng.uniform(-1.0, 1.0, model.nq)
        qd = rng.uniform(-2.0, 2.0, model.nq)
        qdd = rng.uniform(-5.0, 5.0, model.nq)
        tau_ref, A_ref = mujoco_inverse(model, q, qd, qdd)
        tau = inverse_dynamics(model, q, qd, qdd)
        A = mass_matrix(model, q)
        assert np.allclose(A, A_ref, rtol=1e-9, atol=1e-9 * np.abs(A_ref).max())
        assert np.allclose(tau, tau_ref, rtol=1e-8, atol=1e-8 * np.abs(tau_ref).max())


def test_rigid_arm_drive_moments_match_mujoco_along_the_paper_motion(paper_cfg):
    model = build_model(paper_cfg.with_flexible(n=0))
    sim = simulate(model, paper_motion(), step=0.05)
    for k in range(0, len(sim.t), 10):
        q = np.zeros(model.nq)
        qd, qdd = q.copy(), q.copy()
        q[model.drive_index], qd[model.drive_index] = sim.theta[k], sim.theta_d[k]
        qdd[model.drive_index] = sim.theta_dd[k]
        tau_ref, _ = mujoco_inverse(model, q, qd, qdd)
        assert np.allclose(sim.moments[k], tau_ref[model.drive_index], rtol=1e-8, atol=1e-8)
