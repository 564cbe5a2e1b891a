"""Identification (flexarm_ros.identify): an output-error fit recovers a plant's known parameters.

Independent truth: the parameters the plant was built with. The run is the paper's 90-degree
motion executed on a plant of the model's own structure (n = 5: no discretisation error, so
the estimate must be consistent with its uncertainty), EI -15 %, damping x3, payload 3.37 kg
at P, with issue 21's noise (0.1 mm on P, 0.5 N m on the efforts). Each recovered value must
lie within 4 of its standard deviations (from the Fisher information) of the truth, those
deviations must be small (EI and payload better than 0.5 %, damping than 5 %: the goals are
2 % / 10 %), and the noise found in the residuals must be the noise put in.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexarm_ros.description.motion import paper_motion
from flexarm_ros.description.spec import Payload, load_manipulator, paper_config
from flexarm_ros.execution.checks import nominal_samples
from flexarm_ros.execution.plant import LinkChange, Noise, Plant, plant_model, run_on_plant
from flexarm_ros.identify import RecordedRun, identified_spec, identify

TRUTH = {"ei": 0.85, "damping": 3.0, "payload": 3.37}


@pytest.fixture(scope="module")
def fitted():
    cfg = paper_config()
    plant = Plant(links={"link3": LinkChange(EI=TRUTH["ei"], damping=TRUTH["damping"])},
                  payload=Payload(frame="P", mass=TRUTH["payload"]),
                  noise=Noise(joint_position=1e-4, joint_effort=0.5, end_point=1e-4, seed=5))
    model = plant_model(cfg, plant)
    run = run_on_plant(model, plant, nominal_samples(model, paper_motion(90)), 2.0)
    return cfg, identify(cfg, [RecordedRun(run.trajectory, run.measurement)])


def test_the_fit_recovers_the_plant_within_its_uncertainty(fitted):
    _, ident = fitted
    for name, truth in TRUTH.items():
        value, sigma = ident.values[name], ident.sigma[name]
        assert abs(value - truth) <= 4 * sigma, (name, value, sigma)
        assert sigma / truth < (0.05 if name == "damping" else 0.005), (name, sigma)
    assert ident.noise["P"] == pytest.approx(1e-4, rel=0.05)
    assert ident.noise["effort"] == pytest.approx(0.5, rel=0.05)
    assert ident.misfit_before["P"] > 100 * ident.misfit_after["P"]


def test_the_identified_spec_loads_and_is_the_identified_arm(fitted, tmp_path):
    from flexarm_ros.description.paths import PAPER_ARM, default_config_dir

    cfg, ident = fitted
    text = identified_spec(default_config_dir() / PAPER_ARM, cfg, ident)
    (tmp_path / "flexible.yaml").write_text(text)
    loaded = load_manipulator(tmp_path / "flexible.yaml")
    b0, b1 = cfg.links[0], loaded.links[0]
    assert b1.beam.EI_y / b0.beam.EI_y == pytest.approx(ident.values["ei"], rel=1e-12)
    assert b1.beam.GJ == pytest.approx(b0.beam.GJ, rel=1e-12)  # GJ was not fitted
    assert loaded.link_settings(b1).damping == pytest.approx(
        ident.values["damping"] * cfg.link_settings(b0).damping, rel=1e-12)
    assert loaded.payload.mass == pytest.approx(ident.values["payload"], rel=1e-12)
    assert text.startswith("#") and "+-" in text.splitlines()[1]  # the uncertainties, atop
    assert np.isfinite(ident.correlation).all()
