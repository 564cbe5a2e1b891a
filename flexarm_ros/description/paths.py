"""Where the shipped robots, motions, tasks and grids live: the source tree's ``config/``, an
installed share directory, or one on ament's prefix path.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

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



def default_motion_file(spec: str | Path | None) -> Path | None:
    """The motion a robot runs unless told otherwise: ``motion.yaml`` next to its spec, else
    for the paper arm (``spec`` None or its shipped spec) ``motions/paper_90.yaml``; None for
    another robot without one. The ``flexarm`` commands plan/simulate it by default and the
    simulator node rests at its start pose."""
    if spec is not None:
        beside = Path(spec).expanduser().parent / "motion.yaml"
        if beside.is_file():
            return beside
        try:
            paper = Path(spec).expanduser().resolve() == (default_config_dir() / PAPER_ARM).resolve()
        except ConfigError:
            paper = False
        if not paper:
            return None
    return default_config_dir() / "motions" / "paper_90.yaml"


# --------------------------------------------------------------------------------------------
# Motion description (eq. 6)
