"""Where the shipped robots, motions, tasks and grids live: the source tree's ``config/``, an
installed share directory, or one on ament's prefix path.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from flexarm_ros.description.fields import read_yaml
from flexarm_ros.errors import ConfigError

PAPER_ARM = "robots/paper_arm/flexible.yaml"
"""The manipulator of Adamiec-Wójcik (2010), section 2, under the config directory."""


def default_config_dir() -> Path:
    """Where the shipped ``config/`` lives: the source tree, an installed share dir, or ament's."""
    candidates = [Path(__file__).resolve().parent.parent.parent / "config"]
    candidates.append(Path(sys.prefix) / "share" / "flexarm_ros" / "config")
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / "share" / "flexarm_ros" / "config")
    for c in candidates:
        if (c / PAPER_ARM).is_file():
            return c
    raise ConfigError(
        "config directory not found (looked in " + ", ".join(map(str, candidates)) + "); "
        "pass an explicit --config/--motion file or reinstall the package (pip install .)"
    )



SHIPPED_KINDS = ("robots", "motions", "tasks", "grids", "plants")
"""The folders of the shipped ``config/``: a name of one of their entries finds it from anywhere."""


def shipped(value: str | Path, kind: str, what: str) -> Path:
    """The file or directory a user names: ``value`` as a path when it exists, else an entry of
    the shipped ``config/<kind>/`` (installed share or source tree) by name (``paper_arm``,
    ``paper_90``, ``paper_90.yaml``) or by its path in the repository (``config/robots/...``),
    so the README's commands work from any directory and in a colcon install. Raises
    :class:`ConfigError` naming ``what`` and the shipped entries."""
    p = Path(value).expanduser()
    if p.exists() or p.is_absolute():
        return p
    try:
        base = default_config_dir()
    except ConfigError:
        return p  # nothing shipped to look in: the caller reports the missing path
    rel = Path(*p.parts[1:]) if p.parts and p.parts[0] == "config" else p
    for cand in (base / rel, base / kind / rel, base / kind / f"{rel}.yaml"):
        if cand.exists():
            return cand
    names = sorted(q.stem for q in (base / kind).iterdir()) if (base / kind).is_dir() else []
    raise ConfigError(f"{what}: {str(value)!r} is neither a path nor a shipped {kind[:-1]} "
                      f"({', '.join(names)} in {base / kind})")


def robot_spec(value: str | Path | None, what: str) -> Path | None:
    """The flexible-link spec a user names (a node's ``manipulator_config``): a spec file, a
    robot directory (its ``flexible.yaml``) or a shipped robot's name (``ur5_flexible``), as
    :func:`shipped` finds them; None or "" is the paper arm (None)."""
    if not value:
        return None
    p = shipped(value, "robots", what)
    return p / "flexible.yaml" if p.is_dir() else p


def default_motion_file(spec: str | Path | None) -> Path | None:
    """The motion a robot runs unless told otherwise: the spec's ``motion:`` (a path relative to
    the spec; the paper arm names ``motions/paper_90.yaml``), else ``motion.yaml`` next to it;
    None for a robot without one. ``spec`` None is the paper arm. The ``flexarm`` commands
    plan/simulate it by default and the simulator node rests at its start pose."""
    spec_path = Path(spec).expanduser() if spec is not None else default_config_dir() / PAPER_ARM
    named = _spec_motion(spec_path)
    if named is not None:
        return named
    beside = spec_path.parent / "motion.yaml"
    return beside if beside.is_file() else None


def _spec_motion(spec: Path) -> Path | None:
    """The ``motion:`` entry of the spec file ``spec`` as a path (None: it names none, or there
    is no such file; a file that is not a YAML mapping is refused as the spec's loader does)."""
    if not spec.is_file():
        return None
    value = read_yaml(spec, "flexible-link spec").get("motion")
    if value is None:
        return None
    if not isinstance(value, str):
        raise ConfigError(f"motion: {value!r} in {spec} must be the path of a motion file "
                          "(relative to the spec)")
    return Path(os.path.normpath(spec.parent / value))
