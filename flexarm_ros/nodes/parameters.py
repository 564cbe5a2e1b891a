"""Node parameters: declaration with descriptors, ``--help`` text, and parameters -> core objects.

Each node lists its parameters once as :class:`Param` tuples; :func:`declare` declares them with
their description, range and read-only flag, :func:`parameter_help` prints them for ``--help``
(without starting ROS), and the ``*_from`` functions build the core's objects from the values.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.utilities import remove_ros_args

from flexarm_ros.description.limits import DriveLimits
from flexarm_ros.description.motion import load_motion
from flexarm_ros.description.paths import default_motion_file
from flexarm_ros.description.spec import ManipulatorConfig, load_manipulator
from flexarm_ros.errors import ConfigError
from flexarm_ros.model.drives import drive_arrays
from flexarm_ros.planner import PlanSettings
from flexarm_ros.planner.settings import settings_with_overrides
from flexarm_ros.trajectory import Limits

LEARNED_METHODS = ("learned", "learned+refine")
"""Planner methods that answer with the learned planner of ``learned_model``."""


@dataclass(frozen=True)
class Param:
    """A node parameter: name, default (its type is the parameter's; an empty list default
    accepts a list of any number type), description, optional inclusive range, and whether it
    can change after start."""

    name: str
    default: Any
    description: str
    read_only: bool = False
    low: float | None = None
    high: float | None = None


def declare(node: Node, params: Sequence[Param]) -> None:
    """Declare ``params`` on ``node`` with descriptors (description, range, read_only)."""
    for p in params:
        d = ParameterDescriptor(name=p.name, description=p.description, read_only=p.read_only,
                                dynamic_typing=isinstance(p.default, list) and not p.default)
        if p.low is not None and p.high is not None:
            if isinstance(p.default, int) and not isinstance(p.default, bool):
                d.integer_range = [IntegerRange(from_value=int(p.low), to_value=int(p.high), step=1)]
            else:
                d.floating_point_range = [FloatingPointRange(from_value=float(p.low),
                                                             to_value=float(p.high), step=0.0)]
        node.declare_parameter(p.name, p.default, d)


def manipulator_from(values: Mapping[str, Any]) -> ManipulatorConfig:
    """The manipulator of ``manipulator_config`` ("" = shipped) and ``robot_description`` (the
    URDF text as robot_state_publisher takes it; "" = the spec's URDF) with ``n`` (-1 = the
    file's) and ``variant`` ("" = the file's)."""
    path = values["manipulator_config"] or None
    cfg = load_manipulator(Path(path).expanduser() if path else None,
                           urdf=values.get("robot_description") or None)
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


def set_value(values: Mapping[str, Any], key: str) -> Any:
    """A numeric parameter's value, or None where the parameter says "keep the preset's" (0 or
    less: the node parameters cannot be unset)."""
    return values[key] if values[key] > 0 else None


def settings_from(values: Mapping[str, Any], base: PlanSettings | None = None) -> PlanSettings:
    """``PRESETS[preset]`` (or ``base``) with the overrides that are set (``method`` "",
    ``knots`` 0, ``max_evaluations`` 0, ``sample_rate`` 0 and drive limits 0 keep the preset's;
    a learned method plans with the model's settings)."""
    method = values["method"] if values["method"] not in LEARNED_METHODS else None
    return settings_with_overrides(base or values["preset"], {
        "method": method, **{k: set_value(values, k) for k in (
            "knots", "max_evaluations", "sample_rate", "max_velocity", "max_acceleration")}})


def drive_positions(values: Sequence[float] | None, name: str, drives: Sequence[str],
                    prismatic: Sequence[str] = (), *, single: bool = False) -> np.ndarray:
    """Drive positions given at the edge (a ``*_deg`` parameter: degrees, metres for a prismatic
    drive) -> SI (rad, m), one per drive of ``drives`` (the model's drive order). ``single``:
    one value may stand for every drive. Raises :class:`ConfigError` naming the parameter and
    the joints it expects."""
    try:
        a = np.asarray([float(v) for v in (values or [])], dtype=float)
    except (TypeError, ValueError):
        a = np.full(0, np.nan)
    if a.shape not in ((len(drives),),) + (((1,),) if single else ()) or not np.all(np.isfinite(a)):
        one = "one value for every drive or " if single else ""
        raise ConfigError(f"{name}: {list(values or [])!r}: give {one}{len(drives)} finite values "
                          f"(deg; m for a prismatic drive) for the joints {list(drives)}")
    a = np.broadcast_to(a, (len(drives),)).copy()
    revolute = np.array([d not in prismatic for d in drives])
    a[revolute] = np.radians(a[revolute])
    return a


def initial_positions(values: Mapping[str, Any], model: Any) -> np.ndarray:
    """The drive positions (SI) the simulated arm rests at before the first trajectory: the
    parameter ``initial_positions_deg``, or the start of the robot's default motion, or zero."""
    drives, prismatic = tuple(model.drive_names), model.prismatic_drives
    if values["initial_positions_deg"]:
        return drive_positions(values["initial_positions_deg"], "initial_positions_deg",
                               drives, prismatic)
    path = default_motion_file(values["manipulator_config"] or None)
    if path is None:
        return np.zeros(len(drives))
    motion = load_motion(path, drives=drives, prismatic=prismatic)
    return drive_arrays(motion, np.zeros(1), drives)[0][0]


def position_limits(values: Mapping[str, Any], urdf: DriveLimits) -> DriveLimits:
    """The drives' URDF limits ``urdf`` (``model.limits``) with the position range narrowed by
    ``position_min_deg`` / ``position_max_deg``; raises ConfigError naming the parameter."""
    drives, prismatic = urdf.names, urdf.prismatic
    low = drive_positions(values["position_min_deg"], "position_min_deg", drives, prismatic,
                          single=True)
    high = drive_positions(values["position_max_deg"], "position_max_deg", drives, prismatic,
                           single=True)
    if np.any(low > high):
        raise ConfigError("position_min_deg: each lower limit must be <= its upper limit "
                          "in position_max_deg")
    return urdf.narrowed(low, high)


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
