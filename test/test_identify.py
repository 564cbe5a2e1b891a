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

from dataclasses import replace

import numpy as np
import pytest

from flexarm_ros.description.motion import load_motion, paper_motion
from flexarm_ros.description.paths import shipped
from flexarm_ros.description.spec import ElasticJoint, Payload, load_manipulator, paper_config
from flexarm_ros.errors import ConfigError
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


JOINT = {"joint_stiffness": 7.9e4, "joint_damping": 125.0}  # N m/rad, N m s/rad: a ~4 Hz mode
CATALOGUE = ElasticJoint("theta1", 5.0e4, 80.0)  # the spec's start, 37 % low


@pytest.fixture(scope="module")
def excited():
    """A run of the excitation motion on a plant with a gearbox spring at theta1 (and EI -15 %),
    of the model's structure at n = 2 (small and exact: the fit must be consistent)."""
    cfg = paper_config().with_flexible(n=2)
    motion = load_motion(shipped("identification", "motions", "motion"))
    plant = Plant(links={"link3": LinkChange(EI=0.85)}, joints=(
        ElasticJoint("theta1", JOINT["joint_stiffness"], JOINT["joint_damping"]),),
                  noise=Noise(joint_position=1e-4, joint_effort=0.5, end_point=1e-4, seed=6))
    model = plant_model(cfg, plant)
    traj = nominal_samples(model, motion)
    run = run_on_plant(model, plant, traj, motion.simulated_time - motion.duration)
    spec = replace(cfg, elastic_joints=(CATALOGUE,))
    return spec, traj, identify(spec, [RecordedRun(run.trajectory, run.measurement)],
                                ("ei", "joint_stiffness", "joint_damping"))


def test_the_excitation_motion_is_within_the_limits(excited):
    from flexarm_ros.execution.checks import within_joint_limits
    from flexarm_ros.model import build_model
    from flexarm_ros.planner import PRESETS
    from flexarm_ros.trajectory import validate

    spec, traj, _ = excited
    validate(traj, PRESETS["full"].limits)  # raises past 2 rad/s or 3 rad/s^2
    within_joint_limits(build_model(spec), traj, "the excitation motion")


def test_a_joint_spring_is_identified_within_its_uncertainty(excited, tmp_path):
    spec, _, ident = excited
    truth = {"ei": 0.85, "joint_stiffness": JOINT["joint_stiffness"] / CATALOGUE.stiffness,
             "joint_damping": JOINT["joint_damping"] / CATALOGUE.damping}
    for name, value in truth.items():
        assert abs(ident.values[name] - value) <= 4 * ident.sigma[name], (name, ident.values)
        assert ident.sigma[name] / value < (0.1 if name == "joint_damping" else 0.02), name
    (j,) = ident.config.elastic_joints
    assert j.stiffness == pytest.approx(JOINT["joint_stiffness"], rel=0.02)
    from flexarm_ros.description.paths import PAPER_ARM, default_config_dir

    (tmp_path / "flexible.yaml").write_text(
        identified_spec(default_config_dir() / PAPER_ARM, spec, ident))
    loaded = load_manipulator(tmp_path / "flexible.yaml")
    assert loaded.elastic_joints[0].stiffness == pytest.approx(j.stiffness, rel=1e-12)


def test_a_joint_parameter_without_a_spring_in_the_spec_is_one_line():
    with pytest.raises(ConfigError, match="flexible_joints"):
        identify(paper_config(), [None], ("joint_stiffness",))


DELAY = 0.0073  # s: off the plant's 5 ms step and the measurement's 20 ms


@pytest.fixture(scope="module")
def delayed_run():
    """The paper's motion on a plant of the model's structure at n = 2 that executes every
    command 7.3 ms late (EI -15 %, payload 3.37 kg), with issue 21's noise."""
    cfg = paper_config().with_flexible(n=2)
    plant = Plant(links={"link3": LinkChange(EI=TRUTH["ei"])},
                  payload=Payload(frame="P", mass=TRUTH["payload"]), delay=DELAY,
                  noise=Noise(joint_position=1e-4, joint_effort=0.5, end_point=1e-4, seed=8))
    model = plant_model(cfg, plant)
    run = run_on_plant(model, plant, nominal_samples(model, paper_motion(90)), 2.0)
    return cfg, RecordedRun(run.trajectory, run.measurement)


def test_the_command_delay_is_identified_within_its_uncertainty(delayed_run):
    from flexarm_ros.identify import fit_delay

    _, run = delayed_run
    tau, sigma, rms = fit_delay([run])
    assert abs(tau - DELAY) <= 4 * sigma and sigma < 1e-4, (tau, sigma)
    assert rms == pytest.approx(1e-4, rel=0.05)  # the drive positions' noise, nothing else
    later = replace(run, measurement=replace(run.measurement, t=run.measurement.t + 0.01))
    tau_later, sigma_later, _ = fit_delay([later])  # the same samples stamped 10 ms later
    assert abs(tau_later - (DELAY + 0.01)) <= 4 * sigma_later, tau_later


def test_the_delay_fitted_with_the_arm_removes_its_bias(delayed_run):
    cfg, run = delayed_run
    ident = identify(cfg, [run], ("ei", "payload", "delay"))
    assert ident.names == ("ei", "payload", "delay")
    truth = {**TRUTH, "delay": DELAY}
    for name in ident.names:
        assert abs(ident.values[name] - truth[name]) <= 4 * ident.sigma[name], (name, ident.values)
    assert ident.delay == ident.values["delay"]
    assert ident.noise["P"] == pytest.approx(1e-4, rel=0.05)  # the fit explains all but noise
    blind = identify(cfg, [run], ("ei", "payload"))  # the delay's lag lands in the arm's values
    assert blind.noise["P"] > 1.2 * ident.noise["P"]
    assert "delay: 0.0073" in "\n".join(ident.lines())
