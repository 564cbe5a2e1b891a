"""Motions from text and files: goals (YAML/JSON mappings) and the planner's motion parameters.

A motion mapping is the layout of ``config/motions/*.yaml`` (angles in degrees), parsed by
:func:`flexarm_ros.config.parse_motion`. No ROS here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from flexarm_ros.config import ConfigError, Motion, parse_motion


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
