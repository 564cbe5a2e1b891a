"""Energy balance of the integrated equations of motion (5) with the drives held still."""

from __future__ import annotations

import numpy as np
import pytest

from flexarm_ros.description.spec import paper_config
from flexarm_ros.model.builder import build_model
from flexarm_ros.model.dynamics import energy
from flexarm_ros.model.simulate import simulate_drives, time_grid
from flexarm_ros.model.statics import static_equilibrium


def _free_vibration(damping: float, step: float = 0.002):
    cfg = paper_config().with_flexible(n=5, damping=damping).with_integrator(method="newmark",
                                                                             step=step)
    model = build_model(cfg)
    t = time_grid(5.0, step)
    theta = np.tile(np.radians([0.0, 45.0, 0.0, 0.0, 135.0, 0.0]), (len(t), 1))
    zeros = np.zeros_like(theta)
    phi_eq = static_equilibrium(model, theta[0])
    # disturbance: released from 20 % more than the gravity sag (a load of 1.2 g removed)
    phi0 = 1.2 * phi_eq
    sim = simulate_drives(model, t, theta, zeros, zeros, phi0=phi0)
    E = []
    for k in range(len(t)):
        q = np.zeros(model.nq)
        qd = np.zeros(model.nq)
        q[model.drive_index] = theta[k]
        q[model.flex_index], qd[model.flex_index] = sim.phi[k], sim.phi_d[k]
        E.append(energy(model, q, qd)["total"])
    q_eq = np.zeros(model.nq)
    q_eq[model.drive_index], q_eq[model.flex_index] = theta[0], phi_eq
    E_eq = energy(model, q_eq, np.zeros(model.nq))["total"]
    return np.array(E), E_eq


def test_undamped_free_vibration_conserves_energy():
    E, E_eq = _free_vibration(damping=0.0)
    disturbance = E[0] - E_eq  # the energy put in by the initial disturbance
    assert disturbance > 0
    drift = np.max(np.abs(E - E[0])) / disturbance
    assert drift <= 1e-3, drift


def test_damped_free_vibration_loses_energy_monotonically():
    E, E_eq = _free_vibration(damping=0.003)
    dE = np.diff(E)
    assert np.all(dE <= 1e-9 * (E[0] - E_eq)), dE.max()
    assert E[-1] - E_eq < 0.9 * (E[0] - E_eq)  # zeta_1 ~ 0.9 %: ~40 % of it gone in 5 s


def test_undamped_paper_motion_stays_bounded_at_a_step_sized_for_the_slow_modes():
    """No structural damping, h = 10 ms (ten times the kHz torsion periods): HHT-alpha keeps the
    unresolved modes bounded and the deflection stays near the static sag."""
    from flexarm_ros.description.motion import paper_motion
    from flexarm_ros.model import simulate

    cfg = paper_config().with_flexible(damping=0.0).with_integrator(method="hht", step=0.01)
    sim = simulate(build_model(cfg), paper_motion())
    defl = np.linalg.norm(sim.tip_deflection, axis=1)
    assert np.all(np.isfinite(sim.phi)) and defl.max() < 1.3 * defl[0]


def test_a_failing_integration_stops_with_a_clear_error():
    import pytest

    from flexarm_ros.description.motion import paper_motion
    from flexarm_ros.model import SimulationError, simulate

    cfg = paper_config().with_integrator(max_iterations=1, tolerance=1e-16)
    with pytest.raises(SimulationError, match=r"t = .* s .*did not converge.*integrator\.step"):
        simulate(build_model(cfg), paper_motion())


def test_drive_work_equals_energy_change_plus_damping_loss_during_the_paper_motion():
    """Work-energy theorem for the flexible arm in motion: the work of the drive moments M
    (inverse dynamics output) equals the change of total energy plus what the sde dampers
    dissipate: int M . theta' dt = Delta(T + V_g + V_e) + int phi'^T D phi' dt."""
    from flexarm_ros.description.motion import paper_motion
    from flexarm_ros.model import simulate

    cfg = paper_config().with_integrator(method="newmark", step=0.001)
    model = build_model(cfg)
    sim = simulate(model, paper_motion())
    E = []
    for k in (0, len(sim.t) - 1):
        q = np.zeros(model.nq)
        qd = np.zeros(model.nq)
        q[model.drive_index], qd[model.drive_index] = sim.theta[k], sim.theta_d[k]
        q[model.flex_index], qd[model.flex_index] = sim.phi[k], sim.phi_d[k]
        E.append(energy(model, q, qd)["total"])
    work = np.trapezoid(np.sum(sim.moments * sim.theta_d, axis=1), sim.t)
    dissipated = np.trapezoid(np.sum(model.damping * sim.phi_d**2, axis=1), sim.t)
    assert abs(work) > 10.0  # the motion does real work (lifting link 4 by theta2)
    # 1e-5 of the work (measured: 5e-8 J of 36.6 J); the damper loss (0.011 J) is 30x that
    assert work == pytest.approx(E[1] - E[0] + dissipated, abs=1e-5 * abs(work))
    assert dissipated > 3e-5 * abs(work)
