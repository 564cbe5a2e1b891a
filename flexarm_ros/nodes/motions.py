"""Motions from text and files: goals (YAML/JSON mappings) and the planner's motion parameters.

A motion mapping is the layout of ``config/motions/*.yaml`` (angles in degrees), parsed by
:func:`flexarm_ros.description.motion.parse_motion`. No ROS here.

Everything read here may come from any process on the ROS domain, so it is bounded before it is
parsed (:class:`InputBounds`, each bound a node parameter) and refused with one short line:

* goal text: at most ``max_bytes`` UTF-8 bytes; text that is not valid UTF-8 (the replacement
  character U+FFFD that the middleware substitutes) is refused;
* nesting: at most ``max_depth`` levels of sequences/mappings, checked on a bracket count and on
  the YAML event stream *before* anything is built (no recursion, so ``[`` x 20000 is refused in
  milliseconds instead of raising RecursionError), and at most ``max_aliases`` YAML aliases
  (``*name``), so an alias bomb ("billion laughs") is refused before it is expanded;
* durations: ``duration`` and ``simulated_time`` at most :data:`MAX_DURATION_S`, the range of
  the planner's ``duration`` parameter;
* files (``motion_file``): regular files only (``/dev/zero``, a FIFO or a directory is refused
  without reading), at most ``max_file_bytes`` read.

Reasons quote at most :data:`QUOTE_CHARS` characters of the offending text (:func:`quote`).
"""

from __future__ import annotations

import math
import os
import stat
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from flexarm_ros.description.motion import DRIVES, Motion, parse_motion
from flexarm_ros.description.paths import shipped
from flexarm_ros.errors import ConfigError

MAX_DURATION_S = 1e4
"""Longest motion time t_k (and simulated time) a goal or the parameters may ask for, s."""

QUOTE_CHARS = 200
"""Characters of an offending value quoted in a refusal."""

_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml when PyYAML has it (fast)
_OPEN = (yaml.SequenceStartEvent, yaml.MappingStartEvent)
_CLOSE = (yaml.SequenceEndEvent, yaml.MappingEndEvent)


@dataclass(frozen=True)
class InputBounds:
    """Limits on goal text and motion files (see the module docstring)."""

    max_bytes: int = 65536
    max_depth: int = 16
    max_aliases: int = 8
    max_file_bytes: int = 1 << 20


def quote(text: str, limit: int = QUOTE_CHARS) -> str:
    """``text`` cut to ``limit`` characters, marking the cut with the full length."""
    if len(text) <= limit:
        return text
    return f"{text[:limit]}... ({len(text)} characters)"


def load_mapping(text: str, where: str, bounds: InputBounds = InputBounds()) -> dict[str, Any]:
    """Parse YAML or JSON ``text`` holding one mapping, within ``bounds``; raises
    :class:`ConfigError` with a one-line reason naming ``where``."""
    size = len(text.encode("utf-8", "surrogatepass"))
    if size > bounds.max_bytes:
        raise ConfigError(f"{where}: {size} bytes exceeds the limit of {bounds.max_bytes} "
                          "(max_goal_bytes); a motion mapping is a few hundred bytes")
    if "\ufffd" in text:
        raise ConfigError(f"{where}: not valid UTF-8 text (at character {text.index(chr(0xFFFD))}); "
                          "send the motion mapping as UTF-8")
    depth = deepest = 0
    for c in text:  # cheap upper bound of the flow nesting (brackets in quotes count too)
        if c in "[{":
            depth += 1
            if depth > bounds.max_depth:
                raise _too_deep(where, bounds)
        elif c in "]}":
            depth = max(depth - 1, 0)
    aliases = 0
    try:
        for event in yaml.parse(text, Loader=_LOADER):
            if isinstance(event, _OPEN):
                deepest += 1
                if deepest > bounds.max_depth:
                    raise _too_deep(where, bounds)
            elif isinstance(event, _CLOSE):
                deepest -= 1
            elif isinstance(event, yaml.AliasEvent):
                aliases += 1
                if aliases > bounds.max_aliases:
                    raise ConfigError(
                        f"{where}: more than {bounds.max_aliases} YAML aliases (max_goal_aliases); "
                        "write the values out")
        data = yaml.load(text, Loader=_LOADER)  # a safe loader; bounded above
    except yaml.YAMLError as exc:
        raise ConfigError(f"{where}: not valid YAML/JSON ({quote(str(exc))})".replace("\n", " ")) \
            from None
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a motion mapping (duration, drives, ...), got "
                          f"{type(data).__name__}")
    return data


def _too_deep(where: str, bounds: InputBounds) -> ConfigError:
    return ConfigError(f"{where}: nested deeper than {bounds.max_depth} levels (max_goal_depth); "
                       "a motion mapping needs 3")


def read_text_file(path: Path, where: str, max_bytes: int) -> str:
    """The text of a regular file of at most ``max_bytes`` bytes; anything else is refused with
    a :class:`ConfigError` (without reading a device or a FIFO)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read {str(path)!r} ({exc.strerror})") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise ConfigError(f"{where}: {str(path)!r} is not a regular file; give a YAML file")
    with os.fdopen(fd, "rb") as f:
        try:
            data = f.read(max_bytes + 1)
        except OSError as exc:
            raise ConfigError(f"{where}: cannot read {str(path)!r} ({exc.strerror})") from None
    if len(data) > max_bytes:
        raise ConfigError(f"{where}: {str(path)!r} is larger than {max_bytes} bytes "
                          "(max_file_bytes); a motion file is a few hundred bytes")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{where}: {str(path)!r} is not UTF-8 text (byte {exc.start})") from None


def bounded_motion(data: dict[str, Any], where: str, drives: tuple[str, ...] = DRIVES,
                   prismatic: tuple[str, ...] = ()) -> Motion:
    """:func:`parse_motion` for the robot's ``drives`` (URDF joint names; ``prismatic`` ones in
    metres; default: the paper arm's) with the durations within :data:`MAX_DURATION_S`."""
    motion = parse_motion(data, where=where, drives=drives, prismatic=prismatic)
    for name in ("duration", "simulated_time"):
        value = getattr(motion, name)
        if value > MAX_DURATION_S:
            raise ConfigError(f"{where}.{name}: {value:g} s exceeds {MAX_DURATION_S:g} s, the "
                              "longest motion planned; split the motion")
    return motion


def motion_from_text(text: str, bounds: InputBounds = InputBounds(),
                     drives: tuple[str, ...] = DRIVES, prismatic: tuple[str, ...] = (),
                     ) -> tuple[Motion, str]:
    """A motion of the robot's ``drives`` from YAML or JSON text holding a mapping as in
    ``config/motions/*.yaml`` (angles in degrees), and its label. Raises :class:`ConfigError`
    naming the bad field."""
    data = load_mapping(text, "goal", bounds)
    motion = bounded_motion(data, "goal", drives, prismatic)
    return motion, motion_label(data, motion)


def motion_label(data: Mapping[str, Any] | None, motion: Motion) -> str:
    """A short human label of a motion: its ``description``, or the drives that move."""
    if data and isinstance(data.get("description"), str):
        return quote(data["description"])
    moving = [f"{d} {math.degrees(s.start):g}->{math.degrees(s.end):g} deg"
              for d, s in motion.drives.items() if s.end is not None and s.end != s.start]
    return (", ".join(moving) or "hold") + f" in {motion.duration:g} s"


def motion_from(values: Mapping[str, Any], bounds: InputBounds = InputBounds(),
                drives: tuple[str, ...] = DRIVES, prismatic: tuple[str, ...] = (),
                ) -> tuple[Motion, str]:
    """The motion of ``motion_file`` for the robot's ``drives``, or (if "", the paper arm only)
    the paper's motion with the inline parameters ``theta{1,2}_{start,end}_deg`` and
    ``duration`` (cycloidal drives, theta3 = 0, theta4 = (0, 135, 0) deg). Returns the motion
    and a label for logs."""
    path = values["motion_file"]
    if path:
        p = shipped(path, "motions", "motion_file")
        text = read_text_file(p, "motion_file", bounds.max_file_bytes)
        data = load_mapping(text, f"motion_file({p.name})",
                            InputBounds(bounds.max_file_bytes, bounds.max_depth, bounds.max_aliases,
                                        bounds.max_file_bytes))
        motion = bounded_motion(data, f"motion_file({p.name})", drives, prismatic)
        return motion, f"{p.name}: {motion_label(data, motion)}"
    if tuple(drives) != DRIVES:
        raise ConfigError(f"motion_file: '' plans the paper arm's motion (theta1/theta2 "
                          f"parameters); give a motion file for this robot's drives {list(drives)}")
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
    motion = bounded_motion(data, "motion parameters")
    return motion, motion_label(None, motion)
