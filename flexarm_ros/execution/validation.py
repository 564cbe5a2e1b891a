"""Validation of incoming ``trajectory_msgs/JointTrajectory`` messages, as the controller does.

The one place that says which rule a message breaks (like ``validate_trajectory_msg`` of
``joint_trajectory_controller``). It imports no ROS: it reads the message's fields, so it is
tested without a ROS graph and used by offline tools (``flexarm report``) on messages decoded
from bags. :func:`msg_to_trajectory` accepts a message with these rules:

* ``joint_names``: a permutation of all the robot's drives (``joint_names`` of
  :func:`msg_to_trajectory`: its URDF joint names, ``RfeModel.drive_names``; any order, columns
  are reordered to the model's). Unknown, missing or repeated names are rejected.
* ``points``: at least one. ``positions`` in every point, one value per joint. ``velocities``,
  ``accelerations`` and ``effort`` are each either empty in every point or full in every point.
* ``time_from_start``: non-negative and strictly increasing. If the first point is later than 0,
  the current commanded state (``start``) is prepended at t = 0, as the controller interpolates
  from its current state; a trajectory that starts at t = 0 starts exactly at its first point.
* at most ``max_points`` points (checked first, before any array is built); every number
  finite; the duration at most ``max_duration``; velocities and accelerations (given or
  derived) and positions within ``limits`` (:class:`~flexarm_ros.description.limits.DriveLimits`:
  the URDF's, ``model.limits``, narrowed by the node's parameters), both at the points and
  between them on the interpolation, efforts (when given) within the URDF's ``<limit effort>``
  (:func:`check_limits`, the one limits check of every trajectory);
* given velocities agree with the positions (``velocity_tolerance``, rad/s): on every segment
  the mean rate (p[k+1] - p[k]) / dt equals the rate the points imply, (v[k] + v[k+1]) / 2
  + (a[k] - a[k+1]) dt / 12 (the trapezoid rule with its end correction, exact for the quintic
  the drives follow when accelerations are given; without them the last term is dropped).
  A controller does not check this (it interpolates whatever it gets); the simulator does,
  because a dense sampled trajectory whose rates contradict its positions is a bug (degrees
  for radians, swapped columns). Sparse waypoints whose rates are meant to shape the path
  need ``velocity_tolerance: 0`` (not checked).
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
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from flexarm_ros.description.limits import DriveLimits
from flexarm_ros.errors import ConfigError
from flexarm_ros.trajectory import (
    JointTrajectory,
    Limits,
    TrajectoryError,
    checked_times,
    sample,
)

if TYPE_CHECKING:
    from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg
    from trajectory_msgs.msg import JointTrajectoryPoint


LIMIT_TOLERANCE = 1e-9
"""How far (rad, m, rad/s, ..., N m) a value may pass a limit before :func:`check_limits`
refuses it: rounding, not physics."""


def _seconds(d: object) -> float:
    """A ``builtin_interfaces/Duration`` in seconds."""
    return d.sec + d.nanosec * 1e-9  # type: ignore[attr-defined]


def _few(items: Sequence[str], count: int = 3, chars: int = 40) -> str:
    """At most ``count`` names, each cut to ``chars`` characters, for a one-line reason."""
    shown = [n if len(n) <= chars else n[:chars] + "..." for n in items[:count]]
    return str(shown) + (f" and {len(items) - count} more" if len(items) > count else "")


class TrajectoryRejectedError(ValueError):
    """An incoming trajectory message is not executable; the message says why."""


@dataclass(frozen=True)
class StartState:
    """The commanded drive state a trajectory starts from (rad, rad/s, rad/s^2; the model's
    drive order)."""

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


def msg_to_trajectory(msg: JointTrajectoryMsg, *, joint_names: Sequence[str] | None = None,
                      limits: DriveLimits | None = None,
                      max_duration: float = math.inf,
                      start: StartState | None = None,
                      start_tolerance: float = math.inf,
                      max_points: int | None = None,
                      velocity_tolerance: float = 0.0) -> JointTrajectory:
    """Validate an incoming trajectory and convert it to the core's :class:`JointTrajectory`
    (columns in ``joint_names`` order, t[0] = 0). ``joint_names``: the robot's drives (the
    model's ``drive_names``), which the message must name, each once; None: the message's own
    names and order (an offline reader of a recorded trajectory). See the module docstring for
    the rules; each is one ``check_*`` function below, applied in this order.
    A first point at time 0 farther than ``start_tolerance`` (rad) from the ``start`` positions
    would make the drives jump: it is rejected.

    Raises :class:`TrajectoryRejectedError` naming the offending field, point and joint.
    """
    names = list(msg.joint_names)
    drives = tuple(names if joint_names is None else joint_names)
    check_joint_names(names, drives)
    check_point_count(len(msg.points), max_points)
    points = list(msg.points)
    t = np.array([_seconds(p.time_from_start) for p in points])
    check_times(t, max_duration)
    nj = len(names)
    order = [names.index(j) for j in drives]  # message column of each drive
    fields = [_field(points, name, nj, names, required=name == "positions")
              for name in ("positions", "velocities", "accelerations", "effort")]
    pos, vel, acc, eff = (None if a is None else a[:, order] for a in fields)
    assert pos is not None
    prepended = bool(t[0] > 0)
    if prepended:  # start from the current commanded state, as the controller does
        s = start or StartState(pos[0], np.zeros(nj), np.zeros(nj))
        t = np.r_[0.0, t]
        pos, vel, acc, eff = (None if a is None else np.vstack([first, a]) for a, first in (
            (pos, s.positions), (vel, s.velocities), (acc, s.accelerations),
            (eff, np.zeros(nj))))
        v_start = s.velocities
    else:
        v_start = np.zeros(nj)
        if start is not None:
            check_start_jump(pos[0], start.positions, start_tolerance, drives)
    check_is_motion(t)
    if vel is not None and velocity_tolerance > 0:
        _check_rates(t, pos, vel, acc, velocity_tolerance, drives, given_t0=not prepended)
    traj = _completed(t, pos, vel, acc, eff, v_start, drives)
    if limits is not None:
        try:
            check_limits(traj, limits)
        except TrajectoryError as err:
            raise TrajectoryRejectedError(str(err)) from None
    return traj


def check_joint_names(names: Sequence[str], drives: Sequence[str]) -> None:
    """``joint_names``: every drive once, nothing else, not empty."""
    unknown = [n for n in names if n not in drives]
    if unknown:
        raise TrajectoryRejectedError(
            f"joint_names: unknown joint(s) {_few(unknown)}; the joints are {list(drives)}")
    repeated = sorted(n for n, k in Counter(names).items() if k > 1)
    if repeated:
        raise TrajectoryRejectedError(f"joint_names: {_few(repeated)} given more than once")
    missing = [n for n in drives if n not in names]
    if missing:
        raise TrajectoryRejectedError(
            f"joint_names: missing joint(s) {missing}; give all of {list(drives)} (any order)")
    if not drives:
        raise TrajectoryRejectedError("joint_names: empty; name every drive of the robot")


def check_point_count(count: int, max_points: int | None) -> None:
    """``points``: at most ``max_points`` (before any array is built), at least one."""
    if max_points is not None and count > max_points:
        raise TrajectoryRejectedError(
            f"points: {count} points exceed max_points ({max_points}); send the "
            "trajectory at a lower sample rate (the drives interpolate between points)")
    if not count:
        raise TrajectoryRejectedError("points: the trajectory has no points")


def check_times(t: np.ndarray, max_duration: float) -> None:
    """``time_from_start``: non-negative, strictly increasing, at most ``max_duration``."""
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


def check_start_jump(first: np.ndarray, current: np.ndarray, tolerance: float,
                     drives: Sequence[str]) -> None:
    """A first point at time 0 within ``tolerance`` (rad) of the current positions."""
    gap = np.abs(first - current)
    j = int(np.argmax(gap))
    if gap[j] > tolerance:
        raise TrajectoryRejectedError(
            f"points[0] at time_from_start 0 puts {drives[j]} "
            f"{math.degrees(gap[j]):.3g} deg from where it is (start_tolerance "
            f"{math.degrees(tolerance):.3g} deg): the drive would jump; give the "
            "first point a time > 0 to move there, or start at the current state")


def check_is_motion(t: np.ndarray) -> None:
    """At least two points once the start state is prepended: one point at t = 0 is no motion."""
    if len(t) < 2:
        raise TrajectoryRejectedError(
            "points: a single point at time_from_start 0 is no motion; give its time > 0 "
            "(move there from the current state) or at least two points")


def _completed(t: np.ndarray, pos: np.ndarray, vel: np.ndarray | None, acc: np.ndarray | None,
               eff: np.ndarray | None, v_start: np.ndarray, drives: tuple[str, ...],
               ) -> JointTrajectory:
    """The trajectory with its missing derivatives filled in (see the module docstring);
    raises TrajectoryRejectedError if the core refuses it."""
    if vel is None:
        from scipy.interpolate import CubicSpline  # here: a plan need not load scipy.interpolate

        spline = CubicSpline(t, pos, axis=0, bc_type=((1, v_start), (1, np.zeros(len(drives)))))
        vel = spline(t, 1)
        if acc is None:
            acc = spline(t, 2)
    if acc is None:
        acc = np.gradient(vel, t, axis=0)
    if eff is None:
        eff = np.zeros_like(pos)
    try:
        return JointTrajectory(t, pos, vel, acc, eff, drives)
    except TrajectoryError as err:
        raise TrajectoryRejectedError(str(err)) from None


def _check_rates(t: np.ndarray, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray | None,
                 tolerance: float, drives: Sequence[str], given_t0: bool) -> None:
    """Given velocities against the positions (see the module docstring); the segment from a
    prepended start state is skipped unless the message gave its first point at t = 0."""
    dt = np.diff(t)[:, None]
    implied = 0.5 * (vel[:-1] + vel[1:])
    if acc is not None:
        implied = implied + (acc[:-1] - acc[1:]) * dt / 12.0
    mismatch = np.abs(np.diff(pos, axis=0) / dt - implied)
    if not given_t0:
        mismatch[0] = 0.0
    k, j = np.unravel_index(np.argmax(mismatch), mismatch.shape)
    if mismatch[k, j] > tolerance:
        first = k if given_t0 else k - 1  # index in the message
        raise TrajectoryRejectedError(
            f"points[{first}..{first + 1}].velocities ({drives[j]}): the positions move at "
            f"{(pos[k + 1, j] - pos[k, j]) / dt[k, 0]:.4g} rad/s on average but the velocities "
            f"imply {implied[k, j]:.4g} rad/s (velocity_tolerance {tolerance:g} rad/s); give "
            "velocities in rad/s that match the positions, or omit them")


def check_limits(traj: JointTrajectory, limits: DriveLimits, per_segment: int = 16) -> None:
    """The one limits check of a trajectory (:class:`DriveLimits`, e.g. ``model.limits``):
    positions, velocities and accelerations at the points and between them, on the quintic the
    drives follow (:func:`~flexarm_ros.trajectory.sample`, ``per_segment`` points per segment),
    and the feedforward efforts at the points (they are interpolated linearly, so the points
    bound them). Raises :class:`TrajectoryError` naming the joint, the time, the value, the
    bound and its unit (m for a prismatic drive)."""
    limits = limits.reordered(traj.joint_names)
    t = checked_times(traj.t, per_segment)
    pos, vel, acc, _ = sample(traj, t)
    _check_range("position", t, pos, limits.lower, limits.upper, limits, "", per_segment)
    for name, values, bound, rate in (("velocity", vel, limits.velocity, "/s"),
                                      ("acceleration", acc, limits.acceleration, "/s^2")):
        _check_range(name, t, values, -bound, bound, limits, rate, per_segment)
    _check_range("effort", traj.t, traj.efforts, -limits.effort, limits.effort, limits, None)


def plan_limits(limits: DriveLimits, configured: Limits | None = None) -> DriveLimits:
    """A robot's limits (``model.limits``, drive order) with a plan's configured velocity and
    acceleration limits (``PlanSettings.limits``: one value, or one per drive in the same
    order) applied too: what a planned trajectory must keep."""
    if configured is None:
        return limits
    return limits.with_rates(*configured.per_drive(limits.names))


def within_limits(traj: JointTrajectory, limits: DriveLimits, what: str) -> None:
    """:func:`check_limits` for an entry point (``flexarm simulate``/``plan``, the planner node
    before it publishes): a violation raises ConfigError, one line naming ``what`` and the
    violation."""
    try:
        check_limits(traj, limits)
    except TrajectoryError as err:
        raise ConfigError(f"{what}: {err}") from None


def _check_range(name: str, t: np.ndarray, values: np.ndarray, lower: np.ndarray,
                 upper: np.ndarray, limits: DriveLimits, rate: str | None,
                 per_segment: int = 1) -> None:
    """``values`` (K, nd) at the times ``t`` (``per_segment`` per segment of the trajectory)
    within [lower, upper] per drive; ``rate`` appends to the position unit (None: an effort,
    N m or N)."""
    excess = np.maximum(lower[None, :] - values, values - upper[None, :])
    i, j = np.unravel_index(np.argmax(excess), excess.shape)
    if not excess[i, j] > LIMIT_TOLERANCE:
        return
    unit = limits.effort_unit(j) if rate is None else limits.unit(j) + rate
    shown = f"{values[i, j]:.6g} {unit}"
    if unit == "rad":
        shown += f" ({math.degrees(values[i, j]):.4g} deg)"
    k, between = divmod(int(i), per_segment)
    point = f"between points {k} and {k + 1}" if between else f"point {k}"
    raise TrajectoryError(
        f"{name} of joint {limits.names[j]} at t = {t[i]:.4g} s ({point}): {shown} is outside "
        f"the limits [{lower[j]:.6g}, {upper[j]:.6g}] {unit} (the URDF's <limit>, narrowed by "
        "the configured limits)")
