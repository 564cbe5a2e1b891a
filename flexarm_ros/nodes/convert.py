"""Translation between ROS 2 messages/parameters and the core, and validation of what comes in.

Nothing here computes physics: the core (``flexarm_ros.config``, ``flexarm_ros.model``,
``flexarm_ros.planner``) does; this module only maps between its objects and ROS types.

Incoming ``trajectory_msgs/JointTrajectory`` messages (:func:`msg_to_trajectory`) are accepted
like ``joint_trajectory_controller`` accepts them, with these rules:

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

import json
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock
from scipy.interpolate import CubicSpline
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg
from trajectory_msgs.msg import JointTrajectoryPoint

from flexarm_ros.config import DRIVES, ConfigError, ManipulatorConfig, Motion, load_manipulator, parse_motion
from flexarm_ros.planner import PRESETS, PlanSettings
from flexarm_ros.planner.trajectory import (
    JOINT_NAMES,
    JointTrajectory,
    Limits,
    TrajectoryError,
    sample,
    validate,
)

NS_PER_S = 1_000_000_000


# --------------------------------------------------------------------------------------------
# Times
# --------------------------------------------------------------------------------------------
def duration_to_seconds(d: Duration) -> float:
    """``builtin_interfaces/Duration`` -> seconds."""
    return d.sec + d.nanosec * 1e-9


def seconds_to_duration(t: float) -> Duration:
    """Seconds (>= 0) -> ``builtin_interfaces/Duration``, rounded to the nanosecond."""
    sec, nsec = divmod(round(t * NS_PER_S), NS_PER_S)
    return Duration(sec=int(sec), nanosec=int(nsec))


def seconds_to_time(t: float) -> Time:
    """Seconds since the clock's epoch (>= 0) -> ``builtin_interfaces/Time``."""
    sec, nsec = divmod(round(t * NS_PER_S), NS_PER_S)
    return Time(sec=int(sec), nanosec=int(nsec))


def time_to_seconds(t: Time) -> float:
    """``builtin_interfaces/Time`` -> seconds."""
    return t.sec + t.nanosec * 1e-9


# --------------------------------------------------------------------------------------------
# JointTrajectory: core -> message
# --------------------------------------------------------------------------------------------
def trajectory_to_msg(traj: JointTrajectory) -> JointTrajectoryMsg:
    """The core trajectory as a message: header.stamp zero ("start on receipt"), the six joint
    names, and per sample positions, velocities, accelerations and effort (the feedforward drive
    moments M, N m) at strictly increasing ``time_from_start``."""
    msg = JointTrajectoryMsg()
    msg.joint_names = list(traj.joint_names)
    points = []
    for k in range(len(traj.t)):
        points.append(JointTrajectoryPoint(
            positions=traj.positions[k].tolist(),
            velocities=traj.velocities[k].tolist(),
            accelerations=traj.accelerations[k].tolist(),
            effort=traj.efforts[k].tolist(),
            time_from_start=seconds_to_duration(float(traj.t[k])),
        ))
    msg.points = points
    return msg


# --------------------------------------------------------------------------------------------
# JointTrajectory: message -> core, with validation
# --------------------------------------------------------------------------------------------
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
    t = np.array([duration_to_seconds(p.time_from_start) for p in points])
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


# --------------------------------------------------------------------------------------------
# States out
# --------------------------------------------------------------------------------------------
def joint_state_msg(stamp: Time, names: Sequence[str], position: np.ndarray, velocity: np.ndarray,
                    effort: np.ndarray) -> JointState:
    """``sensor_msgs/JointState`` with the given arrays (rad, rad/s, N m)."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = np.asarray(position, dtype=float).tolist()
    msg.velocity = np.asarray(velocity, dtype=float).tolist()
    msg.effort = np.asarray(effort, dtype=float).tolist()
    return msg


def pose_msg(stamp: Time, frame_id: str, point: np.ndarray) -> PoseStamped:
    """``geometry_msgs/PoseStamped`` at ``point`` (m) with identity orientation."""
    msg = PoseStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in point)
    msg.pose.orientation.w = 1.0
    return msg


def vector_msg(stamp: Time, frame_id: str, vector: np.ndarray) -> Vector3Stamped:
    """``geometry_msgs/Vector3Stamped`` of ``vector`` (m)."""
    msg = Vector3Stamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.vector.x, msg.vector.y, msg.vector.z = (float(v) for v in vector)
    return msg


def clock_msg(stamp: Time) -> Clock:
    """``rosgraph_msgs/Clock`` at ``stamp``."""
    return Clock(clock=stamp)


def to_json(data: Any) -> str:
    """Strict JSON (no NaN/Infinity: non-finite numbers become null; numpy values plain)."""
    def clean(v: Any) -> Any:
        if isinstance(v, Mapping):
            return {str(k): clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple, np.ndarray)):
            return [clean(x) for x in v]
        if isinstance(v, (bool, np.bool_)):
            return bool(v)
        if isinstance(v, (int, np.integer)):
            return int(v)
        if isinstance(v, (float, np.floating)):
            return float(v) if math.isfinite(v) else None
        return v
    return json.dumps(clean(data), allow_nan=False)


# --------------------------------------------------------------------------------------------
# Goals: motion mappings as text
# --------------------------------------------------------------------------------------------
def motion_from_text(text: str) -> tuple[Motion, str]:
    """A motion from YAML or JSON text holding a mapping as in ``config/motions/*.yaml``
    (angles in degrees), and its label. Raises :class:`ConfigError` naming the bad field."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"goal: not valid YAML/JSON ({exc})".replace("\n", " ")) from None
    if not isinstance(data, dict):
        raise ConfigError(
            f"goal: expected a motion mapping (duration, drives, ...), got {type(data).__name__}")
    motion = parse_motion(data, where="goal")
    return motion, motion_label(data, motion)


def motion_label(data: Mapping[str, Any] | None, motion: Motion) -> str:
    """A short human label of a motion: its ``description``, or the drives that move."""
    if data and isinstance(data.get("description"), str):
        return data["description"]
    moving = [f"{d} {math.degrees(s.start):g}->{math.degrees(s.end):g} deg"
              for d, s in motion.drives.items() if s.end is not None and s.end != s.start]
    return (", ".join(moving) or "hold") + f" in {motion.duration:g} s"


# --------------------------------------------------------------------------------------------
# Parameters -> core objects
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Param:
    """A node parameter: name, default (its type is the parameter's), description, optional
    inclusive range, and whether it can change after start."""

    name: str
    default: Any
    description: str
    read_only: bool = False
    low: float | None = None
    high: float | None = None


def declare(node: Node, params: Sequence[Param]) -> None:
    """Declare ``params`` on ``node`` with descriptors (description, range, read_only)."""
    for p in params:
        d = ParameterDescriptor(name=p.name, description=p.description, read_only=p.read_only)
        if p.low is not None and p.high is not None:
            if isinstance(p.default, int) and not isinstance(p.default, bool):
                d.integer_range = [IntegerRange(from_value=int(p.low), to_value=int(p.high), step=1)]
            else:
                d.floating_point_range = [FloatingPointRange(from_value=float(p.low),
                                                             to_value=float(p.high), step=0.0)]
        node.declare_parameter(p.name, p.default, d)


def manipulator_from(values: Mapping[str, Any]) -> ManipulatorConfig:
    """The manipulator of ``manipulator_config`` ("" = shipped) with ``n`` (-1 = the file's) and
    ``variant`` ("" = the file's)."""
    path = values["manipulator_config"] or None
    cfg = load_manipulator(Path(path).expanduser() if path else None)
    changes: dict[str, Any] = {}
    if values["n"] >= 0:
        changes["n"] = int(values["n"])
    if values["variant"]:
        changes["variant"] = values["variant"]
    return cfg.with_flexible(**changes) if changes else cfg


def limits_from(max_velocity: float, max_acceleration: float) -> Limits:
    """Uniform drive limits; 0 (or less) means unlimited."""
    def lim(v: float) -> float:
        return float(v) if v > 0 else math.inf
    return Limits.uniform(lim(max_velocity), lim(max_acceleration))


def motion_from(values: Mapping[str, Any]) -> tuple[Motion, str]:
    """The motion of ``motion_file``, or (if "") the paper's motion with the inline parameters
    ``theta{1,2}_{start,end}_deg`` and ``duration`` (cycloidal drives, theta3 = 0,
    theta4 = (0, 135, 0) deg). Returns the motion and a label for logs."""
    path = values["motion_file"]
    if path:
        p = Path(path).expanduser()
        try:
            data = yaml.safe_load(p.read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise ConfigError(f"motion_file: cannot read {str(p)!r} ({exc})") from None
        if not isinstance(data, dict):
            raise ConfigError(f"motion_file: {p} must hold a motion mapping")
        motion = parse_motion(data, where=f"motion_file({p.name})")
        return motion, f"{p.name}: {motion_label(data, motion)}"
    data = {
        "duration": values["duration"],
        "drives": {
            "theta1": {"law": "cycloidal", "start": values["theta1_start_deg"],
                       "end": values["theta1_end_deg"]},
            "theta2": {"law": "cycloidal", "start": values["theta2_start_deg"],
                       "end": values["theta2_end_deg"]},
            "theta3": 0.0, "theta4x": 0.0, "theta4y": 135.0, "theta4z": 0.0,
        },
    }
    motion = parse_motion(data, where="motion parameters")
    return motion, motion_label(None, motion)


def settings_from(values: Mapping[str, Any]) -> PlanSettings:
    """``PRESETS[preset]`` with the overrides that are set (``method`` "", ``knots`` 0,
    ``max_evaluations`` 0, ``sample_rate`` 0 and drive limits 0 keep the preset's)."""
    preset = values["preset"]
    if preset not in PRESETS:
        raise ConfigError(f"preset: {preset!r} is not one of {sorted(PRESETS)}")
    base = PRESETS[preset].limits
    vmax, amax = values["max_velocity"], values["max_acceleration"]
    changes: dict[str, Any] = {"limits": Limits(
        (float(vmax),) * len(DRIVES) if vmax > 0 else base.velocity,
        (float(amax),) * len(DRIVES) if amax > 0 else base.acceleration)}
    if values["method"]:
        changes["method"] = values["method"]
    if values["knots"] > 0:
        changes["knots"] = int(values["knots"])
    if values["max_evaluations"] > 0:
        changes["max_evaluations"] = int(values["max_evaluations"])
    if values["sample_rate"] > 0:
        changes["sample_rate"] = float(values["sample_rate"])
    return replace(PRESETS[preset], **changes)


def radians_from_deg_list(values: Sequence[float], name: str) -> np.ndarray:
    """Six drive angles given in degrees (a ``*_deg`` parameter) -> radians, DRIVES order."""
    a = np.asarray(list(values), dtype=float)
    if a.shape != (len(DRIVES),) or not np.all(np.isfinite(a)):
        raise ConfigError(f"{name}: give {len(DRIVES)} finite angles in degrees for {list(DRIVES)}")
    return np.radians(a)


def wants_help(args: Sequence[str] | None) -> bool:
    """True if the command line (``sys.argv`` when None; ROS arguments aside) asks for help."""
    argv = list(sys.argv if args is None else args)
    try:
        rest = remove_ros_args(argv)[1:]
    except Exception:  # malformed ROS arguments: rclpy.init() will report them
        rest = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    return any(a in ("-h", "--help") for a in rest)


def parameter_help(executable: str, summary: str, params: Sequence[Param]) -> str:
    """Usage text listing the parameters with type, default and description."""
    lines = [f"usage: ros2 run flexarm_ros {executable} [--ros-args [--params-file FILE] "
             "[-p NAME:=VALUE ...]]", "", summary.replace("``", ""), "", "parameters:"]
    for p in params:
        kind = type(p.default).__name__
        ro = ", read-only" if p.read_only else ""
        lines.append(f"  {p.name} ({kind}{ro}, default {p.default!r}): {p.description}")
    return "\n".join(lines)
