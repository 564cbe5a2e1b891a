"""ROS 2 messages <-> the core's objects: times, trajectories out, states out, JSON payloads.

Nothing here computes physics or decides anything: it maps the core's arrays (SI units, drives in
the model's ``drive_names`` order, named by the trajectory's ``joint_names``) onto
``builtin_interfaces``, ``trajectory_msgs``, ``sensor_msgs``,
``geometry_msgs`` and ``rosgraph_msgs`` messages. Incoming trajectories are read (and checked) by
:mod:`flexarm_ros.execution.validation`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg
from trajectory_msgs.msg import JointTrajectoryPoint

from flexarm_ros.trajectory import JointTrajectory

NS_PER_S = 1_000_000_000


# --------------------------------------------------------------------------------------------
# Times
# --------------------------------------------------------------------------------------------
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
def trajectory_to_msg(traj: JointTrajectory, *, kinematics: bool = True,
                      effort: bool = True) -> JointTrajectoryMsg:
    """The core trajectory as a message: header.stamp zero ("start on receipt"), the six joint
    names, and per sample at strictly increasing ``time_from_start`` the positions, velocities
    and accelerations (``kinematics``) and the effort (``effort``: the feedforward drive
    moments M, N m). A field left out is empty in every point, as
    ``joint_trajectory_controller`` expects of fields its command interfaces do not use."""
    msg = JointTrajectoryMsg()
    msg.joint_names = list(traj.joint_names)
    points = []
    for k in range(len(traj.t)):
        point = JointTrajectoryPoint(time_from_start=seconds_to_duration(float(traj.t[k])))
        if kinematics:
            point.positions = traj.positions[k].tolist()
            point.velocities = traj.velocities[k].tolist()
            point.accelerations = traj.accelerations[k].tolist()
        if effort:
            point.effort = traj.efforts[k].tolist()
        points.append(point)
    msg.points = points
    return msg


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
    """The one JSON writer of the nodes (summaries, rejections, parameter snapshots): strict
    JSON, which has no NaN or infinity, so a non-finite number becomes ``null`` ("no value",
    as a figure that could not be computed); numpy values and ``array.array`` (rclpy's
    parameter arrays) become plain numbers and lists, mapping keys strings, anything else
    JSON cannot hold its ``str()``."""
    def clean(v: Any) -> Any:
        if isinstance(v, Mapping):
            return {str(k): clean(x) for k, x in v.items()}
        if isinstance(v, (bool, np.bool_)):
            return bool(v)
        if isinstance(v, (int, np.integer)):
            return int(v)
        if isinstance(v, (float, np.floating)):
            return float(v) if math.isfinite(v) else None
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        if hasattr(v, "tolist"):  # numpy arrays, array.array
            return clean(v.tolist())
        return v
    return json.dumps(clean(data), allow_nan=False, default=str)
