"""What the arm's sensors said lately, and where in it the last run of a trajectory is (no ROS).

The planner's ``~/learn`` service (iterative learning control on the ROS graph,
:mod:`flexarm_ros.planner.ilc`) needs the last run of its latest plan as a
:class:`~flexarm_ros.execution.plant.Measurement`: drive positions, rates and efforts
(``/joint_states``) and the end point P (the simulator's ``~/end_effector_pose``, a tracker on
a real arm), times from the run's start. :class:`MeasuredSamples` keeps the latest samples of
both, bounded (:func:`sample_capacity`: a share of the planner's ``memory_budget``, as
:mod:`flexarm_ros.planner.budget` counts it; the oldest are dropped, never an unbounded list).

Where a run starts and ends (:func:`last_run`). The simulator's ``~/tracking_summary`` names
each run's start stamp, but a real arm with its ``joint_trajectory_controller`` publishes no
such thing, and a run is a run of *this* trajectory only if the drives followed it. So the
run is found in the joint states alone, the same way on either:

* it **starts** where the drives leave the trajectory's first point (any drive farther than
  ``tolerance``, rad; m for a prismatic drive), refined to the shift s at which the measured
  drive positions best match the trajectory commanded from s (a bounded 1-D least-squares
  fit, ``commanded`` as joint_trajectory_controller interpolates): a trajectory starts at rest
  and leaves its start slowly, so the crossing alone would be late by a share of the approach;
  a controller's tracking lag or a command delay is absorbed by the shift too (P is learned
  relative to where the drives really were);
* it is **this trajectory's** run if the drives then followed it (RMS misfit of every drive
  within ``tolerance``), else it is some other motion from the same pose and is passed over;
* it **ends** ``window`` s after its start: the trajectory and the residual window the
  learning judges (the planner's ``residual_time``); a run is *completed* once samples cover
  it. Samples after the window (a move back to the start, the next run) do not matter.

The latest departure that is this trajectory's run is taken; completed or not, it is the
last run (an older completed one is not learned from in its place: it is not the last).
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

import numpy as np

from flexarm_ros.errors import ConfigError
from flexarm_ros.execution.plant import Measurement
from flexarm_ros.trajectory import JointTrajectory, commanded

MEASUREMENT_SHARE = 0.01
"""The share of ``memory_budget`` the measured samples may take (1 GB: 10 MB, ~7 min at 50 Hz
for six drives)."""

ARRAY_OVERHEAD_BYTES = 112
"""A small numpy array as a Python object, besides its data (sys.getsizeof of a 1-D float64
array less its 8-byte words), plus the deque's slot."""


def sample_bytes(drives: int) -> int:
    """Bytes one joint sample (stamp, positions, rates, efforts) and one pose sample (stamp,
    x, y, z) take in :class:`MeasuredSamples`: two arrays of 1 + 3 nd and 4 words."""
    return 2 * ARRAY_OVERHEAD_BYTES + 8 * (1 + 3 * drives + 4) + 16


def sample_capacity(memory_budget: float, drives: int) -> int:
    """How many samples of each kind :class:`MeasuredSamples` keeps: :data:`MEASUREMENT_SHARE`
    of ``memory_budget`` bytes over :func:`sample_bytes` (at least 2)."""
    return max(2, int(MEASUREMENT_SHARE * memory_budget / sample_bytes(drives)))


class MeasuredSamples:
    """The latest ``capacity`` joint-state and pose samples of the drives ``drives`` (thread
    safe: the executor adds, the planner's worker reads); the oldest are dropped."""

    def __init__(self, drives: tuple[str, ...], capacity: int) -> None:
        self.drives = tuple(drives)
        self.capacity = int(capacity)
        self._joint: deque[np.ndarray] = deque(maxlen=self.capacity)
        self._pose: deque[np.ndarray] = deque(maxlen=self.capacity)
        self._lock = threading.Lock()

    def add_joint_state(self, stamp: float, names: list[str], positions, velocities,
                        efforts) -> str | None:
        """Keep the drives' part of one joint state; returns why it was not kept (a drive
        missing, lengths that differ, not finite, not later than the last), or None."""
        index = {n: k for k, n in enumerate(names)}
        missing = [d for d in self.drives if d not in index]
        if missing:
            return f"lacks the drive(s) {missing}"
        cols = [index[d] for d in self.drives]
        n = len(names)
        if len(positions) != n or len(velocities) not in (0, n) or len(efforts) not in (0, n):
            return "positions, velocities and efforts of other lengths than the names"
        row = np.empty(1 + 3 * len(cols))
        row[0] = stamp
        k = len(cols)
        row[1:1 + k] = np.asarray(positions, float)[cols]
        row[1 + k:1 + 2 * k] = np.asarray(velocities, float)[cols] if len(velocities) else 0.0
        row[1 + 2 * k:] = np.asarray(efforts, float)[cols] if len(efforts) else 0.0
        return self._add(self._joint, row)

    def add_pose(self, stamp: float, xyz) -> str | None:
        """Keep one measured P (base frame, m); returns why not (see :meth:`add_joint_state`)."""
        return self._add(self._pose, np.r_[stamp, np.asarray(xyz, float)])

    def _add(self, buffer: deque, row: np.ndarray) -> str | None:
        if not np.all(np.isfinite(row)):
            return "values that are not finite"
        with self._lock:
            if buffer and row[0] <= buffer[-1][0]:
                return f"stamp {row[0]:.9g} s not later than the last ({buffer[-1][0]:.9g} s)"
            buffer.append(row)
        return None

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(joint samples (K, 1 + 3 nd), pose samples (L, 4)), oldest first."""
        with self._lock:
            joint, pose = list(self._joint), list(self._pose)
        k = len(self.drives)
        return (np.array(joint).reshape(-1, 1 + 3 * k), np.array(pose).reshape(-1, 4))


@dataclass(frozen=True)
class FoundRun:
    """The last run of a trajectory: its start stamp (s), the drives' RMS misfit against the
    trajectory (rad), and the measurement, times from the start."""

    start_stamp: float
    misfit: float
    measurement: Measurement


def _misfit(t: np.ndarray, theta: np.ndarray, traj: JointTrajectory, shift: float) -> float:
    """RMS over the drives and the samples within the trajectory of the measured positions
    against the trajectory commanded from ``shift``."""
    tau = t - shift
    inside = (tau >= 0.0) & (tau <= traj.duration)
    if inside.sum() < 2:
        return float("inf")
    pos = commanded(traj, tau[inside])[0]
    return float(np.sqrt(np.mean((theta[inside] - pos) ** 2)))


def _departures(theta: np.ndarray, first: np.ndarray, tolerance: float) -> np.ndarray:
    """Indices of the samples where the drives leave ``first`` (the one before was within
    ``tolerance`` of it), latest first."""
    away = np.any(np.abs(theta - first) > tolerance, axis=1)
    return (np.flatnonzero(away[1:] & ~away[:-1]) + 1)[::-1]


def last_run(samples: MeasuredSamples, traj: JointTrajectory, window: float,
             tolerance: float, what: str = "the trajectory") -> FoundRun:
    """The last run of ``traj`` in ``samples`` (module docstring), ``window`` s long; raises
    ConfigError (one line, naming ``what``) when there is none, it does not follow ``traj``,
    or it is not completed yet."""
    from scipy.optimize import minimize_scalar

    joint, pose = samples.arrays()
    k = len(samples.drives)
    traj = traj.reordered(samples.drives)
    if len(joint) < 2:
        raise ConfigError(f"no run of {what} measured: no joint states received yet")
    t, theta = joint[:, 0], joint[:, 1:1 + k]
    first = traj.positions[0]
    # the commanded time at which the trajectory leaves its start: the crossing's lag
    grid = np.linspace(0.0, traj.duration, max(2, int(traj.duration * 1000) + 1))
    leaves = np.flatnonzero(np.any(np.abs(commanded(traj, grid)[0] - first) > tolerance, axis=1))
    lag = float(grid[leaves[0]]) if leaves.size else 0.0
    best = None
    for d in _departures(theta, first, tolerance):
        guess = float(t[d]) - lag
        span = 0.25 * traj.duration + (t[d] - t[d - 1])
        fit = minimize_scalar(lambda s: _misfit(t, theta, traj, s), method="bounded",
                              bounds=(guess - span, guess + span), options={"xatol": 1e-5})
        misfit = float(fit.fun)
        if misfit <= tolerance:
            best = (float(fit.x), misfit)
            break
    if best is None:
        raise ConfigError(f"no run of {what} measured: the drives never left its first point "
                          f"(by more than {tolerance:.3g} rad) and followed it since "
                          f"{t[0]:.3f} s; execute it first (the arm at its start)")
    start, misfit = best
    end = start + window
    covered = min(t[-1], pose[-1, 0] if len(pose) else -np.inf)
    if t[0] > start + 1e-6 or len(pose) == 0 or pose[0, 0] > start + 1e-6:
        raise ConfigError(f"the last run of {what} (from {start:.3f} s) is too short: its start "
                          f"is no longer buffered ({samples.capacity} samples, a share of "
                          "memory_budget); raise memory_budget")
    if covered < end - 1e-6:
        raise ConfigError(f"the last run of {what} is too short: {max(0.0, covered - start):.3f} s "
                          f"measured of the {window:.3f} s the learning needs (the trajectory "
                          "and the residual window); call ~/learn again after the hold")
    last = int(np.searchsorted(t, end - 1e-9))  # the first sample at or after the end
    keep = (t >= start - 1e-9) & (np.arange(len(t)) <= last)
    tk = t[keep]
    P = np.column_stack([np.interp(tk, pose[:, 0], pose[:, 1 + c]) for c in range(3)])
    # before its first sample the measurement holds it (np.interp): the arm rests there
    m = Measurement(tk - start, theta[keep], joint[keep, 1 + k:1 + 2 * k],
                    joint[keep, 1 + 2 * k:], P, samples.drives)
    return FoundRun(start, misfit, m)
