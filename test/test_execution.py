"""The ROS-free execution core: URDF joint limits, positions between the points, rate
consistency, and a run on the model against the offline simulation.

Truths used: the URDF text itself (limits as written; ``continuous`` = unlimited, as urdfdom
reads it), the analytic cycloid (exact rates, and the error of the trapezoid rule:
dt^2/12 * p''' without the end correction, O(dt^4) with it), and ``simulate_drives`` run directly
on the same drive histories.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from flexarm_ros.description.limits import DriveLimits, urdf_drive_limits
from flexarm_ros.description.motion import DRIVES
from flexarm_ros.description.spec import load_manipulator
from flexarm_ros.execution.run import Execution, resting_state, simulate_run
from flexarm_ros.execution.validation import (
    TrajectoryRejectedError,
    msg_to_trajectory,
)
from flexarm_ros.model import build_model, simulate_drives
from flexarm_ros.model.simulate import time_grid
from flexarm_ros.model.urdf import parse_urdf
from flexarm_ros.trajectory import commanded

INITIAL = [0.0, math.radians(45.0), 0.0, 0.0, math.radians(135.0), 0.0]


def _msg(t, positions, velocities=None, accelerations=None):
    """A duck-typed JointTrajectory message (what validation reads)."""
    def point(k):
        sec = math.floor(t[k])
        return SimpleNamespace(
            positions=list(positions[k]),
            velocities=[] if velocities is None else list(velocities[k]),
            accelerations=[] if accelerations is None else list(accelerations[k]),
            effort=[], time_from_start=SimpleNamespace(sec=int(sec),
                                                       nanosec=round((t[k] - sec) * 1e9)))
    return SimpleNamespace(joint_names=list(DRIVES), points=[point(k) for k in range(len(t))])


def _cycloid(rate: float, span: float = math.radians(20.0), duration: float = 1.0):
    t = np.linspace(0.0, duration, int(round(duration * rate)) + 1)
    s = t / duration
    pos = np.tile(INITIAL, (len(t), 1))
    vel = np.zeros_like(pos)
    acc = np.zeros_like(pos)
    pos[:, 0] = span * (s - np.sin(2 * np.pi * s) / (2 * np.pi))
    vel[:, 0] = span / duration * (1 - np.cos(2 * np.pi * s))
    acc[:, 0] = span / duration**2 * 2 * np.pi * np.sin(2 * np.pi * s)
    return t, pos, vel, acc


def test_urdf_limits_as_written_and_continuous_or_missing_unlimited():
    joints = [("theta1", "continuous", 'effort="1" velocity="1"'),
              ("theta2", "revolute", 'lower="-0.5" upper="2.0" effort="1" velocity="1"'),
              ("theta3", "revolute", 'effort="1" velocity="1"'),
              ("sde1_phi1", "prismatic", 'lower="-0.1" upper="0.1" effort="0" velocity="2"')]
    urdf = '<robot name="r"><link name="l0"/>' + "".join(
        f'<link name="l{k + 1}"/><joint name="{n}" type="{kind}"><parent link="l{k}"/>'
        f'<child link="l{k + 1}"/><axis xyz="0 0 1"/><limit {lim}/></joint>'
        for k, (n, kind, lim) in enumerate(joints)) + "</robot>"
    lim = urdf_drive_limits(parse_urdf(urdf), ("theta1", "theta2", "theta3", "sde1_phi1"))
    assert lim.lower[1] == -0.5 and lim.upper[1] == 2.0
    assert lim.velocity[0] == 1.0 and lim.effort[1] == 1.0 and lim.velocity[3] == 2.0
    assert lim.effort[3] == math.inf and lim.prismatic == ("sde1_phi1",) and lim.unit(3) == "m"
    assert lim.lower[3] == -0.1 and lim.upper[3] == 0.1
    for j in (0, 2):  # continuous, or no bounds
        assert lim.lower[j] == -math.inf and lim.upper[j] == math.inf


def test_positions_are_checked_between_the_points_too():
    upper = (math.inf, math.radians(50.0), *(math.inf,) * 4)
    limits = DriveLimits.unlimited(DRIVES).narrowed(upper=upper)
    t = np.array([0.0, 1.0])
    pos = np.tile(INITIAL, (2, 1))
    pos[:, 1] = math.radians(49.0)  # both points inside the limit ...
    vel = np.zeros_like(pos)
    vel[0, 1] = 0.5  # ... but the quintic overshoots between them: 49 deg + ~5 deg
    with pytest.raises(TrajectoryRejectedError, match="theta2 at t = 0.[0-9]+ s.*outside"):
        msg_to_trajectory(_msg(t, pos, vel, np.zeros_like(pos)), limits=limits)
    vel[0, 1] = 0.0
    msg_to_trajectory(_msg(t, pos, vel, np.zeros_like(pos)), limits=limits)


def test_rate_consistency_is_the_trapezoid_rule_with_its_end_correction():
    t, pos, vel, acc = _cycloid(rate=10.0)
    # with accelerations: exact to O(dt^4) -> passes a 1e-3 rad/s tolerance at 10 Hz
    msg_to_trajectory(_msg(t, pos, vel, acc), velocity_tolerance=1e-3)
    # without them the plain trapezoid errs by dt^2/12 * p''' (0.0115 rad/s here)
    pppmax = math.radians(20.0) * (2 * math.pi) ** 2
    assert (0.1**2 / 12) * pppmax > 1e-3
    with pytest.raises(TrajectoryRejectedError, match="velocity_tolerance"):
        msg_to_trajectory(_msg(t, pos, vel), velocity_tolerance=1e-3)
    msg_to_trajectory(_msg(t, pos, vel), velocity_tolerance=0.02)
    with pytest.raises(TrajectoryRejectedError, match=r"points\[[0-9]+\.\.[0-9]+\]\.velocities \(theta1\)"):
        msg_to_trajectory(_msg(t, pos, np.zeros_like(vel), acc), velocity_tolerance=0.01)
    msg_to_trajectory(_msg(t, pos, np.zeros_like(vel), acc), velocity_tolerance=0.0)  # off


def test_a_run_equals_simulate_drives_on_the_same_histories():
    model = build_model(load_manipulator(None).with_flexible(n=3))
    t, pos, vel, acc = _cycloid(rate=100.0)
    traj = msg_to_trajectory(_msg(t, pos, vel, acc))
    rest = resting_state(model, np.array(INITIAL))
    sim = simulate_run(model, traj, 0.5)
    grid = time_grid(traj.duration + 0.5, model.config.integrator.step)
    offline = simulate_drives(model, grid, *commanded(traj, grid))
    assert np.array_equal(sim.P, offline.P)
    ex = Execution(1, traj, sim)
    assert np.allclose(ex.state(0.0).phi, rest.phi, atol=1e-12)  # starts at equilibrium
    k = 37
    assert np.allclose(ex.state(float(grid[k])).P, offline.P[k], atol=1e-12)
    half = 0.5 * (grid[k] + grid[k + 1])
    assert np.allclose(ex.state(float(half)).P, 0.5 * (offline.P[k] + offline.P[k + 1]))
    summary = ex.summary("completed", ex.end)
    assert summary["vs_rigid_arm"]["max_radial_error_m"] == pytest.approx(
        np.abs(offline.radius - offline.radius_rigid)[grid <= traj.duration + 1e-12].max())
    assert summary["hold_time_s"] == pytest.approx(0.5)


def test_many_joint_names_are_refused_quickly_in_a_short_line():
    import time

    t, pos, _, _ = _cycloid(rate=10.0)
    for names in (["x" * 1000] * 100_000, [*DRIVES] * 20_000):
        msg = _msg(t, pos)
        msg.joint_names = names
        start = time.perf_counter()
        with pytest.raises(TrajectoryRejectedError) as err:
            msg_to_trajectory(msg)
        assert time.perf_counter() - start < 1.0 and len(str(err.value)) < 500


def test_the_simulator_measures_what_the_planner_predicts():
    """One vocabulary: the run of a published plan, summarised as the simulator does (against
    the nominal path from the published nominal trajectory), gives the planner's figures: to
    round-off at the planner's scoring step, within 1 % at the simulator's own 5 ms step."""
    from dataclasses import replace

    from flexarm_ros.description.motion import paper_motion
    from flexarm_ros.execution.metrics import PATH_KEYS, rest_state
    from flexarm_ros.execution.run import reference_path
    from flexarm_ros.planner import PAPER, plan

    cfg = load_manipulator(None).with_flexible(n=2)
    result = plan(build_model(cfg), paper_motion(), replace(PAPER, max_evaluations=30, knots=3))
    predicted = result.metrics_after
    for step, rel in ((predicted["step_s"], 1e-9), (cfg.integrator.step, 0.01)):
        model = build_model(cfg.with_integrator(step=step))
        sim = simulate_run(model, result.trajectory, 1.0)
        path = reference_path(model, result.nominal_trajectory, sim.t)
        ex = Execution(1, result.trajectory, sim, path, rest_state(model, sim.theta[-1]))
        measured = ex.summary("completed", ex.end)["vs_nominal_path"]
        for key in PATH_KEYS:
            assert measured[key] == pytest.approx(predicted[key], rel=rel), (step, key)
