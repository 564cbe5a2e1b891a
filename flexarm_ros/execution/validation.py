"""Validation of incoming ``trajectory_msgs/JointTrajectory`` messages, as the controller does.

The one place that says which rule a message breaks (like ``validate_trajectory_msg`` of
``joint_trajectory_controller``). It imports no ROS: it reads the message's fields, so it is
tested without a ROS graph and used by offline tools (``flexarm report``) on messages decoded
from bags. :func:`msg_to_trajectory` accepts a message with these rules:

* ``joint_names``: a permutation of all six drives :data:`JOINT_NAMES` (any order; columns are
  reordered). Unknown, missing or repeated names are rejected.
* ``points``: at least one. ``positions`` in every point, one value per joint. ``velocities``,
  ``accelerations`` and ``effort`` are each either empty in every point or full in every point.
* ``time_from_start``: non-negative and strictly increasing. If the first point is later than 0,
  the current commanded state (``start``) is prepended at t = 0, as the controller interpolates
  from its current state; a trajectory that starts at t = 0 starts exactly at its first point.
* every number finite; the duration at most ``max_duration``; velocities and accelerations
  (given or derived) within ``limits``.
* missing derivatives: positions only -> a C2 cubic spline through the positions (velocity at
  t = 0 that of ``start``, or 0; velocity 0 at the end, i.e. it ends at rest) gives velocities
  and accelerations; velocities without accelerations -> accelerations by central differences
  of the velocities (``numpy.gradient``). Missing efforts become 0 (the simulator computes the
  drive moments itself).
* ``header.stamp`` is ignored: a trajectory is executed when it arrives (the controller would
  wait for a future stamp).

A rejected message raises :class:`TrajectoryRejectedError` whose message names the field, the point
and the joint.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.interpolate import CubicSpline

from flexarm_ros.planner.trajectory import (
    JOINT_NAMES,
    JointTrajectory,
    Limits,
    TrajectoryError,
    sample,
    validate,
)

if TYPE_CHECKING:
    from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg
    from trajectory_msgs.msg import JointTrajectoryPoint


def _seconds(d: object) -> float:
    """A ``builtin_interfaces/Duration`` in seconds."""
    return d.sec + d.nanosec * 1e-9  # type: ignore[attr-defined]


class TrajectoryRejectedError(ValueError):
    """An incoming trajectory message is not executable; the message says why."""


@dataclass(frozen=True)
class StartState:
    """The commanded drive state a trajectory starts from (rad, rad/s, rad/s^2; DRIVES order)."""

    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray


def _field(points: Sequence[JointTrajectoryPoint], name: str, nj: int,
           names: Sequence[str], required: bool) -> np.ndarray | None:
    """The (K, nj) array of one point field, or None if it is empty in every point."""
    sizes = [len(getattr(p, name)) for p in points]
    if not required and all(s == 0 for s in sizes):
        return None
    for k, s in enumerate(sizes):
        if s != nj:
            if s == 0 and not required:
                first = next(i for i, z in enumerate(sizes) if z)
                raise TrajectoryRejectedError(
                    f"points[{k}].{name} is empty but points[{first}].{name} is not: give "
                    f"{name} in every point or in none")
            need = f"{nj}" if required else f"0 or {nj}"
            raise TrajectoryRejectedError(
                f"points[{k}].{name} has {s} value(s); give {need} (one per joint name)")
    a = np.array([list(getattr(p, name)) for p in points], dtype=float)
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        k, j = bad[0]
        raise TrajectoryRejectedError(
            f"points[{k}].{name}[{j}] ({names[j]}) is {a[k, j]}: values must be finite")
    return a


def msg_to_trajectory(msg: JointTrajectoryMsg, *, limits: Limits | None = None,
                      max_duration: float = math.inf,
                      start: StartState | None = None,
                      start_tolerance: float = math.inf) -> JointTrajectory:
    """Validate an incoming trajectory and convert it to the core's :class:`JointTrajectory`
    (columns in :data:`JOINT_NAMES` order, t[0] = 0). See the module docstring for the rules.
    A first point at time 0 farther than ``start_tolerance`` (rad) from the ``start`` positions
    would make the drives jump: it is rejected.

    Raises :class:`TrajectoryRejectedError` naming the offending field, point and joint.
    """
    names = list(msg.joint_names)
    unknown = [n for n in names if n not in JOINT_NAMES]
    if unknown:
        raise TrajectoryRejectedError(
            f"joint_names: unknown joint(s) {unknown}; the joints are {list(JOINT_NAMES)}")
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise TrajectoryRejectedError(f"joint_names: {repeated} given more than once")
    missing = [n for n in JOINT_NAMES if n not in names]
    if missing:
        raise TrajectoryRejectedError(
            f"joint_names: missing joint(s) {missing}; give all of {list(JOINT_NAMES)} (any order)")
    points = list(msg.points)
    if not points:
        raise TrajectoryRejectedError("points: the trajectory has no points")
    nj = len(names)
    t = np.array([_seconds(p.time_from_start) for p in points])
    for k in range(len(t)):
        if t[k] < 0:
            raise TrajectoryRejectedError(f"points[{k}].time_from_start is negative ({t[k]:g} s)")
        if k and t[k] <= t[k - 1]:
            raise TrajectoryRejectedError(
                f"points[{k}].time_from_start ({t[k]:.9g} s) is not after points[{k - 1}] "
                f"({t[k - 1]:.9g} s): times must increase strictly")
    if t[-1] > max_duration:
        raise TrajectoryRejectedError(
            f"points[{len(t) - 1}].time_from_start: the duration {t[-1]:g} s exceeds "
            f"max_duration ({max_duration:g} s)")
    pos = _field(points, "positions", nj, names, required=True)
    vel = _field(points, "velocities", nj, names, required=False)
    acc = _field(points, "accelerations", nj, names, required=False)
    eff = _field(points, "effort", nj, names, required=False)
    assert pos is not None
    order = [names.index(j) for j in JOINT_NAMES]  # message column of each drive
    pos = pos[:, order]
    vel = None if vel is None else vel[:, order]
    acc = None if acc is None else acc[:, order]
    eff = None if eff is None else eff[:, order]
    if t[0] > 0:  # start from the current commanded state, as the controller does
        s = start or StartState(pos[0], np.zeros(nj), np.zeros(nj))
        t = np.r_[0.0, t]
        pos = np.vstack([s.positions, pos])
        vel = None if vel is None else np.vstack([s.velocities, vel])
        acc = None if acc is None else np.vstack([s.accelerations, acc])
        eff = None if eff is None else np.vstack([np.zeros(nj), eff])
        v_start = s.velocities
    else:
        v_start = np.zeros(nj)
        if start is not None:
            gap = np.abs(pos[0] - start.positions)
            j = int(np.argmax(gap))
            if gap[j] > start_tolerance:
                raise TrajectoryRejectedError(
                    f"points[0] at time_from_start 0 puts {JOINT_NAMES[j]} "
                    f"{math.degrees(gap[j]):.3g} deg from where it is (start_tolerance "
                    f"{math.degrees(start_tolerance):.3g} deg): the drive would jump; give the "
                    "first point a time > 0 to move there, or start at the current state")
    if len(t) < 2:
        raise TrajectoryRejectedError(
            "points: a single point at time_from_start 0 is no motion; give its time > 0 "
            "(move there from the current state) or at least two points")
    if vel is None:
        spline = CubicSpline(t, pos, axis=0, bc_type=((1, v_start), (1, np.zeros(nj))))
        vel = spline(t, 1)
        if acc is None:
            acc = spline(t, 2)
    if acc is None:
        acc = np.gradient(vel, t, axis=0)
    if eff is None:
        eff = np.zeros_like(pos)
    try:
        traj = JointTrajectory(t, pos, vel, acc, eff)
        if limits is not None:
            validate(traj, limits)
            check_limits(traj, limits)
    except TrajectoryError as err:
        raise TrajectoryRejectedError(str(err)) from None
    return traj


def check_limits(traj: JointTrajectory, limits: Limits, per_segment: int = 16) -> None:
    """Check the velocity and acceleration limits *between* the samples too, on the quintic the
    drives follow (``sample()``), ``per_segment`` points per segment; raises TrajectoryError."""
    s = np.arange(per_segment) / per_segment
    t = np.r_[(traj.t[:-1, None] + s[None, :] * np.diff(traj.t)[:, None]).ravel(), traj.t[-1]]
    _, vel, acc, _ = sample(traj, t)
    for name, values, lim in (("velocities", vel, limits.velocity),
                              ("accelerations", acc, limits.acceleration)):
        excess = np.abs(values) - np.asarray(lim)[None, :]
        if np.any(excess > 1e-9):
            i, j = np.unravel_index(np.argmax(excess), excess.shape)
            raise TrajectoryError(
                f"{name} of joint {traj.joint_names[j]} at t = {t[i]:.3f} s (between the "
                f"points): {values[i, j]:.4g} exceeds the limit {lim[j]:.4g}")
