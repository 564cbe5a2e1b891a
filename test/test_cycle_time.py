"""Cycle time (issue 22): the smoother chains against their closed forms and an independent
integration, and the shortest motion of ``minimise_time`` checked on its output by this test:
T* from the bang-bang formula written here, every limit from the published samples (finite
differences, and the drive moments of a re-simulation), the residual re-simulated at a finer
step than the code's, JTC's rules (test_jtc_rules' oracle), and shorter than ZV shaping."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from test_jtc_rules import controller_message, execution_from_rest, validate_trajectory_msg

from flexarm_ros.description.motion import DRIVES, paper_motion
from flexarm_ros.description.spec import paper_config
from flexarm_ros.model import build_model
from flexarm_ros.model.dynamics import points
from flexarm_ros.model.simulate import simulate_drives, time_grid
from flexarm_ros.model.statics import static_equilibrium
from flexarm_ros.planner.cycle_time import DriveBounds, PointToPoint, minimise_time
from flexarm_ros.planner.settings import PRESETS
from flexarm_ros.planner.smoother import Chain, smoother
from flexarm_ros.trajectory import commanded


def bang_bang_time(delta: float, v: float, a: float) -> float:
    """The rigid time-optimal rest-to-rest time within |v| <= V, |a| <= A: triangle or
    trapezoid velocity profile (accelerate at A, coast at V, brake at A)."""
    if delta <= v * v / a:  # V is never reached: accelerate for half the move, brake for half
        return 2.0 * math.sqrt(delta / a)
    return 2.0 * v / a + (delta - v * v / a) / v


def test_the_smoother_is_a_rest_to_rest_motion_with_the_filters_peaks():
    T = (0.8, 0.5, 0.1)
    t = np.linspace(-0.1, 1.6, 170001)
    s, v, a = smoother(t, 2.0, T)
    # integrated independently: the rate of s and the rate of v
    assert np.allclose(np.gradient(s, t)[1:-1], v[1:-1], atol=1e-6)
    assert np.allclose(np.gradient(v, t)[2:-2], a[2:-2], atol=1e-3)
    assert s[0] == 0 and s[-1] == 2.0 and v[-1] == 0 and a[-1] == 0
    assert a[np.searchsorted(t, 0.0)] == 0 and abs(a[np.searchsorted(t, sum(T)) - 1]) < 1e-3
    assert math.isclose(v.max(), 2.0 / 0.8, rel_tol=1e-6)
    assert math.isclose(a.max(), 2.0 / (0.8 * 0.5), rel_tol=1e-6)


def test_a_filter_of_the_modes_period_leaves_an_undamped_oscillator_at_rest():
    """y'' + w^2 y = -s''(t) (a mode driven by the drive's acceleration), integrated by scipy:
    after the motion it rests when a filter is 2 pi / w long, and not when it is 10 % off."""
    w = 2 * math.pi * 1.3
    amplitude = {}
    for name, Tm in (("matched", 2 * math.pi / w), ("off", 1.1 * 2 * math.pi / w)):
        T = (Tm, 0.4, 0.05)
        grid = np.linspace(0.0, sum(T), 100001)  # the input sampled at 12 us, then interpolated
        acc = smoother(grid, 1.0, T)[2]
        rhs = lambda t, y, g=grid, a=acc: [y[1], -w * w * y[0] - np.interp(t, g, a)]
        sol = solve_ivp(rhs, (0.0, sum(T)), [0.0, 0.0], rtol=1e-10, atol=1e-12, max_step=1e-3)
        y, yd = sol.y[:, -1]
        amplitude[name] = math.hypot(y, yd / w)
    assert amplitude["matched"] < 1e-3 * amplitude["off"]


def test_the_damped_mode_filter_leaves_a_damped_oscillator_at_rest():
    """y'' + 2 sigma y' + (sigma^2 + w_d^2) y = -s''(t), integrated by scipy: the chain whose mode
    filter is weighted e^{-sigma t} over three damped periods leaves it at rest; the plain box
    of the same width leaves about zeta of it (module docstring of planner/smoother.py)."""
    wd, zeta = 2 * math.pi * 6.0, 0.04
    sigma = zeta * wd / math.sqrt(1 - zeta**2)
    Td = 2 * math.pi / wd
    amplitude = {}
    for name, decay in (("damped", sigma), ("box", 0.0)):
        chain = Chain((0.38, 0.03), Td, decay, 3)
        grid = np.linspace(0.0, chain.duration, 100001)  # the input sampled at 9 us
        acc = chain.profile(grid, 1.0)[2]

        def rhs(t, y, g=grid, acc=acc):
            return [y[1], -2 * sigma * y[1] - (sigma**2 + wd**2) * y[0] - np.interp(t, g, acc)]
        sol = solve_ivp(rhs, (0.0, chain.duration), [0.0, 0.0], rtol=1e-10, atol=1e-13,
                        max_step=2e-3)
        y, yd = sol.y[:, -1]
        amplitude[name] = math.hypot(y, (yd + sigma * y) / wd)
    assert amplitude["damped"] < 2e-3 * amplitude["box"]


@pytest.fixture(scope="module")
def found():
    """The paper's 90-degree move at 2 rad/s and 3 rad/s^2, n = 2, 6 knots, residual bound
    1 mm: a small problem (the goals' runs are in benchmarks/bench_cycle_time.py)."""
    model = build_model(paper_config().with_flexible(n=2))
    motion = paper_motion(90)
    from flexarm_ros.model.drives import drive_arrays

    ends = drive_arrays(motion, np.array([0.0, motion.duration]), model.drive_names)[0]
    move = PointToPoint(ends[0], ends[1])
    nd = len(model.drive_names)
    bounds = DriveBounds(np.full(nd, 2.0), np.full(nd, 3.0), np.full(nd, 3000.0))
    settings = replace(PRESETS["full"], knots=6, residual_time=1.5, residual_weight=1e6,
                       tolerance=1e-5)
    result = minimise_time(model, move, bounds, settings, 1e-3, max_plans=5)
    return model, move, bounds, result


def test_the_shortest_motion_is_within_t_star_and_zv(found):
    model, move, bounds, result = found
    assert result.best is not None, [c.summary() for c in result.tried]
    T_star = bang_bang_time(abs(move.delta[0]), 2.0, 3.0)
    assert math.isclose(result.lower_bound_s, T_star, rel_tol=1e-12)
    duration = result.best.trajectory.duration
    assert duration >= T_star
    # ZV shaping of the time-optimal motion adds half the first mode's period, measured here
    # from the arm's free vibration (zero crossings of the tip deflection), not from the code
    t = time_grid(4.0, 0.005)
    theta = np.tile(move.start, (len(t), 1))
    phi0 = 1.01 * static_equilibrium(model, move.start)  # released from a 1 % larger sag
    sim = simulate_drives(model, t, theta, 0 * theta, 0 * theta, phi0=phi0, moments=False)
    z = sim.tip_deflection[:, 2] - sim.tip_deflection[-400:, 2].mean()
    crossings = t[1:][np.diff(np.sign(z)) != 0]
    period = 2 * np.mean(np.diff(crossings))
    assert duration < T_star + period / 2


def test_the_published_trajectory_keeps_every_limit(found):
    model, move, bounds, result = found
    traj = result.best.trajectory
    # rates of the positions by central differences of JTC's interpolation at 1 ms
    t = np.arange(0.0, traj.duration, 1e-3)
    pos = commanded(traj, t)[0]
    vel = np.gradient(pos, t, axis=0)
    acc = np.gradient(vel, t, axis=0)
    assert np.abs(vel).max() <= 2.0 * 1.002
    assert np.abs(acc[2:-2]).max() <= 3.0 * 1.01  # differences of a differences: 1 %
    # the drive moments of executing it, simulated here at 2.5 ms
    tt = time_grid(traj.duration, 0.0025)
    p, v, a = commanded(traj, tt)
    moments = simulate_drives(model, tt, p, v, a).moments
    assert np.abs(moments).max() <= 3000.0
    assert np.allclose(traj.positions[0], move.start, atol=1e-12)  # starts where the arm rests


def test_the_residual_holds_at_a_finer_step_and_jtc_accepts_it(found):
    model, move, bounds, result = found
    traj, best = result.best.trajectory, result.best
    h = best.residual_step_s / 2
    t = time_grid(traj.duration + 1.5, h)
    p, v, a = commanded(traj, t)
    sim = simulate_drives(model, t, p, v, a, moments=False)
    q = np.zeros(model.nq)
    q[model.drive_index] = p[-1]
    q[model.flex_index] = static_equilibrium(model, p[-1])
    P_rest = points(model, q)["P"]
    after = t > traj.duration
    residual = np.linalg.norm(sim.P[after] - P_rest, axis=1).max()
    assert residual <= 1e-3 * 1.02
    assert math.isclose(residual, best.residual_m, rel_tol=0.05)
    for interfaces in (["position"], ["position", "velocity", "acceleration"], ["effort"]):
        msg = controller_message(traj, interfaces)
        assert validate_trajectory_msg(msg, list(DRIVES), interfaces) is None
        assert execution_from_rest(msg) is None


@pytest.mark.parametrize("flag, value", [("--residual-bound", "-1e-4"), ("--jerk-time", "0")])
def test_a_bad_minimise_time_option_is_one_line_and_exit_2(flag, value, tmp_path, capsys):
    from flexarm_ros.cli import main

    with pytest.raises(SystemExit) as exit_:
        main(["plan", "--minimise-time", f"{flag}={value}", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_.value.code == 2 and len(err) == 1 and flag in err[0]
    assert err[0].startswith("flexarm: error:")


def test_the_quasi_static_path_rests_where_the_flexible_arm_rests_and_follows_the_rigid_arm():
    """The reference P of a point-to-point move: before the motion and after it where the
    flexible arm rests in static equilibrium at the start and end poses (statics, not the
    path code); during it the rigid arm's P at the chain's drive angles plus the sag,
    interpolated with the progress; the same on every grid asked (the path is cached)."""
    from flexarm_ros.execution.metrics import rest_state
    from flexarm_ros.planner.cycle_time import quasi_static_path

    model = build_model(paper_config().with_flexible(n=2))
    ends = np.zeros((2, len(model.drive_names)))
    ends[1, 0] = math.pi / 2
    move = PointToPoint(ends[0], ends[1])
    chain = Chain((0.3, 0.03), 0.5, 0.1)
    drives = move.drives(chain)
    path = quasi_static_path(model, move, drives, chain.duration)
    rest = [rest_state(model, th)[0] for th in ends]
    rigid = build_model(paper_config().with_flexible(n=0))

    def rigid_P(theta: np.ndarray) -> np.ndarray:
        q = np.zeros(rigid.nq)
        q[rigid.drive_index] = theta
        return points(rigid, q)["P"]
    sag = [r - rigid_P(th) for r, th in zip(rest, ends)]
    for t in (np.linspace(-0.1, chain.duration + 0.5, 77), np.linspace(-0.05, 1.5, 31)):
        P = path(t)
        assert np.allclose(P[t <= 0], rest[0], atol=1e-12)
        assert np.allclose(P[t >= chain.duration], rest[1], atol=1e-12)
        theta = drives(t)[0]
        for k in np.flatnonzero((t > 0) & (t < chain.duration)):
            frac = theta[k, 0] / ends[1, 0]
            assert np.allclose(P[k], rigid_P(theta[k]) + (1 - frac) * sag[0] + frac * sag[1],
                               atol=1e-12)
