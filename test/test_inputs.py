"""Bounded inputs, without ROS: goal text and motion files (flexarm_ros.nodes.motions).

Each hostile input of issue 8 is refused with one short line naming the bound, in far less time
than parsing it would take (PyYAML's pure-Python scanner needs over a minute for ``[`` x 20000;
an alias bomb expands to 9^9 items when it is walked).
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import pytest

from flexarm_ros.errors import ConfigError
from flexarm_ros.nodes.motions import (
    MAX_DURATION_S,
    InputBounds,
    load_mapping,
    motion_from,
    motion_from_text,
    quote,
    read_text_file,
)

ALIAS_BOMB = "\n".join(
    ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    + [f"{c}: &{c} [{', '.join(['*' + p] * 9)}]" for p, c in zip("abcdefgh", "bcdefghi")])

GOOD = {"duration": 3.0, "drives": {"theta1": {"law": "cycloidal", "start": 0.0, "end": 30.0},
                                     "theta2": 45.0, "theta4y": 135.0}}


@pytest.mark.parametrize(("text", "expected"), [
    ("[" * 20000, "nested deeper than 16"),
    ('{"a": ' * 5000 + "1" + "}" * 5000, "nested deeper than 16"),
    ("- " * 5000 + "x", "nested deeper than 16"),  # block nesting: no brackets at all
    (ALIAS_BOMB, "more than 8 YAML aliases"),
    ("x" * 100_000, "100000 bytes exceeds the limit of 65536"),
    ("duration: 2.0 # caf\ufffd", "not valid UTF-8"),
    (json.dumps({**GOOD, "duration": 1e5}), "100000 s exceeds 10000 s"),
    (json.dumps({**GOOD, "duration": 3.0, "simulated_time": 2e4}), "simulated_time"),
    ("duration: [unclosed", "not valid YAML/JSON"),
    ("[1, 2]", "expected a motion mapping"),
])
def test_hostile_goal_text_is_refused_quickly_in_one_short_line(text, expected):
    start = time.perf_counter()
    with pytest.raises(ConfigError) as err:
        motion_from_text(text)
    assert time.perf_counter() - start < 0.5
    reason = str(err.value)
    assert expected in reason and "\n" not in reason and len(reason) < 300


def test_a_good_goal_and_the_bounds_are_parameters():
    motion, label = motion_from_text(json.dumps({**GOOD, "description": "d" * 1000}))
    assert motion.duration == 3.0 and len(label) < 300  # the label is quoted, not the whole text
    assert load_mapping("a: &x 1\nb: *x\n", "goal")["b"] == 1  # a few aliases are fine
    with pytest.raises(ConfigError, match="more than 0 YAML aliases"):
        load_mapping("a: &x 1\nb: *x\n", "goal", InputBounds(max_aliases=0))
    nested = {"duration": 1.0, "drives": {"theta1": {"law": "cycloidal", "start": 0, "end": 1}}}
    with pytest.raises(ConfigError, match="nested deeper than 2"):
        load_mapping(json.dumps(nested), "goal", InputBounds(max_depth=2))
    assert MAX_DURATION_S == 1e4
    assert quote("y" * 1000).endswith("(1000 characters)") and len(quote("y" * 1000)) < 250


@pytest.mark.parametrize("path", ["/dev/zero", "/dev/urandom", "/proc/self/mem", "/", "/nonexistent"])
def test_motion_file_that_is_not_a_small_regular_file_is_refused_without_reading(path):
    start = time.perf_counter()
    with pytest.raises(ConfigError, match="motion_file") as err:
        motion_from({"motion_file": path})
    assert time.perf_counter() - start < 0.5
    assert path in str(err.value)


def test_motion_file_size_fifo_and_encoding(tmp_path: Path):
    big = tmp_path / "big.yaml"
    big.write_text("#" * 2000)
    with pytest.raises(ConfigError, match="larger than 1000 bytes"):
        read_text_file(big, "motion_file", 1000)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)  # opening it for reading would block a naive reader forever
    with pytest.raises(ConfigError, match="not a regular file"):
        motion_from({"motion_file": str(fifo)})
    latin = tmp_path / "latin.yaml"
    latin.write_bytes(b"duration: 2.0 # caf\xe9\n")
    with pytest.raises(ConfigError, match="not UTF-8"):
        motion_from({"motion_file": str(latin)})
    good = tmp_path / "good.yaml"
    good.write_text(json.dumps(GOOD))
    motion, label = motion_from({"motion_file": str(good)})
    assert motion.duration == 3.0 and label.startswith("good.yaml")


def test_inline_goals_for_any_robot():
    """start_deg/end_deg give every drive of any robot (degrees, metres for a prismatic one);
    without them another robot plans its own default motion; a wrong count is one line."""
    from flexarm_ros.description.motion import load_motion
    from flexarm_ros.description.paths import default_config_dir

    spec = default_config_dir() / "robots" / "two_flexible_links" / "flexible.yaml"
    drives, prismatic = ("lift", "yaw", "shoulder", "elbow"), ("lift",)
    values = {"motion_file": "", "duration": 2.0, "manipulator_config": str(spec),
              "start_deg": [0.1, 0.0, 20.0, -30.0], "end_deg": [0.2, 45.0, 30.0, -40.0]}
    motion, _ = motion_from(values, drives=drives, prismatic=prismatic)
    assert motion.duration == 2.0
    assert motion.drives["lift"].end == pytest.approx(0.2)  # metres, not degrees
    assert motion.drives["yaw"].end == pytest.approx(math.radians(45.0))
    own, _ = motion_from({**values, "start_deg": [], "end_deg": []}, drives=drives,
                         prismatic=prismatic)
    assert own == load_motion(spec.parent / "motion.yaml", drives, prismatic)
    with pytest.raises(ConfigError, match=r"^end_deg: .* gives 3 values; give one per drive"):
        motion_from({**values, "end_deg": [1.0, 2.0, 3.0]}, drives=drives, prismatic=prismatic)
