"""Energy balance of the integrated equations of motion (5) with the drives held still."""

from __future__ import annotations

import numpy as np

from flexarm_ros.config import paper_config
from flexarm_ros.model.dynamics import energy
from flexarm_ros.model.rfe import build_model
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
    from flexarm_ros.config import paper_motion
    from flexarm_ros.model import simulate

    cfg = paper_config().with_flexible(damping=0.0).with_integrator(method="hht", step=0.01)
    sim = simulate(build_model(cfg), paper_motion())
    defl = np.linalg.norm(sim.tip_deflection, axis=1)
    assert np.all(np.isfinite(sim.phi)) and defl.max() < 1.3 * defl[0]


def test_a_failing_integration_stops_with_a_clear_error():
    import pytest

    from flexarm_ros.config import paper_motion
    from flexarm_ros.model import SimulationError, simulate

    cfg = paper_config().with_integrator(max_iterations=1, tolerance=1e-16)
    with pytest.raises(SimulationError, match=r"t = .* s .*did not converge.*integrator\.step"):
        simulate(build_model(cfg), paper_motion())
