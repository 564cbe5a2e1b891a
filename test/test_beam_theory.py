"""The RFE link against Euler-Bernoulli beam theory: static deflection and natural frequencies."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from beam import beam_constants, clamped_link_model, horizontal_theta

from flexarm_ros.model.dynamics import mass_matrix, points
from flexarm_ros.model.statics import static_equilibrium


def tip_sag(model) -> float:
    theta = horizontal_theta()
    phi = static_equilibrium(model, theta)
    q = np.zeros(model.nq)
    q[model.drive_index] = theta
    q0 = q.copy()
    q[model.flex_index] = phi
    return float(points(model, q0)["tip"][2] - points(model, q)["tip"][2])


@pytest.mark.parametrize("load", ["self_weight", "tip_force"])
def test_static_tip_deflection_converges_to_euler_bernoulli(load):
    errors = []
    for n in (2, 5, 10, 20):
        if load == "self_weight":
            model = clamped_link_model(n)
            c = beam_constants(model)
            exact = c["rhoA"] * c["g"] * c["L"] ** 4 / (8 * c["EI"])  # q L^4 / 8 EI
        else:
            F = 1.0  # N, a point mass F/g at the tip; the link itself massless
            model = clamped_link_model(n, tip_mass=F / 9.81, link3_mass=1e-9)
            c = beam_constants(model)
            exact = F * c["L"] ** 3 / (3 * c["EI"])  # F L^3 / 3 EI
        errors.append(abs(tip_sag(model) - exact) / exact)
    assert all(b < a for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] <= 0.01, errors


def natural_frequencies(model) -> np.ndarray:
    """Undamped natural frequencies (rad/s) of the flexible coordinates about the straight,
    gravity-free cantilever: eigenvalues of (C, A_ff)."""
    q = np.zeros(model.nq)
    f = model.flex_index
    A = mass_matrix(model, q)[np.ix_(f, f)]
    w2 = scipy.linalg.eigh(np.diag(model.stiffness), A, eigvals_only=True)
    return np.sqrt(np.sort(w2))


def test_bending_frequencies_match_clamped_free_beam():
    model = clamped_link_model(20, coordinates=("phi2",), gravity=0.0)
    c = beam_constants(model)
    base = np.sqrt(c["EI"] / (c["rhoA"] * c["L"] ** 4))
    exact = np.array([1.8751, 4.6941]) ** 2 * base
    w = natural_frequencies(model)[:2]
    assert np.all(np.abs(w / exact - 1) <= 0.02), (w, exact)


def test_torsion_frequency_matches_clamped_free_shaft():
    model = clamped_link_model(20, coordinates=("phi1",), gravity=0.0)
    c = beam_constants(model)
    exact = c["pi"] / 2 / c["L"] * np.sqrt(c["GJ"] / c["rhoIp"])
    w = natural_frequencies(model)[0]
    assert abs(w / exact - 1) <= 0.02, (w, exact)


def test_free_vibration_period_matches_first_bending_mode():
    """Integrate a released cantilever (Newmark, no damping) and count the period."""
    from flexarm_ros.model.simulate import simulate_drives, time_grid

    model = clamped_link_model(20, coordinates=("phi2",), gravity=0.0)
    c = beam_constants(model)
    f1 = 1.8751**2 * np.sqrt(c["EI"] / (c["rhoA"] * c["L"] ** 4)) / (2 * np.pi)
    cfg = model.config.with_integrator(method="newmark", step=1.0 / f1 / 200)
    from flexarm_ros.model.builder import build_model

    model = build_model(cfg)
    t = time_grid(5.0 / f1, cfg.integrator.step)
    zeros = np.zeros((len(t), len(model.drive_names)))
    # initial shape: the static deflection shape of a tip load (close to mode 1)
    x = (np.arange(1, 21) - 0.5) / 20
    phi0 = 1e-3 * (1 - x)
    sim = simulate_drives(model, t, zeros, zeros, zeros, phi0=phi0)
    z = sim.tip_deflection[:, 2]
    up = np.where((z[:-1] < 0) & (z[1:] >= 0))[0]
    tz = t[up] - z[up] * (t[up + 1] - t[up]) / (z[up + 1] - z[up])
    period = np.mean(np.diff(tz))
    assert abs(1 / period / f1 - 1) <= 0.02, (1 / period, f1)
