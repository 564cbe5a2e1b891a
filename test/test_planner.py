"""The compensation problem (eqs. 7-9), its trajectory, and the input-shaping baseline."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexarm_ros.description.motion import paper_motion, parse_motion
from flexarm_ros.description.spec import paper_config
from flexarm_ros.errors import ConfigError
from flexarm_ros.model import build_model
from flexarm_ros.model.simulate import simulate_drives
from flexarm_ros.planner import PAPER, Limits, PlanSettings, plan
from flexarm_ros.planner.problem import Problem
from flexarm_ros.planner.shaping import shape, shaper
from flexarm_ros.planner.splines import spline_basis
from flexarm_ros.trajectory import sample, validate


@pytest.fixture(scope="module")
def cheap():
    model = build_model(paper_config().with_flexible(n=2).with_integrator(step=0.01))
    motion = parse_motion({"duration": 2.0, "drives": {
        "theta1": {"law": "cycloidal", "start": 0, "end": 40},
        "theta2": {"law": "cycloidal", "start": 45, "end": 48},
        "theta4y": {"start": 135}}})
    return model, motion


def test_nelder_mead_reduces_the_paper_objective_and_the_result_reproduces(cheap):
    model, motion = cheap
    settings = replace(PAPER, knots=3, max_evaluations=150)
    result = plan(model, motion, settings)
    # an unchanged trajectory keeps F_before; the optimum must be far below it
    assert result.objective_after < 0.3 * result.objective_before
    # re-simulate from scratch: a fresh problem, the decisive values, a fresh simulation
    problem = Problem(model, motion, settings)
    x = np.concatenate([result.decisive_values[d] for d in result.settings.drives])
    e = problem.errors(simulate_drives(model, problem.t, *problem.drives(x)))
    assert float(e @ e) == pytest.approx(result.search_objective, rel=1e-9)
    # the published trajectory (the natural spline blended to rest), executed again at a quarter
    # of the step the result reports, gives the reported F within 1 %
    fine = Problem(model, motion, replace(settings, step=result.metrics_after["step_s"] / 4))
    pos, vel, acc, _ = sample(result.trajectory, fine.t)
    e2 = fine.errors(simulate_drives(model, fine.t, pos, vel, acc))
    assert float(e2 @ e2) == pytest.approx(result.objective_after, rel=0.01)
    # blending to rest costs a little of what the paper's spline reached, not all of it
    assert result.optimised_metrics["F_paper_m2"] < result.metrics_after["F_paper_m2"]
    assert result.metrics_after["F_paper_m2"] < 0.5 * result.metrics_before["F_paper_m2"]


@pytest.mark.parametrize("boundary, blend", [("rest", 0.0), ("natural", 0.3)])
def test_correction_splines_start_and_stop_at_rest_and_interpolate_the_knots(boundary, blend):
    """The basis interpolates its values at the knots (away from a blend), its rate and
    acceleration are the derivatives of its value (no jump anywhere: compared with finite
    differences of the value) and both vanish at the ends, so the drive neither jumps in
    velocity nor in acceleration when it starts or stops."""
    nodes = np.array([0.0, 1.0, 2.5, 3.0, 4.0])
    t = np.linspace(-0.5, 4.5, 50_001)
    B = spline_basis(nodes, t, boundary, blend)
    values = np.array([0.0, 0.3, -0.2, 0.5, 0.1])
    c, cd, cdd = (B[d] @ values for d in range(3))
    inner = np.searchsorted(t, nodes[1:-1])
    assert c[inner] == pytest.approx(values[1:-1], abs=1e-9)
    assert c[-1] == pytest.approx(values[-1]) and c[0] == pytest.approx(values[0])
    dt = t[1] - t[0]
    assert np.abs(np.gradient(c, dt) - cd)[1:-1].max() < 1e-4
    assert np.abs(np.gradient(cd, dt) - cdd)[1:-1].max() < 1e-3 * np.abs(cdd).max()
    ends = np.searchsorted(t, [nodes[0], nodes[-1]])
    assert np.abs(cd[ends]).max() < 1e-9 and np.abs(cdd[ends]).max() < 1e-9


def test_the_papers_natural_spline_is_scipys():
    """The natural cubic spline of the paper's correction (written out to spare the planner the
    import of scipy.interpolate) is scipy's ``CubicSpline(bc_type="natural")``: value, rate and
    acceleration, inside and outside the nodes, for 2 to 9 uneven nodes and several columns."""
    from scipy.interpolate import CubicSpline

    from flexarm_ros.planner.splines import NaturalCubicSpline

    rng = np.random.default_rng(7)
    for n in (2, 3, 6, 9):
        x = np.sort(rng.uniform(0.0, 5.0, n))
        y = rng.normal(size=(n, 4))
        t = np.linspace(x[0] - 1.0, x[-1] + 1.0, 401)
        ours, theirs = NaturalCubicSpline(x, y), CubicSpline(x, y, bc_type="natural")
        for d in range(3):
            assert np.abs(ours(t, d) - theirs(t, d)).max() < 1e-9 * (1 + np.abs(theirs(t, d)).max())
            assert ours(x[1], d) == pytest.approx(theirs(x[1], d), abs=1e-9)


def test_window_weights_sum_to_the_window_lengths(cheap):
    """Trapezoid rule: the motion window's weights sum to t_k, the residual window's to its
    length (both / t_k), with an approach before the motion."""
    model, motion = cheap
    problem = Problem(model, motion, PlanSettings(knots=3, residual_time=0.5, approach_time=1.0))
    assert problem.motion_weights.sum() * problem.tk == pytest.approx(motion.duration, rel=1e-12)
    assert problem.residual_weights.sum() * problem.tk == pytest.approx(0.5, rel=1e-12)
    # F of a constant radial error e is e^2 exactly
    assert problem.motion_weights.sum() == pytest.approx(1.0, rel=1e-12)
    assert problem.approach_weights.sum() * problem.tk == pytest.approx(1.0, rel=1e-12)


def test_the_objective_sees_what_the_arm_does_in_the_approach(cheap):
    """Issue 20: F also integrates, over the approach [0, ta], the squared distance of P from
    the segment between where the arm rests (sagging, at the nominal start) and the path's
    start, by the trapezoid rule: summed here by hand from the simulation (point-to-segment
    distance, motion window, residual window). No correction travels along the segment (it
    stays at rest: distance 0); a correction that swings the arm sideways in the approach and
    is back before the motion raises F by what that swing costs. The Jacobian's approach rows
    match central differences of whole simulations."""
    model, motion = cheap
    settings = PlanSettings(knots=6, residual_time=0.5, approach_time=1.0)
    problem = Problem(model, motion, settings)
    x = np.zeros(problem.size)
    x[0] = np.radians(3.0)  # theta1's first knot: inside the approach
    t, tz = problem.t, lambda d2, m: np.sum(0.5 * (d2[m][1:] + d2[m][:-1]) * np.diff(t[m]))
    start = problem.simulate(np.zeros(problem.size)).P[0]  # at rest, sagging
    end = problem.P_path[np.searchsorted(t, problem.ta - 1e-9)]
    for values in (np.zeros(problem.size), x):
        sim = problem.simulate(values)
        m = (t >= problem.ta - 1e-9) & (t <= problem.t_end + 1e-9)
        F = tz(np.sum((sim.P - problem.P_path) ** 2, axis=1), m)
        rest = problem.rest_state(sim.theta[-1])[0]
        F += settings.residual_weight * tz(np.sum((sim.P - rest) ** 2, axis=1),
                                           t >= problem.t_end - 1e-9)
        u = end - start
        s = np.clip((sim.P - start) @ u / (u @ u), 0, 1)
        F += tz(np.sum((sim.P - start - s[:, None] * u) ** 2, axis=1), t <= problem.ta + 1e-9)
        assert float(np.sum(problem.errors(sim) ** 2)) == pytest.approx(F / problem.tk, rel=1e-9)
    assert problem.metrics(problem.simulate(x, moments=True))["approach_max_aside_m"] > 0.01  # > 1 cm aside
    assert problem.objective(x) > 2 * problem.objective(np.zeros(problem.size))
    model2 = build_model(model.config.with_integrator(step=0.02))
    problem = Problem(model2, motion, settings)
    x = x + np.radians(0.5) * np.cos(np.arange(problem.size))
    rows = slice(-3 * int(problem.approach_mask.sum()), None)
    J = problem.jacobian(x, every=1)[rows]
    h = 1e-6
    J_fd = np.column_stack([(problem.residuals(x + h * e) - problem.residuals(x - h * e))[rows]
                            / (2 * h) for e in np.eye(problem.size)])
    assert np.linalg.norm(J - J_fd) < 1e-6 * np.linalg.norm(J_fd)


def test_a_plan_is_never_reported_worse_than_its_start(cheap):
    """From a start far worse than no correction (3 deg on every decisive value) and a budget
    too small to recover, the search returns the best point it saw (no correction), and the
    plan publishes it: never worse than the nominal trajectory."""
    model, motion = cheap
    settings = PlanSettings(knots=3, residual_time=0.5, approach_time=1.0, max_evaluations=3)
    result = plan(model, motion, settings,
                  initial=lambda problem: np.full(problem.size, np.radians(3.0)))
    assert result.objective_after <= result.objective_before
    assert all(np.all(v == 0.0) for v in result.decisive_values.values())


def test_problem_counts_evaluations_from_many_threads(cheap):
    """The finite-difference Jacobian evaluates the problem from several threads: the count and
    the history stay exact (one entry per evaluation, in order, best value non-increasing)."""
    from concurrent.futures import ThreadPoolExecutor

    model, motion = cheap
    problem = Problem(model, motion, replace(PAPER, knots=3))
    xs = [np.radians([0.1 * k, 0.0, -0.05 * k]) for k in range(48)]
    with ThreadPoolExecutor(4) as pool:
        list(pool.map(problem.residuals, xs))
    assert problem.evaluations == len(xs)
    assert [h[0] for h in problem.history] == list(range(1, len(xs) + 1))
    assert np.all(np.diff([h[1] for h in problem.history]) <= 0)


def test_least_squares_full_formulation_starts_and_ends_at_rest_within_limits(cheap):
    model, motion = cheap
    limits = Limits.uniform(velocity=0.8, acceleration=1.2)
    settings = PlanSettings(knots=4, residual_time=0.5, limits=limits, max_evaluations=400)
    result = plan(model, motion, settings)
    assert result.objective_after < 0.1 * result.objective_before
    assert result.metrics_after["rms_3d_error_m"] < 0.3 * result.metrics_before["rms_3d_error_m"]
    traj = result.trajectory
    validate(traj, limits)
    assert np.all(np.diff(traj.t) > 0) and traj.t[0] == 0.0
    assert np.allclose(traj.velocities[[0, -1]], 0.0, atol=1e-12)
    assert np.allclose(traj.accelerations[[0, -1]], 0.0, atol=1e-12)
    assert traj.t[-1] == pytest.approx(motion.duration)
    assert np.all(np.isfinite(traj.efforts)) and np.abs(traj.efforts[:, 1]).max() > 100


def test_radial_reference_is_the_nominal_path_not_the_corrected_arm(cheap):
    """Eq. 7's r_P^0 is taken at the nominal angles: lifting the arm away does not 'help'."""
    model, motion = cheap
    problem = Problem(model, motion, replace(PAPER, knots=3))
    f0 = problem.errors(problem.simulate(np.zeros(3)))
    far = problem.errors(problem.simulate(np.radians([-15.0, -15.0, -15.0])))
    assert far @ far > f0 @ f0


@pytest.mark.parametrize("kind", ["zv", "zvd"])
def test_input_shaper_cancels_the_residual_vibration_of_its_mode(kind):
    omega, zeta = 2 * np.pi * 1.3, 0.02
    times, amps = shaper(kind, omega, zeta)
    assert amps.sum() == pytest.approx(1.0)
    t = np.linspace(0.0, 6.0, 6001)
    ramp = np.clip(t / 0.05, 0.0, 1.0)[:, None]  # a fast step of the command
    shaped = shape(t, ramp, times, amps)[:, 0]

    def residual(u: np.ndarray) -> float:
        rhs = lambda s, y: [y[1], omega**2 * (np.interp(s, t, u) - y[0]) - 2 * zeta * omega * y[1]]
        y = solve_ivp(rhs, (0, t[-1]), [0.0, 0.0], t_eval=t, max_step=1e-3, rtol=1e-9,
                      atol=1e-12).y[0]
        return np.abs(y[t > times[-1] + 0.1] - 1.0).max()

    assert residual(shaped) < 0.02 * residual(ramp[:, 0])


@pytest.mark.parametrize("change, field", [
    ({"knots": 1}, "plan.knots"), ({"drives": ("theta2", "theta2")}, "plan.drives"),
    ({"method": "annealing"}, "plan.method"), ({"residual_time": -1.0}, "plan.residual_time"),
])
def test_bad_plan_settings_name_the_field(change, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        replace(PAPER, **change)


def test_a_drive_the_robot_lacks_is_refused_naming_its_drives():
    """Drives are URDF joint names: which exist is known once the robot is (at plan time)."""
    model = build_model(paper_config().with_flexible(n=1))
    with pytest.raises(ConfigError, match=r"plan\.drives: \['theta7'\].*theta4z"):
        plan(model, paper_motion(90), replace(PAPER, drives=("theta7",)))


def test_cli_plan_writes_results_and_figures(tmp_path, capsys):
    from flexarm_ros.cli import main

    motion = tmp_path / "m.yaml"
    motion.write_text("duration: 1.5\ndrives: {theta1: {end: 20}, theta2: {start: 45, end: 46},"
                      " theta4y: 135}\n")
    out = tmp_path / "plan"
    assert main(["plan", "--preset", "paper", "--n", "1", "--motion", str(motion), "--knots", "2",
                 "--step", "0.01",
                 "--max-evaluations", "40", "--out", str(out)]) == 0
    data = json.loads((out / "result.json").read_text())
    assert data["objective_after"] < data["objective_before"]
    assert {"zv", "zvd"} == set(data["input_shaping"])
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "t_s" and "theta2_effort_Nm" in header
    for name in ("fig8_trajectory_P", "fig9_velocity_theta2", "fig10_corrections",
                 "fig11_deflection"):
        assert (out / f"{name}.png").stat().st_size > 10_000


def test_approach_starts_the_trajectory_where_the_arm_rests(cheap):
    """With an approach the corrected trajectory begins at the nominal start pose, at rest, and
    still pre-compensates the sag by the time the motion starts."""
    model, motion = cheap
    settings = PlanSettings(knots=5, residual_time=0.5, approach_time=1.0, max_evaluations=400)
    result = plan(model, motion, settings)
    traj, nominal = result.trajectory, result.nominal_trajectory
    assert np.allclose(traj.positions[0], nominal.positions[0], atol=1e-12)
    assert np.allclose(traj.velocities[[0, -1]], 0.0, atol=1e-12)
    assert traj.duration == pytest.approx(motion.duration + 1.0)
    assert result.metrics_after["rms_3d_error_m"] < 0.3 * result.metrics_before["rms_3d_error_m"]
    with pytest.raises(ConfigError, match="approach_time"):
        replace(PAPER, approach_time=1.0)  # the paper's natural spline has no approach


@pytest.mark.parametrize("settings", [
    replace(PAPER, knots=3),  # natural spline, pinned start, radial objective
    PlanSettings(knots=3, residual_time=0.5, limits=Limits.uniform(0.3, 0.4)),  # free start,
    PlanSettings(knots=3, residual_time=0.5, approach_time=0.5),  # 3D error, residual window
], ids=["paper", "free-start-limits", "approach"])
@pytest.mark.parametrize("threads, chunk", [(1, 128), (2, 8)], ids=["1-thread", "2-threads"])
def test_sensitivity_jacobian_matches_central_differences_of_whole_simulations(
        cheap, settings, threads, chunk, monkeypatch):
    """The forward sensitivities through the HHT step give the Jacobian of the residuals that
    central differences of complete simulations give (independent: no sensitivity code), in
    one thread and in two (the steps' matrices computed ahead, in ranges of 8 steps)."""
    from flexarm_ros.model import sensitivities

    monkeypatch.setattr(sensitivities, "pass_threads", lambda: threads)
    monkeypatch.setattr(sensitivities, "CHUNK_STEPS", chunk)
    model, motion = cheap
    model = build_model(model.config.with_integrator(step=0.02))
    problem = Problem(model, motion, settings)
    from flexarm_ros.planner.search import initial_guess

    x = initial_guess(problem) + np.radians(0.5) * np.cos(np.arange(problem.size))
    J = problem.jacobian(x, every=1)
    h = 1e-6
    J_fd = np.column_stack([(problem.residuals(x + h * e) - problem.residuals(x - h * e)) / (2 * h)
                            for e in np.eye(problem.size)])
    assert np.abs(J).max() > 0
    assert np.linalg.norm(J - J_fd) < 1e-6 * np.linalg.norm(J_fd)
    # linearised every 4th step and interpolated (what the search uses): close, not exact
    J_every = problem.jacobian(x, every=4)
    assert 1e-9 * np.linalg.norm(J_fd) < np.linalg.norm(J_every - J_fd) < 1e-3 * np.linalg.norm(J_fd)
    # the tangent the integrator's Newton iteration uses is not enough for an exact Jacobian
    J_tangent = problem.jacobian(x, exact=False, every=1)
    assert np.linalg.norm(J_tangent - J_fd) > 10 * np.linalg.norm(J - J_fd)


def test_payload_at_P_adds_its_weight_to_the_drive_moments():
    """A point mass dm at P (merged into P's body) needs, by virtual work, dm g dP_z/dtheta more
    moment on every drive to hold the arm still (P_z: the height of P from the kinematics)."""
    from flexarm_ros.model.dynamics import gravity_forces, points
    from flexarm_ros.planner.robust import with_payload

    model = build_model(paper_config().with_flexible(n=2))
    heavy = with_payload(model, 0.2)
    dm = 0.2 * model.kernel.mass[model.p_body]
    assert heavy.total_mass == pytest.approx(model.total_mass + dm)
    q = np.zeros(model.nq)
    q[model.drive_index] = np.radians([30.0, 40.0, -10.0, 0.0, 120.0, 0.0])
    extra = gravity_forces(heavy, q) - gravity_forces(model, q)
    for i in model.drive_index[:3]:
        e = np.zeros(model.nq)
        e[i] = 1e-6
        dPz = (points(model, q + e)["P"][2] - points(model, q - e)["P"][2]) / 2e-6
        assert extra[i] == pytest.approx(dm * 9.81 * dPz, rel=1e-6, abs=1e-6)
    with pytest.raises(ValueError, match="payload"):
        with_payload(model, -1.5)


def test_robust_objective_is_the_p_norm_of_the_vibrations_and_its_jacobian_exact(cheap):
    """The robust mode's stacked residuals have the squared norm |r_0|^2 + w ((1/N) sum E_i^p)^(1/p)
    (E_i: the other models' residual-window energies, from their own problems), and its exact
    Jacobian (including the change of the p-norm's weights) matches central differences."""
    from flexarm_ros.planner.ensemble import Ensemble
    from flexarm_ros.planner.robust import Variation, vary
    from flexarm_ros.planner.search import initial_guess

    model, motion = cheap
    model = build_model(model.config.with_integrator(step=0.02))
    settings = PlanSettings(knots=3, residual_time=1.0, residual_weight=100.0, tangent_interval=0.0)
    others = [vary(model, v) for v in (Variation("heavy", payload=0.3),
                                              Variation("soft", stiffness=0.8))]
    problems = [Problem(m, motion, settings) for m in [model] + others]
    x = initial_guess(problems[0]) + np.radians(0.5) * np.cos(np.arange(problems[0].size))
    for power, weight in ((1.0, 1.0), (4.0, 30.0)):
        ensemble = Ensemble(problems, workers=1, power=power, weight=weight)
        r = ensemble.residual_vector(ensemble.simulate(x))
        r0 = problems[0].residual_vector(problems[0].simulate(x))
        E = np.array([np.sum(p.residual_vector(p.simulate(x))[p.vibration_rows] ** 2)
                      for p in problems[1:]])
        assert r @ r == pytest.approx(r0 @ r0 + weight * np.mean(E**power) ** (1 / power),
                                      rel=1e-12)
        J = ensemble.jacobian(x, ensemble.simulate(x))
        fd = np.column_stack([(ensemble.residual_vector(ensemble.simulate(x + 1e-6 * e))
                               - ensemble.residual_vector(ensemble.simulate(x - 1e-6 * e))) / 2e-6
                              for e in np.eye(x.size)])
        assert np.linalg.norm(J - fd) < 1e-5 * np.linalg.norm(fd)


def test_robust_set_members_are_the_models_they_claim():
    """Every member of the robust set is the nominal arm with only its named change: a payload
    fraction f adds f x (link 4's mass) to the arm (the fractions spread evenly over +-20 %); an
    EI factor k scales the bending sdes' stiffness and damping by k (torsion: GJ unchanged) and
    moves the first mode by sqrt(k) (Euler-Bernoulli: omega ~ sqrt(EI)); a damping factor
    scales the damping alone; the issue's damping range x0.5-2 is covered."""
    from flexarm_ros.planner.robust import ROBUST_SET, vary
    from flexarm_ros.planner.shaping import first_mode

    cfg = paper_config()
    nominal = build_model(cfg)
    theta = np.radians([0.0, 45.0, 0.0, 0.0, 135.0, 0.0])
    omega0 = first_mode(nominal, theta)[0]
    link4 = nominal.kernel.mass[nominal.p_body]
    bending = np.array(["phi1" not in nm for nm in nominal.flex_names])  # phi1: torsion
    for v in ROBUST_SET:
        m = vary(nominal, v)
        assert m.total_mass == pytest.approx(nominal.total_mass + v.payload * link4, rel=1e-12)
        k = np.where(bending, v.stiffness, 1.0)
        np.testing.assert_allclose(m.stiffness, k * nominal.stiffness, rtol=1e-12)
        np.testing.assert_allclose(m.damping, v.damping * k * nominal.damping, rtol=1e-12)
        if v.payload == 0:
            assert first_mode(m, theta)[0] / omega0 == pytest.approx(np.sqrt(v.stiffness),
                                                                     rel=5e-3)
    payloads = sorted(v.payload for v in ROBUST_SET if v.payload)
    np.testing.assert_allclose(payloads, [i / 15 for i in (-3, -2, -1, 1, 2, 3)], rtol=1e-12)
    assert {v.damping for v in ROBUST_SET} >= {0.5, 2.0}


def test_robust_plan_lowers_the_residual_vibration_on_the_other_models(cheap):
    """The robust mode adds the other models' residual vibration to the objective: executed on
    them, its trajectory leaves less vibration than the nominal plan's (which knew one model),
    while on the nominal model it cannot beat the nominal plan's objective."""
    from flexarm_ros.planner.problem import step_converged
    from flexarm_ros.planner.robust import Variation, vary

    model, motion = cheap
    settings = PlanSettings(knots=3, residual_time=1.0, residual_weight=100.0, max_evaluations=200)
    others = tuple(vary(model, v) for v in (Variation("heavy", payload=0.3),
                                                   Variation("soft", stiffness=0.8)))
    nominal = plan(model, motion, settings)
    robust = plan(model, motion, settings, robust=others)

    def vibration(traj) -> float:
        return sum(step_converged(m, motion, settings, traj)[0]["peak_residual_P_vibration_m"]
                   for m in others)

    assert vibration(robust.trajectory) < 0.7 * vibration(nominal.trajectory)
    assert robust.objective_after >= nominal.objective_after * 0.999


def test_a_motion_payload_is_planned_with_as_the_simulator_runs_it(cheap):
    """A payload given with the motion is what the planner plans with, as ``simulate`` (and the
    simulator) run it: the feedforward moments at rest are the simulated ones of the loaded
    arm; and for the rigid arm (n = 0) those exceed the unloaded ones by m g dP_z/dtheta on
    each drive (virtual work)."""
    from flexarm_ros.model.dynamics import points
    from flexarm_ros.model.simulate import simulate

    model, motion = cheap
    mass = 5.0
    loaded = replace(motion, payload=parse_motion(
        {"duration": 1.0, "payload": {"frame": "P", "mass": mass}, "drives": {}}).payload)
    settings = PlanSettings(knots=3, residual_time=0.2, max_evaluations=20)
    planned = plan(model, loaded, settings)
    on_loaded_model = plan(build_model(model.config.with_payload(loaded.payload)), motion,
                           settings)
    assert np.array_equal(planned.trajectory.efforts, on_loaded_model.trajectory.efforts)
    at_rest = simulate(model, loaded).moments[0]
    assert planned.nominal_trajectory.efforts[0] == pytest.approx(at_rest, rel=1e-6, abs=1e-6)
    assert abs(plan(model, motion, settings).nominal_trajectory.efforts[0][1] - at_rest[1]) > 50

    rigid = build_model(model.config.with_flexible(n=0))
    extra = simulate(rigid, loaded).moments[0] - simulate(rigid, motion).moments[0]
    q = np.zeros(rigid.nq)
    q[rigid.drive_index] = np.radians([0.0, 45.0, 0.0, 0.0, 135.0, 0.0])
    for k, i in enumerate(rigid.drive_index):
        e = np.zeros(rigid.nq)
        e[i] = 1e-6
        dPz = (points(rigid, q + e)["P"][2] - points(rigid, q - e)["P"][2]) / 2e-6
        assert extra[k] == pytest.approx(mass * 9.81 * dPz, rel=1e-6, abs=1e-6)


@pytest.mark.parametrize("case", ["rosenbrock", "budget", "non-smooth"])
def test_nelder_mead_is_scipys_step_for_step(case):
    """The planner's Nelder-Mead (numpy, to spare the start-up scipy.optimize's import) tries
    the same points in the same order as scipy's ``minimize(method="Nelder-Mead")`` and ends at
    the same vertex: on Rosenbrock's function (its search from here shrinks the simplex
    twice), stopped by the tolerances or by the budget, and on a function with a kink at its
    minimum."""
    from scipy.optimize import minimize

    from flexarm_ros.planner.nelder_mead import nelder_mead

    def rosenbrock(x):
        return float(np.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2))

    def kinked(x):
        return float(np.sum(np.abs(x - 0.3)) + 0.1 * np.max(np.abs(x)))

    fun = kinked if case == "non-smooth" else rosenbrock
    x0 = np.array([-1.2, 1.0, 0.5, -0.3, 0.8])
    simplex = np.vstack([x0] + [x0 + 0.1 * np.eye(5)[k] for k in range(5)])
    budget = 60 if case == "budget" else 4000
    seen = {"ours": [], "scipy": []}

    def logged(who):
        def f(x):
            seen[who].append(x.copy())
            return fun(x)
        return f

    ours = nelder_mead(logged("ours"), simplex, xatol=1e-8, fatol=1e-10, max_evaluations=budget)
    ref = minimize(logged("scipy"), x0, method="Nelder-Mead",
                   options={"initial_simplex": simplex, "xatol": 1e-8, "fatol": 1e-10,
                            "maxfev": budget})
    assert len(seen["ours"]) == len(seen["scipy"]) == ours.evaluations == ref.nfev
    assert np.array_equal(np.array(seen["ours"]), np.array(seen["scipy"]))
    assert np.array_equal(ours.x, ref.x) and ours.fun == ref.fun
    assert ours.converged == (case != "budget") == ref.success
