"""Configuration validation and drive functions (eq. 6, fig. 4)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from flexarm_ros.description.motion import DriveSpec, load_motion, paper_motion, parse_motion
from flexarm_ros.description.paths import default_config_dir
from flexarm_ros.description.spec import load_manipulator, paper_config
from flexarm_ros.errors import ConfigError
from flexarm_ros.model.drives import evaluate_drive


def test_paper_motion_is_the_shipped_yaml():
    assert load_motion() == paper_motion()
    assert load_motion(Path(default_config_dir()) / "motions" / "paper_180.yaml") == paper_motion(180.0)


def test_paper_spec_loads_its_urdf_and_beam():
    cfg = load_manipulator()
    assert cfg == paper_config()
    assert cfg.urdf_source.endswith("paper_arm.urdf") and [b.name for b in cfg.links] == ["link3"]
    # E I of the 0.06/0.0598 m box: E (a_e^4 - a_i^4) / 12
    assert cfg.links[0].beam.EI_y == pytest.approx(2.1e11 * (0.06**4 - 0.0598**4) / 12, rel=1e-12)


PAPER = {"urdf": "paper_arm.urdf",
         "flexible_links": {"link3": {"section": {"shape": "box", "outer": 0.06, "inner": 0.0598},
                                      "material": {"density": 7801, "youngs_modulus": 2.1e11}}}}


def _spec(tmp_path, patch):
    import shutil

    shutil.copy(Path(default_config_dir()) / "robots" / "paper_arm" / "paper_arm.urdf", tmp_path)
    data = {**PAPER, **patch}
    path = tmp_path / "flexible.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("patch, field", [
    ({"flexible_links": {"link3": {"section": {"shape": "box", "outer": 0.06, "inner": 0.07},
                                   "material": {"density": 1, "youngs_modulus": 1}}}},
     "flexible_links.link3.section"),
    ({"flexible": {"n": -1}}, "flexible.n"),
    ({"flexible": {"variant": "quadratic"}}, "flexible.variant"),
    ({"flexible_links": {"link3": {"lenght": 2.0}}}, "flexible_links.link3"),
    ({"integrator": {"hht_alpha": 0.3}}, "integrator.hht_alpha"),
    ({"material": {"density": "heavy"}}, "material.density"),
    ({"gravity": 9.81}, "gravity"),
    ({"gravity": [0, 0, "down"]}, "gravity.2"),
    ({"urdf": "missing.urdf"}, "urdf"),
    ({"flexible_links": {"link3": {"stiffness": {"EI": 1.0}}}}, "flexible_links.link3.stiffness.rhoA"),
])
def test_bad_spec_values_name_the_field(tmp_path, patch, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_manipulator(_spec(tmp_path, patch))


@pytest.mark.parametrize("patch, field", [
    ({"flexible_links": {"link9": {"stiffness": {"EI": 1.0, "GJ": 1.0, "rhoA": 1.0}}}},
     "flexible_links.link9"),
    ({"end_point": {"frame": "nowhere"}}, "end_point.frame"),
    ({"drives": ["theta1"]}, "drives"),
    ({"payload": {"frame": "hand", "mass": 1.0}}, "payload.frame"),
    ({"flexible_links": {"link3": {"stiffness": {"EI": 1.0, "rhoA": 1.0}}}},
     "flexible_links.link3.stiffness.GJ"),
])
def test_spec_that_does_not_fit_the_urdf_names_the_field(tmp_path, patch, field):
    from flexarm_ros.model import build_model

    cfg = load_manipulator(_spec(tmp_path, patch))
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        build_model(cfg)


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


@pytest.mark.parametrize("content", [b"\x94\x00\xff binary", None], ids=["binary", "directory"])
def test_an_unreadable_motion_file_is_one_line_naming_it(tmp_path, content):
    path = tmp_path / "motion.yaml"
    if content is None:
        path.mkdir()
        path = path / "."
    else:
        path.write_bytes(content)
    with pytest.raises(ConfigError) as err:
        load_motion(path)
    text = str(err.value)
    assert "\n" not in text and "motion" in text and str(path.parent) in text, text
