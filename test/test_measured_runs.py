"""Where the last run of a trajectory is in the measured samples (flexarm_ros.execution.measured).

Truth by construction: joint states sampled at 50 Hz from a known rest-to-rest trajectory that
starts at a known, off-grid instant (with 1e-4 rad noise), P a known function of time; the run
found must start at that instant (to a fraction of a sample), hold the P samples of the run
only, and a run that is not complete, not this trajectory's, or no longer buffered is refused
in one line.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexarm_ros.errors import ConfigError
from flexarm_ros.execution.measured import MeasuredSamples, last_run, sample_capacity
from flexarm_ros.trajectory import JointTrajectory, commanded

DRIVES = ("a", "b")
TOL = np.radians(0.5)


def _trajectory(scale: float = 1.0) -> JointTrajectory:
    t = np.linspace(0.0, 2.0, 101)
    u = t / 2.0
    s = u**3 * (10 - 15 * u + 6 * u**2)  # quintic rest-to-rest
    s_d = 30 * u**2 * (1 - u) ** 2 / 2.0
    s_dd = 60 * u * (1 - u) * (1 - 2 * u) / 4.0
    pos = np.column_stack([0.5 * scale * s, 0.2 - 0.3 * scale * s])
    vel = np.column_stack([0.5 * scale * s_d, -0.3 * scale * s_d])
    acc = np.column_stack([0.5 * scale * s_dd, -0.3 * scale * s_dd])
    return JointTrajectory(t, pos, vel, acc, np.zeros_like(pos), DRIVES)


def _samples(traj: JointTrajectory, start: float, until: float, capacity: int = 10_000,
             executed: JointTrajectory | None = None) -> MeasuredSamples:
    rng = np.random.default_rng(4)
    buf = MeasuredSamples(DRIVES, capacity)
    for stamp in np.arange(0.0, until, 0.02) + 100.0:
        tau = np.array([stamp - 100.0 - start])
        q = commanded(executed or traj, np.clip(tau, 0.0, None))[0][0]
        q = q + rng.normal(0.0, 1e-4, 2)
        # "c" is not a drive: ignored; names in another order than the drives
        assert buf.add_joint_state(stamp, ["c", "b", "a"], [9.0, q[1], q[0]], [0, 0, 0],
                                   [0, 1.0, 2.0]) is None
        assert buf.add_pose(stamp, (stamp, 0.0, 1.0)) is None
    return buf


def test_the_run_starts_where_the_drives_follow_the_trajectory_from():
    traj = _trajectory()
    found = last_run(_samples(traj, 0.733, 5.0), traj, 3.0, TOL)
    assert found.start_stamp == pytest.approx(100.733, abs=2e-3)  # a tenth of a sample
    m = found.measurement
    assert m.t[0] >= 0 and m.t[-1] >= 3.0 and m.t[-2] < 3.0
    assert m.P[:, 0] - m.t == pytest.approx(np.full(len(m.t), found.start_stamp), abs=1e-9)
    assert np.all(m.efforts[:, 0] == 2.0) and np.all(m.efforts[:, 1] == 1.0)  # drive order
    assert found.misfit < 5e-4


def test_a_run_not_complete_yet_is_too_short():
    traj = _trajectory()
    with pytest.raises(ConfigError, match="too short: 2.2"):
        last_run(_samples(traj, 0.733, 3.0), traj, 3.0, TOL)


def test_another_motion_from_the_same_start_is_no_run_of_it():
    traj = _trajectory()
    with pytest.raises(ConfigError, match="no run of the trajectory measured"):
        last_run(_samples(traj, 0.5, 5.0, executed=_trajectory(scale=1.5)), traj, 3.0, TOL)


def test_a_run_whose_start_was_dropped_from_the_buffer_is_refused():
    traj = _trajectory()
    buf = _samples(traj, 2.0, 6.0, capacity=150)  # the latest 3 s only
    assert len(buf.arrays()[0]) == 150
    with pytest.raises(ConfigError, match="no longer buffered|no run"):
        last_run(buf, traj, 3.0, TOL)


def test_samples_out_of_order_or_not_finite_are_not_kept():
    buf = MeasuredSamples(DRIVES, 10)
    assert buf.add_pose(1.0, (0, 0, 0)) is None
    assert "not later" in buf.add_pose(1.0, (0, 0, 0))
    assert "not finite" in buf.add_pose(2.0, (np.nan, 0, 0))
    assert "lacks" in buf.add_joint_state(1.0, ["a"], [0.0], [], [])
    assert sample_capacity(1e9, 6) > 20_000 and sample_capacity(1.0, 6) == 2
