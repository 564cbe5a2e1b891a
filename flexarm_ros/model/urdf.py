"""Reading the user's URDF (urdfdom's Python parser, ``urdf_parser_py``): the parsed robot, joint
and inertial origins, URDF's roll-pitch-yaw. At the bottom of the model: the URDF of the
discretised robot is written by :mod:`flexarm_ros.model.publish`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from flexarm_ros.errors import ConfigError


def parse_urdf(text: str, source: str = "<string>"):
    """The URDF text parsed by urdfdom's Python parser (``urdf_parser_py.urdf.URDF``); unknown
    tags (gazebo, transmission) are ignored silently; a malformed URDF raises ConfigError."""
    from urdf_parser_py import urdf as _urdf
    from urdf_parser_py.xml_reflection import core

    saved = core.on_error
    core.on_error = lambda *args, **kwargs: None
    try:
        robot = _urdf.URDF.from_xml_string(text.encode() if isinstance(text, str) else text)
    except Exception as exc:  # the parser raises assorted types for bad XML/URDF
        raise ConfigError(f"{source}: not a valid URDF ({exc})") from exc
    finally:
        core.on_error = saved
    return robot


def rpy_matrix(rpy) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def matrix_rpy(R: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`rpy_matrix` (pitch in [-pi/2, pi/2])."""
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    if abs(R[2, 0]) < 1.0 - 1e-12:
        return math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])
    return math.atan2(-R[1, 2], R[1, 1]), pitch, 0.0


def joint_origin(element: Any) -> tuple[np.ndarray, np.ndarray]:
    """(rotation, position) of the ``origin`` of a parsed URDF joint or inertial (identity if
    absent)."""
    o = getattr(element, "origin", None)
    if o is None:
        return np.eye(3), np.zeros(3)
    xyz = np.array(o.xyz if o.xyz is not None else [0.0, 0.0, 0.0], float)
    return rpy_matrix(o.rpy if o.rpy is not None else [0.0, 0.0, 0.0]), xyz
