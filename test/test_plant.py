"""The plant (flexarm_ros.execution.plant): an arm that differs from its spec as its file says.

Independent truths: a payload adds exactly its mass; the static deflection of the flexible link
under a small load scales as 1/EI (linear beam theory: the sdes' rotations are c^-1 times
the moments, c = EI/dl); the sensors' noise has the
standard deviation and the seed it is given; a command delay shifts the response in time and
changes nothing else (the plant is time-invariant).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flexarm_ros.description.motion import paper_motion
from flexarm_ros.description.spec import Payload, paper_config
from flexarm_ros.errors import ConfigError
from flexarm_ros.execution.checks import nominal_samples
from flexarm_ros.execution.metrics import rest_state
from flexarm_ros.execution.plant import (
    LinkChange,
    Noise,
    Plant,
    load_plant,
    plant_model,
    plant_parameter,
    run_on_plant,
)
from flexarm_ros.model import build_model


def test_the_shipped_plants_load_and_the_issue_plant_says_what_the_issue_says():
    from flexarm_ros.description.paths import default_config_dir

    files = sorted((default_config_dir() / "plants").glob("*.yaml"))
    assert len(files) >= 3
    cfg = paper_config()
    for f in files:
        plant_model(cfg, load_plant(f))  # every shipped plant builds on the paper arm
    p = plant_parameter("issue_21")
    assert p.links["link3"] == LinkChange(EI=0.85, GJ=1.0, damping=3.0)
    link4 = next(j.body.mass for j in build_model(cfg).joints if j.body and j.body.name == "link4")
    assert p.payload.mass == pytest.approx(0.2 * link4, rel=1e-3)  # +20 % of link 4 at P
    assert (p.noise.end_point, p.noise.joint_position) == (1e-4, 1e-4)
    assert load_plant(p.text).links == p.links  # the recorded text is the plant
    joint = plant_model(cfg, plant_parameter("issue_21_joint"))  # a gearbox spring at theta1
    k = list(joint.flex_names).index("theta1_elastic")
    assert (joint.stiffness[k], joint.damping[k]) == (7.9e4, 125.0)


def test_payload_adds_its_mass_and_deflection_scales_as_one_over_EI():
    # a thousandth of g: deflections of ~1e-4 of the length, where beam theory is linear (the
    # geometric terms are of the order deflection / length)
    cfg = replace(paper_config(), gravity=(0.0, 0.0, -0.00981))
    theta = np.radians([0.0, 45.0, 0.0, 0.0, 135.0, 0.0])
    base = build_model(cfg)
    soft = plant_model(cfg, Plant(links={"*": LinkChange(EI=0.5)}))
    heavy = plant_model(cfg, Plant(payload=Payload(frame="P", mass=2.5)))
    assert heavy.total_mass - base.total_mass == pytest.approx(2.5, rel=1e-12)
    d0, d1 = rest_state(base, theta)[1], rest_state(soft, theta)[1]
    # bending about the link's y axis (the sag, z): EI halved -> twice the deflection
    assert d1[2] / d0[2] == pytest.approx(2.0, rel=1e-4)
    with pytest.raises(ConfigError, match="link9"):
        plant_model(cfg, Plant(links={"link9": LinkChange(EI=2.0)}))


def _run(plant: Plant, run: int = 0):
    cfg = paper_config()
    motion = paper_motion(90)
    model = plant_model(cfg, plant)
    return run_on_plant(model, plant, nominal_samples(model, motion), 0.5, run=run, rate=50.0)


def test_noise_has_its_standard_deviation_and_its_seed():
    noise = Noise(joint_position=1e-4, joint_effort=0.5, end_point=2e-4, seed=3)
    a, b, c = (_run(Plant(noise=noise), run) for run in (0, 0, 1))
    m, truth = a.measurement, a.truth
    at = lambda x: np.column_stack([np.interp(m.t, truth.t, col) for col in x.T])
    for measured, true, sigma in ((m.P, truth.P, 2e-4), (m.theta, truth.theta, 1e-4),
                                  (m.efforts, truth.moments, 0.5)):
        e = measured - at(true)
        assert np.std(e) == pytest.approx(sigma, rel=0.05)  # ~1500-4500 samples
        assert abs(np.mean(e)) < 4 * sigma / np.sqrt(e.size)
    assert np.array_equal(a.measurement.P, b.measurement.P)  # the same run: the same draw
    assert not np.allclose(a.measurement.P, c.measurement.P)  # the next run: its own


def test_a_command_delay_shifts_the_response_and_changes_nothing_else():
    delay = 0.05  # ten integrator steps
    prompt, late = _run(Plant()), _run(Plant(delay=delay))
    t, P0, P1 = prompt.truth.t, prompt.truth.P, late.truth.P
    k = int(round(delay / (t[1] - t[0])))
    assert np.abs(P1[k:] - P0[:-k]).max() < 1e-9
    assert np.abs(P1[:k] - P0[0]).max() < 1e-9  # at rest until the command arrives
    assert np.abs(P1 - P0).max() > 1e-3  # a delay the figures see
