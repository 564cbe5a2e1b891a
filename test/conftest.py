"""Shared fixtures. ROS tests get a per-run ROS_DOMAIN_ID and localhost-only discovery."""

from __future__ import annotations

import os
import random
import sys

import pytest

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randint(1, 100)))
os.environ.setdefault("MPLBACKEND", "Agg")
# the PyPI ROS wheels do not set it; a venv is its own ament prefix
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)


@pytest.fixture(scope="session")
def paper_cfg():
    from flexarm_ros.description.spec import paper_config

    return paper_config()
