"""Joint (gearbox) elasticity, spec ``flexible_joints:``: a spring-damper between the motor,
which follows the command, and the link, free to lag it (one coordinate ``<joint>_elastic``).

Truth: the one-mass oscillator behind a stiff-held motor, omega = sqrt(c / J) with J the link's
inertia about the joint axis from its URDF inertial (parallel-axis theorem), for the free
vibration after a move; the static balance c delta = m g d cos(delta) of a horizontal link
solved by bracketing (scipy brentq); the work-energy theorem with a flexible link and an elastic
joint together (drive work = energy change + damper loss).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

from flexarm_ros.description.motion import paper_motion, parse_motion
from flexarm_ros.description.spec import ElasticJoint, load_manipulator, paper_config
from flexarm_ros.errors import ConfigError
from flexarm_ros.model import build_model, simulate
from flexarm_ros.model.dynamics import energy
from flexarm_ros.model.statics import static_equilibrium

M, D, IZZ = 2.0, 0.5, 0.1  # link mass (kg), centre of mass from the joint (m), inertia about it


def one_link(tmp_path: Path, axis: str, stiffness: float, damping: float = 0.0) -> Path:
    """A URDF of one link on one revolute joint, and its spec with the joint elastic."""
    (tmp_path / "arm.urdf").write_text(f"""<robot name="one">
  <link name="base"/>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="arm"/>
    <axis xyz="{axis}"/><limit lower="-3" upper="3" effort="100" velocity="5"/></joint>
  <link name="arm"><inertial><origin xyz="{D} 0 0"/><mass value="{M}"/>
    <inertia ixx="0.01" iyy="{IZZ}" izz="{IZZ}" ixy="0" ixz="0" iyz="0"/></inertial></link>
</robot>""")
    spec = tmp_path / "flexible.yaml"
    spec.write_text(f"""urdf: arm.urdf
end_point: {{frame: arm, offset: [1.0, 0, 0]}}
flexible_joints:
  shoulder: {{stiffness: {stiffness}, damping: {damping}}}
integrator: {{method: newmark, step: 0.001}}
""")
    return spec


def test_the_link_rings_at_sqrt_c_over_j_behind_the_motor(tmp_path):
    J = IZZ + M * D * D  # about the joint axis z
    c = J * (2 * math.pi * 4.0) ** 2  # a 4 Hz joint mode
    model = build_model(load_manipulator(one_link(tmp_path, "0 0 1", c)))
    assert "shoulder_elastic" in model.q_names
    motion = parse_motion({"duration": 0.3, "simulated_time": 3.3, "drives": {
        "shoulder": {"law": "cycloidal", "start": 0.0, "end": 20.0}}}, drives=model.drive_names)
    sim = simulate(model, motion)
    lag = sim.phi[:, list(sim.flex_names).index("shoulder_elastic")]
    after = sim.t > 0.35
    t, x = sim.t[after], lag[after]
    assert np.ptp(x) > 1e-4  # the move left the link ringing
    up = np.where((x[:-1] < 0) & (x[1:] >= 0))[0]
    crossings = t[up] - x[up] * (t[up + 1] - t[up]) / (x[up + 1] - x[up])
    period = np.mean(np.diff(crossings))
    assert 2 * math.pi / period == pytest.approx(math.sqrt(c / J), rel=1e-3)
    # the motor side followed the command exactly
    np.testing.assert_allclose(sim.theta[-1, 0], math.radians(20.0), atol=1e-12)


def test_a_horizontal_link_sags_by_the_static_balance_of_spring_and_weight(tmp_path):
    c = 500.0
    model = build_model(load_manipulator(one_link(tmp_path, "0 1 0", c)))
    phi = static_equilibrium(model, np.zeros(1))
    # about +y a positive rotation lowers the x axis: gravity turns the link by +delta with
    # c delta = m g d cos(delta)
    delta = brentq(lambda x: c * x - M * 9.81 * D * math.cos(x), 0.0, 1.0)
    assert phi[list(model.q_names[1:]).index("shoulder_elastic")] == pytest.approx(delta, rel=1e-9)


def test_drive_work_balances_energy_with_a_flexible_link_and_an_elastic_joint():
    cfg = replace(paper_config().with_integrator(method="newmark", step=0.001),
                  elastic_joints=(ElasticJoint("theta2", 2.0e5, 200.0),))
    model = build_model(cfg)
    sim = simulate(model, paper_motion())
    E = []
    for k in (0, len(sim.t) - 1):
        q, qd = np.zeros(model.nq), np.zeros(model.nq)
        q[model.drive_index], qd[model.drive_index] = sim.theta[k], sim.theta_d[k]
        q[model.flex_index], qd[model.flex_index] = sim.phi[k], sim.phi_d[k]
        E.append(energy(model, q, qd)["total"])
    work = np.trapezoid(np.sum(sim.moments * sim.theta_d, axis=1), sim.t)
    dissipated = np.trapezoid(np.sum(model.damping * sim.phi_d**2, axis=1), sim.t)
    i = list(sim.flex_names).index("theta2_elastic")
    assert np.max(np.abs(sim.phi[:, i])) > 1e-5  # the joint spring takes part
    assert work == pytest.approx(E[1] - E[0] + dissipated, abs=1e-5 * abs(work))
    assert model.rigid.nq == 6  # the rigid arm (the desired path) has no joint spring


def test_a_flexible_joint_that_is_not_a_drive_is_refused(tmp_path):
    spec = one_link(tmp_path, "0 0 1", 100.0)
    spec.write_text(spec.read_text().replace("  shoulder:", "  elbow:"))
    with pytest.raises(ConfigError, match="flexible_joints.elbow"):
        build_model(load_manipulator(spec))
