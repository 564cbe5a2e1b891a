"""The motion family of a robot's trajectory library and learned planner, as data.

A family is a base motion (the robot's ``motion:`` file, or the one the family file names) in
which some drives, the *varied* ones (URDF joint names), move by one law (cycloidal, fig. 4 /
eq. 6) from a start to an end angle over the motion time t_k, starting at t = 0; every other
drive keeps its function from the base motion. One motion of the family is its
:class:`MotionParameters`: the start and end of every varied drive, t_k and a payload (a point
mass at the end point P, kg, on top of the robot's own payload, which is part of the arm). A
robot declares its family in ``config/robots/<robot>/family.yaml`` (see :func:`load_family`):
which drives vary and the ranges a sampled grid draws from; nothing here names a joint of any particular arm.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from flexarm_ros.description.fields import Fields, finite_number, read_yaml
from flexarm_ros.description.motion import DriveSpec, Motion, load_motion
from flexarm_ros.description.spec import ManipulatorConfig, Payload
from flexarm_ros.errors import ConfigError

FAMILY_FILE = "family.yaml"
"""The family file of a robot directory (``config/robots/<robot>/family.yaml``)."""

LAWS = ("cycloidal", "quintic", "linear")
Range = tuple[float, float]


@dataclass(frozen=True)
class MotionParameters:
    """One motion of a family: the varied ``drives`` from ``starts`` to ``ends`` (rad, by the
    family's law over t_k = ``duration`` s), carrying ``payload`` kg at P (on top of the
    robot's own payload)."""

    drives: tuple[str, ...]
    starts: tuple[float, ...]
    ends: tuple[float, ...]
    duration: float
    payload: float = 0.0

    def values(self) -> list[float]:
        """Start and end of every varied drive in turn, then t_k and the payload (the order of
        an item's key, :func:`flexarm_ros.planner.library.item_key`)."""
        return [v for s, e in zip(self.starts, self.ends) for v in (s, e)] + [
            self.duration, self.payload]

    def degrees(self) -> dict[str, float]:
        """The parameters as a library record holds them: ``<drive>_start_deg`` and
        ``<drive>_end_deg``, ``duration_s``, ``payload_kg``."""
        out: dict[str, float] = {}
        for d, s, e in zip(self.drives, self.starts, self.ends):
            out[f"{d}_start_deg"], out[f"{d}_end_deg"] = math.degrees(s), math.degrees(e)
        return {**out, "duration_s": self.duration, "payload_kg": self.payload}

    def features(self) -> np.ndarray:
        """The learned planner's inputs (:meth:`MotionFamily.feature_names`): start and travel of
        every varied drive (deg), t_k (s), payload (kg)."""
        x = [v for s, e in zip(self.starts, self.ends)
             for v in (math.degrees(s), math.degrees(e - s))]
        return np.array(x + [self.duration, self.payload])


@dataclass(frozen=True)
class MotionFamily:
    """A robot's motion family (module docstring): the ``base`` motion, the ``varied`` drives
    moved by ``law``, and the default sampling ``ranges`` (rad, s, kg): per varied drive
    ``start`` and ``travel`` (end = start + travel) or ``end``; ``duration``; ``payload``."""

    base: Motion
    varied: tuple[str, ...]
    law: str = "cycloidal"
    ranges: dict[str, Any] | None = None
    source: str = "<family>"

    def feature_names(self) -> list[str]:
        return [n for d in self.varied for n in (f"{d}_start_deg", f"{d}_travel_deg")] + [
            "duration_s", "payload_kg"]

    def motion(self, p: MotionParameters) -> Motion:
        """The motion of parameters ``p`` (simulated time = t_k). The payload is not part of the
        motion: :func:`flexarm_ros.planner.library.item_model` puts it on the model."""
        if p.drives != self.varied:
            raise ConfigError(f"family {self.source}: parameters of drives {list(p.drives)}, "
                              f"the family varies {list(self.varied)}")
        drives = dict(self.base.drives)
        for name, start, end in zip(p.drives, p.starts, p.ends):
            drives[name] = DriveSpec(self.law, float(start), float(end), 0.0, float(p.duration))
        return replace(self.base, duration=float(p.duration),
                       simulated_time=float(p.duration), drives=drives, payload=None)

    def parameters_of(self, motion: Motion, payload: float = 0.0) -> MotionParameters:
        """The inverse of :meth:`motion`: the parameters of ``motion`` if it is one of the
        family, else :class:`ConfigError` naming the drive that is not."""
        missing = [d for d in self.varied if d not in motion.drives]
        if missing:
            raise ConfigError(f"motion.drives: {missing} missing; the family varies "
                              f"{list(self.varied)}")
        p = MotionParameters(self.varied,
                             tuple(motion.drives[d].start for d in self.varied),
                             tuple(motion.drives[d].end or 0.0 for d in self.varied),
                             motion.duration, payload)
        expected = self.motion(p)
        for name, spec in motion.drives.items():
            if spec != expected.drives.get(name):
                raise ConfigError(
                    f"motion.drives.{name}: {spec.law} from {math.degrees(spec.start):g} deg is "
                    f"not of the learned planner's family ({self.law} {list(self.varied)} from "
                    f"t = 0 over the motion time, the other drives as in {self.source}); plan it "
                    "with --method least-squares")
        return p

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON data (a library's header, a learned model's meta)."""
        return {"varied": list(self.varied), "law": self.law, "source": self.source,
                "base": {"duration": self.base.duration,
                         "simulated_time": self.base.simulated_time,
                         "drives": {k: asdict(v) for k, v in self.base.drives.items()}}}

    def fingerprint(self) -> str:
        data = self.to_dict()
        data.pop("source")
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def family_from_dict(data: dict[str, Any], where: str = "family") -> MotionFamily:
    """The inverse of :meth:`MotionFamily.to_dict`; one :class:`ConfigError` line for data that
    is not a family."""
    try:
        base = data["base"]
        drives = {str(k): DriveSpec(**{**v, "samples": tuple(tuple(s) for s in v["samples"])})
                  for k, v in base["drives"].items()}
        motion = Motion(float(base["duration"]), drives, float(base["simulated_time"]))
        varied = tuple(str(d) for d in data["varied"])
        law = str(data["law"])
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ConfigError(f"{where}: not a motion family ({type(exc).__name__}: {exc}); "
                          "re-plan the library with flexarm batch") from None
    if law not in LAWS or not varied or any(d not in drives for d in varied):
        raise ConfigError(f"{where}: law {law!r} or varied drives {list(varied)} are not of "
                          f"its base motion (drives {list(drives)}, laws {list(LAWS)})")
    return MotionFamily(motion, varied, law, None, str(data.get("source", "<family>")))


def _range(f: Fields, key: str, default: Range | None = None) -> Range:
    where = f"{f.path}.{key}"
    values = f.data.get(key, list(default) if default is not None else None)
    if not isinstance(values, list) or len(values) != 2:
        raise ConfigError(f"{where}: {values!r} must be a range [low, high]")
    low, high = (finite_number(values[i], f"{where}.{i}") for i in (0, 1))
    if high < low:
        raise ConfigError(f"{where}: {values!r} must have low <= high")
    return low, high


def drive_ranges(data: Any, where: str, varied: Sequence[str],
                 defaults: dict[str, Any] | None = None) -> dict[str, Any]:
    """Sampling ranges (rad, s, kg) from a mapping in degrees: ``drives: {NAME: {start: [lo, hi],
    travel: [lo, hi] | end: [lo, hi]}}``, ``duration``, ``payload``; what it leaves out is taken
    from ``defaults`` (a family's ranges)."""
    defaults = defaults or {}
    f = Fields(data or {}, where, ("drives", "duration", "payload", "count", "seed"))
    given = f.data.get("drives") or {}
    if not isinstance(given, dict) or sorted(set(given) - set(varied)):
        raise ConfigError(f"{where}.drives: {shown_keys(given)} must be a mapping of the "
                          f"family's varied drives {list(varied)}")
    out: dict[str, Any] = {}
    for d in varied:
        g = Fields(given.get(d) or {}, f"{where}.drives.{d}", ("start", "travel", "end"))
        dd = defaults.get(d, {})
        entry: dict[str, Range] = {}
        for key in ("start", "travel", "end"):
            if g.has(key):
                entry[key] = tuple(math.radians(v) for v in _range(g, key))  # type: ignore[assignment]
            elif key in dd and not ({"travel", "end"} & set(entry) and key != "start"):
                entry[key] = dd[key]
        if "start" not in entry or ("travel" in entry) == ("end" in entry):
            raise ConfigError(f"{where}.drives.{d}: give start and either travel or end "
                              "(ranges [low, high] in degrees)")
        out[d] = entry
    for key, default in (("duration", defaults.get("duration")),
                         ("payload", defaults.get("payload", (0.0, 0.0)))):
        out[key] = _range(f, key, default)
    if out["duration"][0] <= 0 or out["payload"][0] < 0:
        raise ConfigError(f"{where}: duration must be > 0 s and payload >= 0 kg; got "
                          f"{out['duration']}, {out['payload']}")
    return out


def shown_keys(value: Any) -> str:
    return repr(sorted(value)) if isinstance(value, dict) else repr(value)


def load_family(robot_dir: str | Path, drives: tuple[str, ...], prismatic: tuple[str, ...] = (),
                path: str | Path | None = None) -> MotionFamily:
    """The family of the robot in ``robot_dir`` (``family.yaml`` there, or ``path``): keys
    ``motion`` (the base motion file, relative to the family file), ``law`` (default
    cycloidal), and the default sampling ranges as in :func:`drive_ranges` with ``drives``
    naming the varied drives (URDF joint names; revolute only). ``drives``/``prismatic``: the
    robot's."""
    p = Path(path) if path is not None else Path(robot_dir) / FAMILY_FILE
    if not p.is_file():
        raise ConfigError(f"family: {p} does not exist; a robot's library needs its motion "
                          f"family (see config/robots/paper_arm/{FAMILY_FILE})")
    data = read_yaml(p, "family file")
    where = f"family({p.name})"
    f = Fields(data, where, ("description", "motion", "law", "drives", "duration", "payload"))
    if not f.has("motion"):
        raise ConfigError(f"{where}.motion: missing; name the base motion file")
    motion = load_motion(p.parent / str(f.data["motion"]), drives=drives, prismatic=prismatic)
    law = f.choice("law", "cycloidal", LAWS)
    given = f.data.get("drives")
    if not isinstance(given, dict) or not given:
        raise ConfigError(f"{where}.drives: give the varied drives with their ranges")
    varied = tuple(str(d) for d in given)
    bad = [d for d in varied if d not in drives or d in prismatic]
    if bad:
        raise ConfigError(f"{where}.drives: {bad} are not revolute drives of this robot "
                          f"({[d for d in drives if d not in prismatic]})")
    ranges = drive_ranges({k: f.data[k] for k in ("drives", "duration", "payload")
                           if f.has(k)}, where, varied)
    return MotionFamily(motion, varied, law, ranges, str(p))


def sample(family: MotionFamily, ranges: dict[str, Any], count: int, seed: int,
           ) -> list[MotionParameters]:
    """``count`` motions drawn uniformly (seeded) from ``ranges`` (:func:`drive_ranges`),
    drive by drive (start, then travel or end), then t_k and payload."""
    rng = np.random.default_rng(seed)
    cols: list[np.ndarray] = []
    for d in family.varied:
        r = ranges[d]
        start = rng.uniform(*r["start"], count)
        other = rng.uniform(*(r["travel"] if "travel" in r else r["end"]), count)
        cols += [start, start + other if "travel" in r else other]
    cols += [rng.uniform(*ranges["duration"], count), rng.uniform(*ranges["payload"], count)]
    a = np.column_stack(cols)
    k = len(family.varied)
    return [MotionParameters(family.varied, tuple(float(v) for v in row[0:2 * k:2]),
                             tuple(float(v) for v in row[1:2 * k:2]), float(row[-2]),
                             float(row[-1])) for row in a]


# --------------------------------------------------------------------------------------------
# The payload axis: a point mass at P on top of the robot's own payload
# --------------------------------------------------------------------------------------------
def payload_at_p(cfg: ManipulatorConfig, mass: float) -> Payload:
    """A point mass of ``mass`` kg at the end point P (its frame, at its offset)."""
    if cfg.end_point is None or not cfg.end_point.frame:
        raise ConfigError("payload: the robot has no end point P to carry it (end_point)")
    return Payload(frame=cfg.end_point.frame, mass=float(mass),
                   com=tuple(float(v) for v in cfg.end_point.offset))


def item_payload(cfg: ManipulatorConfig, mass: float) -> Payload:
    """What a motion of the family carrying ``mass`` kg (its payload axis) carries: the robot's
    own payload (``cfg.payload``, part of the arm and of the library's base model) with a point
    mass of ``mass`` kg at P on top, lumped into one rigid body (the masses added, the centre of
    mass their weighted mean, the inertia about it by the parallel-axis theorem). Without an own
    payload: the point mass at P alone."""
    at_p = payload_at_p(cfg, mass)
    own = cfg.payload
    if own is None:
        return at_p
    if own.frame != at_p.frame:
        raise ConfigError(f"payload.frame: the robot's own payload is in {own.frame!r}, the "
                          f"library adds its point mass at P in {at_p.frame!r}; give the "
                          "robot's payload in P's frame")
    c0, p = np.array(own.com, dtype=float), np.array(at_p.com, dtype=float)
    total = own.mass + at_p.mass
    c = p if np.array_equal(c0, p) or total <= 0 else (own.mass * c0 + at_p.mass * p) / total

    def steiner(m: float, d: np.ndarray) -> np.ndarray:  # a point mass m at d from the centre
        return m * (float(d @ d) * np.eye(3) - np.outer(d, d))

    inertia = np.array(own.inertia, dtype=float) + steiner(own.mass, c0 - c) + steiner(
        at_p.mass, p - c)
    return Payload(frame=own.frame, mass=float(total), com=tuple(float(v) for v in c),
                   inertia=tuple(tuple(float(v) for v in row) for row in inertia))


def _same_payload(a: Payload, b: Payload) -> bool:
    return (a.frame == b.frame and math.isclose(a.mass, b.mass, rel_tol=1e-9, abs_tol=1e-12)
            and np.allclose(a.com, b.com, rtol=1e-9, atol=1e-12)
            and np.allclose(a.inertia, b.inertia, rtol=1e-9, atol=1e-15))


def payload_mass(cfg: ManipulatorConfig, payload: Payload | None) -> float:
    """A motion's payload (which replaces the robot's own, as :func:`flexarm_ros.model.simulate.model_for`
    runs it; None: the robot's own) as the family's payload axis: the kg of the point mass at
    P on top of the robot's own payload (:func:`item_payload`), the only kind the library and
    the learned planner know; 0 for None."""
    if payload is None:
        return 0.0
    own = 0.0 if cfg.payload is None else cfg.payload.mass
    mass = max(float(payload.mass) - own, 0.0)
    if payload.mass < own - 1e-12 or not _same_payload(payload, item_payload(cfg, mass)):
        raise ConfigError(f"payload: the robot's own payload with a point mass at P on top "
                          f"({item_payload(cfg, 0.0)!r} with more mass) is what the library and "
                          f"the learned planner know; got {payload!r}")
    return mass
