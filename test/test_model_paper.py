"""The paper's manipulator and motion: configuration, variants (fig. 5), discretisation (fig. 6)."""

from __future__ import annotations

import numpy as np
import pytest

from flexarm_ros.description.motion import paper_motion
from flexarm_ros.description.sections import Section, section_properties
from flexarm_ros.model import build_model, simulate
from flexarm_ros.model.dynamics import points


def test_link4_hangs_vertically_in_the_paper_configuration(paper_cfg):
    model = build_model(paper_cfg)
    q = np.zeros(model.nq)
    q[model.drive_index] = np.radians([0.0, 45.0, 0.0, 0.0, 135.0, 0.0])
    pts = points(model, q)
    down = pts["P"] - pts["tip"]
    assert np.allclose(down / np.linalg.norm(down), [0.0, 0.0, -1.0], atol=1e-12)
    # end of link 3: 3.5 m along a 45 deg line from the top of the 0.58 m column
    assert np.allclose(pts["tip"], [3.5 / np.sqrt(2), 0.0, 0.58 + 3.5 / np.sqrt(2)])


def test_masses_follow_the_sections(paper_cfg):
    """Section 2: column 14.8 kg; links 2, 3 steel boxes 0.06/0.0598 m (1.0 m, 2.5 m), link 4 a
    box 0.1/0.08 m (0.6 m); rho = 7801 kg/m^3 (the URDF's inertials and link 3's beam)."""
    model = build_model(paper_cfg.with_flexible(n=7))
    rho = 7801.0
    box = lambda a_e, a_i: a_e**2 - a_i**2
    expected = 14.8 + rho * (box(0.06, 0.0598) * (1.0 + 2.5) + box(0.1, 0.08) * 0.6)
    assert model.total_mass == pytest.approx(expected, rel=1e-12)


def _defl(sim):
    return sim.tip_deflection


def test_linear_and_nonlinear_agree_for_small_motions(paper_cfg):
    """A stiff link (E x 100) and a 2-degree turn: deflections are tiny, so are the differences."""
    from dataclasses import replace

    link3 = paper_cfg.links[0]
    b = link3.beam
    stiff = replace(link3, beam=replace(b, EI_y=100 * b.EI_y, EI_z=100 * b.EI_z, GJ=100 * b.GJ))
    cfg = replace(paper_cfg, links=(stiff,))
    motion = paper_motion(theta1_end_deg=2.0)
    nl = simulate(build_model(cfg), motion)
    li = simulate(build_model(cfg.with_flexible(variant="linear")), motion)
    scale = np.abs(nl.tip_deflection).max()
    assert np.abs(nl.tip_deflection - li.tip_deflection).max() <= 0.02 * scale


def test_linear_model_misses_the_centrifugal_deflection(paper_cfg):
    """The paper (fig. 5): the linear model neglects deflections caused by centrifugal forces.

    Turning the column at omega pushes the heavy end of the arm outwards, i.e. down-normal to the
    45-degree link 3: the nonlinear model sags further during the turn, the linear one does not.
    Their difference at mid-motion is compared with the quasi-static cantilever estimate
    F L^3 / 3EI for the normal component of the centrifugal force m omega^2 r on link 4.
    """
    motion = paper_motion()
    nl = simulate(build_model(paper_cfg), motion)
    li = simulate(build_model(paper_cfg.with_flexible(variant="linear")), motion)
    k = np.searchsorted(nl.t, 2.5)  # peak column rate
    extra = (nl.tip_deflection[k, 2] - nl.tip_deflection[0, 2]) - (
        li.tip_deflection[k, 2] - li.tip_deflection[0, 2])
    omega = nl.theta_d[k, 0]
    m4 = 7801.0 * (0.1**2 - 0.08**2) * 0.6  # link 4: steel box 0.1/0.08 m, 0.6 m
    r = np.hypot(*nl.P_rigid[k, :2])
    EI = 2.1e11 * section_properties(Section("box", 0.06, 0.0598)).I_y
    estimate = m4 * omega**2 * r * np.sin(np.pi / 4) * 2.5**3 / (3 * EI)
    assert extra < 0, extra  # more sag in the nonlinear model
    assert 0.3 * estimate < -extra < 3.0 * estimate, (extra, estimate)


def test_discretisation_n5_n7_n10_agree(paper_cfg):
    """Fig. 6: n = 5, 7 and 10 rfes give nearly the same deflection of the end of link 3."""
    motion = paper_motion()
    peaks = {}
    curves = {}
    for n in (5, 7, 10):
        sim = simulate(build_model(paper_cfg.with_flexible(n=n)), motion)
        curves[n] = sim.tip_deflection
        peaks[n] = np.linalg.norm(sim.tip_deflection, axis=1).max()
    spread = (max(peaks.values()) - min(peaks.values())) / peaks[10]
    print(f"peak tip deflection n=5,7,10: {peaks}, spread {spread:.2%}")
    assert spread < 0.02
    assert np.abs(curves[5] - curves[10]).max() < 0.05 * peaks[10]


@pytest.mark.parametrize("variant", ["nonlinear", "linear"])
def test_the_objectives_light_simulation_has_the_same_P(paper_cfg, variant):
    """``simulate_drives(..., only_P=True)`` (the planner's search: one forward kinematics per
    step) gives the P of the full simulation bit for bit, and for the nonlinear variant the P of
    the forward kinematics at the simulated (theta, phi) of every 50th step. With the drive
    moments (the points then recorded by the integrator from its drive-moment pass, issue 23)
    P, the rigid P and the tip deflection are those of the separate kinematics pass, bit for
    bit, with and without only_P."""
    from flexarm_ros.model.drives import drive_arrays
    from flexarm_ros.model.simulate import simulate_drives, time_grid

    model = build_model(paper_cfg.with_flexible(variant=variant))
    motion = paper_motion()
    t = time_grid(motion.duration, 0.01)
    arrays = drive_arrays(motion, t, model.drive_names)
    full = simulate_drives(model, t, *arrays, moments=False)
    light = simulate_drives(model, t, *arrays, moments=False, only_P=True)
    assert light.P_rigid is None and light.tip_deflection is None
    assert np.array_equal(light.P, full.P) and np.array_equal(light.phi, full.phi)
    moved = simulate_drives(model, t, *arrays)
    assert np.array_equal(moved.phi, full.phi) and np.array_equal(moved.P, full.P)
    assert np.array_equal(moved.P_rigid, full.P_rigid)
    assert np.array_equal(moved.tip_deflection, full.tip_deflection)
    assert np.array_equal(simulate_drives(model, t, *arrays, only_P=True).P, full.P)
    if variant == "nonlinear":
        for k in range(0, len(t), 50):
            q = np.zeros(model.nq)
            q[model.drive_index], q[model.flex_index] = full.theta[k], full.phi[k]
            assert np.allclose(points(model, q)["P"], light.P[k], rtol=0, atol=1e-12)
