"""Motions of the arm (eq. 6): one drive function per drive, by URDF joint name, as in
``config/motions/*.yaml``. **Angles in degrees** in the files (the only place degrees appear,
converted to radians on load; a prismatic drive's positions in metres), times in seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from flexarm_ros.description.fields import Fields, key_names, read_yaml
from flexarm_ros.description.paths import default_config_dir
from flexarm_ros.description.spec import Payload, default_drives, parse_payload
from flexarm_ros.errors import ConfigError


def __getattr__(name: str) -> Any:
    """``DRIVES``: the default robot's drives (the paper arm's six of eq. (4), as its spec lists
    them), read from its files when first asked for; the default drives of
    :func:`parse_motion`. Everything above the model takes the drives of the robot at hand from
    ``RfeModel.drive_names``."""
    if name == "DRIVES":
        return default_drives()[0]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


LAWS: tuple[str, ...] = ("cycloidal", "trapezoidal", "quintic", "bang_bang", "constant", "table",
                         "spin_up")


@dataclass(frozen=True)
class DriveSpec:
    """Drive function alpha^(i)(t) of one drive (eq. 6), angles in radians.

    ``law`` is one of :data:`LAWS`; ``start``/``end`` are the angles before and after the move,
    which lasts ``duration`` seconds from ``t0``. ``table`` laws give ``samples`` (t, angle) instead.
    ``spin_up`` ramps the rate from 0 to ``speed`` (rad/s) in ``duration`` and keeps it (no end).
    For a prismatic drive "angle" reads "position" (m), and the YAML gives metres, not degrees.
    """

    law: str = "constant"
    start: float = 0.0
    end: float | None = None
    t0: float = 0.0
    duration: float | None = None
    samples: tuple[tuple[float, float], ...] = ()
    speed: float | None = None


@dataclass(frozen=True)
class Motion:
    """A motion of the arm: one drive function per drive (by URDF joint name), the motion time
    t_k and the total simulated time (>= t_k, to watch the residual vibration)."""

    duration: float
    drives: dict[str, DriveSpec]
    simulated_time: float
    payload: Payload | None = None  # carried during this motion (None: the spec's)


def paper_motion(theta1_end_deg: float = 90.0) -> Motion:
    """The motion of section 2 (``config/motions/paper_90.yaml``: t = 5 s, theta1 0 -> 90 deg,
    theta2 45 -> 50 deg, cycloidal drives, fig. 4) with theta1 ending at ``theta1_end_deg``
    (180 gives section 3's second case, ``paper_180.yaml``)."""
    motion = load_motion()
    theta1 = replace(motion.drives["theta1"], end=math.radians(theta1_end_deg))
    return replace(motion, drives={**motion.drives, "theta1": theta1})


# --------------------------------------------------------------------------------------------


def _drive(data: Any, path: str, duration: float, linear: bool = False) -> DriveSpec:
    """One drive function; angles in degrees (``linear``: a prismatic drive, metres)."""
    to_si = (lambda v: v) if linear else math.radians
    if isinstance(data, (int, float)) and not isinstance(data, bool):
        data = {"start": data}
    f = Fields(data, path, ("law", "start", "end", "t0", "duration", "samples", "speed"))
    law = f.choice("law", "table" if f.has("samples") else
                   ("cycloidal" if f.has("end") else "constant"), LAWS)
    if law == "table":
        samples = f.data.get("samples")
        if (not isinstance(samples, list) or len(samples) < 2
                or not all(isinstance(s, (list, tuple)) and len(s) == 2 for s in samples)):
            raise ConfigError(f"{path}.samples: give a list of at least two [t_s, angle_deg] pairs")
        try:
            pts = tuple((float(t), to_si(float(a))) for t, a in samples)
        except (TypeError, ValueError, OverflowError) as exc:
            raise ConfigError(f"{path}.samples: entries must be finite numbers ({exc})") from exc
        ts = [t for t, _ in pts]
        if any(b <= a for a, b in zip(ts, ts[1:])) or not all(map(math.isfinite, ts)):
            raise ConfigError(f"{path}.samples: times must be finite and strictly increasing")
        return DriveSpec("table", pts[0][1], pts[-1][1], samples=pts)
    start = to_si(f.number("start", 0.0))
    if law == "constant":
        if f.has("end"):
            raise ConfigError(f"{path}.end: a constant drive has no end angle; use law: cycloidal")
        return DriveSpec("constant", start)
    t0 = f.number("t0", 0.0, nonneg=True)
    dur = f.number("duration", duration, positive=True)
    if law == "spin_up":
        if f.has("end"):
            raise ConfigError(f"{path}.end: a spin_up drive has no end angle; give speed (deg/s)")
        return DriveSpec(law, start, None, t0, dur, speed=to_si(f.number("speed")))
    end = to_si(f.number("end"))
    return DriveSpec(law, start, end, t0, dur)


def parse_motion(data: dict[str, Any], where: str = "motion",
                 drives: tuple[str, ...] | None = None, prismatic: tuple[str, ...] = ()) -> Motion:
    """Build a :class:`Motion` from a mapping as found in ``config/motions/*.yaml`` for a robot
    whose drives (URDF joint names) are ``drives`` (None: the default robot's, read from its
    spec, with its prismatic drives); a drive the mapping does not name holds 0. Values of the
    ``prismatic`` drives are metres, not degrees."""
    if drives is None:
        drives, prismatic = default_drives()
    f = Fields(data, where, ("duration", "simulated_time", "drives", "description", "payload"), top=True)
    duration = f.number("duration", positive=True)
    sim = f.number("simulated_time", duration, positive=True)
    if sim < duration:
        raise ConfigError(f"{where}.simulated_time: {sim} must be >= duration ({duration})")
    names = tuple(drives)
    given = f.data.get("drives")
    if not isinstance(given, dict):
        raise ConfigError(f"{where}.drives: give a mapping drive -> drive function, drives "
                          f"{list(names)}")
    key_names(given, f"{where}.drives")
    unknown = sorted(set(given) - set(names))
    if unknown:
        raise ConfigError(f"{where}.drives: unknown drive(s) {unknown}; the drives are {list(names)}")
    specs = {d: _drive(given.get(d, 0.0), f"{where}.drives.{d}", duration, d in prismatic)
             for d in names}
    payload = parse_payload(f.sub("payload"), f"{where}.payload") if f.has("payload") else None
    return Motion(duration=duration, drives=specs, simulated_time=sim, payload=payload)


def load_motion(path: str | Path | None = None, drives: tuple[str, ...] | None = None,
                prismatic: tuple[str, ...] = ()) -> Motion:
    """Load a motion YAML (default: the paper's 90 deg motion, ``config/motions/paper_90.yaml``)
    for the drives ``drives`` (``prismatic`` ones in metres; None: the default robot's)."""
    p = path or default_config_dir() / "motions" / "paper_90.yaml"
    return parse_motion(read_yaml(p, "motion file"), where=f"motion({Path(p).name})", drives=drives,
                        prismatic=prismatic)
