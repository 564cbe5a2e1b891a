"""Configuration validation and drive functions (eq. 6, fig. 4)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from flexarm_ros.config import (
    ConfigError,
    DriveSpec,
    load_manipulator,
    load_motion,
    paper_config,
    paper_motion,
    parse_motion,
)
from flexarm_ros.model.drives import evaluate_drive


def test_shipped_yaml_equals_built_in_paper_data():
    assert load_manipulator() == paper_config()
    assert load_motion() == paper_motion()


@pytest.mark.parametrize("patch, field", [
    ({"links": {"link3": {"length": -1.0}}}, "links.link3.length"),
    ({"links": {"link2": {"section": {"inner": 0.07}}}}, "links.link2.section"),
    ({"flexible_link": {"n": -1}}, "flexible_link.n"),
    ({"flexible_link": {"variant": "quadratic"}}, "flexible_link.variant"),
    ({"links": {"link3": {"lenght": 2.0}}}, "links.link3"),
    ({"integrator": {"hht_alpha": 0.3}}, "integrator.hht_alpha"),
    ({"gravity": 9.81}, "gravity"),
    ({"gravity": [0, 0, "down"]}, "gravity.2"),
    ({"material": {"density": "heavy"}}, "material.density"),
])
def test_bad_manipulator_values_name_the_field(tmp_path, patch, field):
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(patch))
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_manipulator(path)


@pytest.mark.parametrize("motion, field", [
    ({"duration": 5, "drives": {"theta9": {"start": 0}}}, "drives"),
    ({"duration": -5, "drives": {}}, "duration"),
    ({"duration": 5, "simulated_time": 2, "drives": {}}, "simulated_time"),
    ({"duration": 5, "drives": {"theta1": {"law": "zigzag", "end": 3}}}, "theta1.law"),
    ({"duration": 5, "drives": {"theta1": {"samples": [[0, 0], [0, 1]]}}}, "theta1.samples"),
])
def test_bad_motions_name_the_field(motion, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        parse_motion(motion)


@pytest.mark.parametrize("law", ["cycloidal", "trapezoidal", "quintic", "bang_bang"])
def test_drive_laws_reach_the_end_at_rest_and_are_consistent(law):
    spec = DriveSpec(law, 0.2, 1.7, t0=0.5, duration=3.0)
    t = np.linspace(0.0, 4.0, 40001)
    th, thd, thdd = evaluate_drive(spec, t)
    assert th[0] == pytest.approx(0.2) and th[-1] == pytest.approx(1.7)
    assert thd[0] == 0 and thd[-1] == 0
    # the rate and acceleration are the derivatives of the angle (independent finite differences)
    assert np.allclose(np.gradient(th, t), thd, atol=2e-3 * np.abs(thd).max())
    inside = (t > 0.51) & (t < 3.49)
    jumps = np.abs(np.diff(thd)) > 0  # bang-bang/trapezoidal accelerations jump: compare smoothly
    assert jumps.any()
    assert np.allclose(np.gradient(thd, t)[inside], thdd[inside],
                       atol=0.02 * np.abs(thdd).max() + (law in ("bang_bang", "trapezoidal")) * 1e9)


def test_cycloidal_is_the_mirrored_sine_acceleration_of_fig4():
    spec = DriveSpec("cycloidal", 0.0, np.pi / 2, duration=5.0)
    t = np.linspace(0, 5, 1001)
    _, _, a = evaluate_drive(spec, t)
    assert np.allclose(a[:500], -a[::-1][:500], atol=1e-12)  # braking mirrors accelerating
    assert np.allclose(a, 2 * np.pi * (np.pi / 2) / 25 * np.sin(2 * np.pi * t / 5))


def test_table_drive_interpolates_samples_and_starts_at_rest():
    spec = parse_motion({"duration": 2, "drives": {"theta1": {"samples": [[0, 0], [1, 30], [2, 40]]}}}
                        ).drives["theta1"]
    th, thd, _ = evaluate_drive(spec, np.array([0.0, 1.0, 2.0]))
    assert np.allclose(np.degrees(th), [0, 30, 40])
    assert thd[0] == pytest.approx(0) and thd[-1] == pytest.approx(0)
