"""The drive limits of a robot, read once from its URDF: one :class:`DriveLimits` per model.

For each drive (URDF joint driven by the planner, in the model's drive order
``RfeModel.drive_names``) the URDF's ``<limit lower upper velocity effort>`` and the configured
acceleration limit (the URDF has none; MoveIt's ``joint_limits.yaml`` and the planner settings
give it). Units: rad, rad/s, rad/s^2, N m for a revolute or continuous drive; m, m/s, m/s^2, N
for a prismatic one (:meth:`DriveLimits.unit`). ``inf`` means unlimited:

* position: a ``continuous`` joint, or ``lower`` = ``upper`` = 0 (what urdfdom and
  ``urdf_parser_py`` read when both attributes are absent; a joint with no range cannot move);
* velocity, effort: an absent or non-positive attribute (a zero limit would forbid every motion);
* acceleration: not configured.

The model builds it from the URDF it has parsed (``RfeModel.limits``); every check of a
trajectory against limits (:mod:`flexarm_ros.execution.validation`) and the planners read it from
there.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from flexarm_ros.errors import ConfigError


def _array(values: Any, n: int, what: str) -> np.ndarray:
    """``values`` (one number, or one per drive) as a read-only float array of ``n``."""
    a = np.asarray(values, dtype=float).reshape(-1)
    if a.shape not in ((1,), (n,)):
        raise ConfigError(f"{what}: {a.size} values; give one, or one per drive ({n})")
    out = np.array(np.broadcast_to(a, (n,)), dtype=float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class DriveLimits:
    """Limits of the drives ``names`` (the model's drive order): arrays of one value per drive.

    ``lower``/``upper`` positions (rad; m), ``velocity`` (rad/s; m/s), ``acceleration``
    (rad/s^2; m/s^2), ``effort`` (N m; N): the bound on the drive moments M of eq. (5), the
    feedforward efforts. ``prismatic`` names the drives that translate.
    """

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    effort: np.ndarray
    prismatic: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.names)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "prismatic", tuple(self.prismatic))
        for name in ("lower", "upper", "velocity", "acceleration", "effort"):
            a = _array(getattr(self, name), n, name)
            if name not in ("lower", "upper") and np.any(~(a > 0)):
                raise ConfigError(f"{name} limits: {a.tolist()} must be > 0 (inf = unlimited)")
            object.__setattr__(self, name, a)
        if np.any(np.isnan(self.lower) | np.isnan(self.upper)) or np.any(self.lower > self.upper):
            raise ConfigError(f"position limits: lower {self.lower.tolist()} must be <= upper "
                              f"{self.upper.tolist()}")

    @staticmethod
    def unlimited(names: Sequence[str], prismatic: Sequence[str] = ()) -> DriveLimits:
        """No limit on any drive."""
        inf = np.full(len(names), math.inf)
        return DriveLimits(tuple(names), -inf, inf, inf, inf, inf, tuple(prismatic))

    def unit(self, drive: int | str) -> str:
        """The position unit of a drive (index or name): ``m`` if it translates, else ``rad``."""
        name = drive if isinstance(drive, str) else self.names[int(drive)]
        return "m" if name in self.prismatic else "rad"

    def effort_unit(self, drive: int | str) -> str:
        """``N`` for a prismatic drive, else ``N m``."""
        return "N" if self.unit(drive) == "m" else "N m"

    def with_rates(self, velocity: Any = math.inf, acceleration: Any = math.inf) -> DriveLimits:
        """These limits with configured velocity and acceleration limits (one value or one per
        drive; ``inf`` = none) applied too: the narrower of each pair wins."""
        n = len(self.names)
        return replace(self, velocity=np.minimum(self.velocity, _array(velocity, n, "velocity")),
                       acceleration=np.minimum(self.acceleration,
                                               _array(acceleration, n, "acceleration")))

    def narrowed(self, lower: Any = -math.inf, upper: Any = math.inf) -> DriveLimits:
        """These limits with the position range narrowed to [lower, upper] too (one value or one
        per drive): e.g. a node's ``position_min_deg``/``position_max_deg``."""
        n = len(self.names)
        return replace(self, lower=np.maximum(self.lower, _array(lower, n, "lower")),
                       upper=np.minimum(self.upper, _array(upper, n, "upper")))

    def reordered(self, names: Sequence[str]) -> DriveLimits:
        """The same limits for the drives in the order of ``names`` (each drive once)."""
        names = tuple(names)
        if sorted(names) != sorted(self.names):
            raise ConfigError(f"drives: {list(names)} must name each drive once: {list(self.names)}")
        k = [self.names.index(n) for n in names]
        return replace(self, names=names, lower=self.lower[k], upper=self.upper[k],
                       velocity=self.velocity[k], acceleration=self.acceleration[k],
                       effort=self.effort[k])


def _positive(value: Any) -> float:
    """A URDF velocity/effort attribute: inf when absent or not positive."""
    return float(value) if value is not None and float(value) > 0 else math.inf


def urdf_drive_limits(robot: Any, drives: Sequence[str]) -> DriveLimits:
    """The :class:`DriveLimits` of the joints ``drives`` (in that order) of a URDF parsed by
    ``urdf_parser_py`` (``robot.joints``: name, type, limit), acceleration unlimited; see the
    module docstring for what counts as unlimited. Raises ConfigError for a drive the URDF
    does not have."""
    joints = {j.name: j for j in robot.joints}
    missing = [d for d in drives if d not in joints]
    if missing:
        raise ConfigError(f"drives: {missing} are not joints of the URDF")
    n = len(drives)
    lower, upper = np.full(n, -math.inf), np.full(n, math.inf)
    velocity, effort = np.full(n, math.inf), np.full(n, math.inf)
    for k, name in enumerate(drives):
        joint, limit = joints[name], joints[name].limit
        if limit is None:
            continue
        velocity[k], effort[k] = _positive(limit.velocity), _positive(limit.effort)
        lo, hi = limit.lower, limit.upper
        if joint.type != "continuous" and lo is not None and hi is not None and (lo or hi):
            lower[k], upper[k] = float(lo), float(hi)
    prismatic = tuple(d for d in drives if joints[d].type == "prismatic")
    return DriveLimits(tuple(drives), lower, upper, velocity, np.full(n, math.inf), effort, prismatic)

