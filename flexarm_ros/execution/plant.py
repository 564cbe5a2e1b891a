"""A plant that is not the model: the real arm as the simulator plays it, described in a plant
file (``config/plants/*.yaml``, format in docs/closed_loop.md) that the planner never sees.

A real flexible arm differs from its spec: the EI and GJ of a real tube (+-10-20 %), the
damping (x2-5), an unknown payload, a finer continuum than the planner's n, sensor noise and a
command delay. :func:`plant_config` applies a :class:`Plant` to the robot's spec (the same
:class:`~flexarm_ros.description.spec.ManipulatorConfig` the planner builds its model from),
:func:`plant_model` discretises it, and :func:`run_on_plant` executes a trajectory on it as
joint_trajectory_controller would (:func:`flexarm_ros.execution.run.simulate_run`), after the
command delay, and returns what a real arm's sensors give: ``/joint_states`` (drive positions,
rates and efforts) and the end point P from a tracker, sampled at a rate and with seeded
Gaussian noise (:class:`Measurement`), plus the noise-free truth for judging.

No ROS: the simulator node takes a plant through its ``plant`` parameter and uses the same
functions (:func:`delayed`, :func:`noisy_state`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from flexarm_ros.description.fields import Fields, read_yaml
from flexarm_ros.description.spec import (
    ElasticJoint,
    ManipulatorConfig,
    Payload,
    parse_elastic_joints,
    parse_payload,
)
from flexarm_ros.errors import ConfigError
from flexarm_ros.model.simulate import Simulation, simulate_drives, time_grid
from flexarm_ros.trajectory import JointTrajectory, commanded

ALL_LINKS = "*"
"""The key of ``flexible_links:`` that applies to every flexible link of the spec."""


@dataclass(frozen=True)
class LinkChange:
    """How one flexible link of the plant differs from the spec: factors on its bending
    stiffnesses E I_y, E I_z (``EI``), its torsional stiffness G J (``GJ``) and its sdes'
    damping coefficient mu_d (``damping``)."""

    EI: float = 1.0
    GJ: float = 1.0
    damping: float = 1.0


@dataclass(frozen=True)
class Noise:
    """Measurement noise, zero-mean Gaussian, standard deviations in SI units: on the drive
    positions (rad; m for a prismatic drive), rates (rad/s) and efforts (N m) of
    ``/joint_states``, and on each coordinate of the end point P (m, a tracker's). ``seed``
    seeds it (with the run number: every run draws its own, reproducibly)."""

    joint_position: float = 0.0
    joint_velocity: float = 0.0
    joint_effort: float = 0.0
    end_point: float = 0.0
    seed: int = 0

    def rng(self, run: int = 0) -> np.random.Generator:
        """The generator of run number ``run``."""
        return np.random.default_rng([self.seed, run])


@dataclass(frozen=True)
class Plant:
    """A plant description (see the module docstring). ``links``: per flexible link name (or
    :data:`ALL_LINKS`) its :class:`LinkChange`; ``joints``: joint (gearbox) elasticity of
    drives, the spec's ``flexible_joints:`` entries (they replace the spec's of the same
    joints); ``payload``: what the plant really carries
    (replaces the spec's and the motion's; None: theirs); ``n``/``step``: its discretisation
    and integrator step (None: the spec's); ``delay``: seconds between a command's receipt and
    the drives' response; ``text``: the YAML it came from (recorded by the simulator)."""

    name: str = "plant"
    description: str = ""
    links: dict[str, LinkChange] = field(default_factory=dict)
    joints: tuple[ElasticJoint, ...] = ()
    payload: Payload | None = None
    n: int | None = None
    step: float | None = None
    noise: Noise = field(default_factory=Noise)
    delay: float = 0.0
    text: str = ""


def parse_plant(data: Any, where: str = "plant", name: str = "plant") -> Plant:
    """A :class:`Plant` from the mapping of a plant file (every field checked, errors name it)."""
    f = Fields(data, where, ("description", "flexible_links", "flexible_joints", "payload", "n",
                             "step", "noise", "delay"))
    links: dict[str, LinkChange] = {}
    given = f.sub("flexible_links")
    if not isinstance(given, dict):
        raise ConfigError(f"{where}.flexible_links: give a mapping link name (or '*') -> "
                          "{EI, GJ, damping} factors")
    for link, entry in given.items():
        lf = Fields(entry, f"{where}.flexible_links.{link}", ("EI", "GJ", "damping"))
        links[str(link)] = LinkChange(lf.number("EI", 1.0, positive=True),
                                      lf.number("GJ", 1.0, positive=True),
                                      lf.number("damping", 1.0, nonneg=True))
    nf = Fields(f.sub("noise"), f"{where}.noise",
                ("joint_position", "joint_velocity", "joint_effort", "end_point", "seed"))
    noise = Noise(*(nf.number(k, 0.0, nonneg=True) for k in
                    ("joint_position", "joint_velocity", "joint_effort", "end_point")),
                  seed=nf.integer("seed", 0, minimum=0))
    joints = (parse_elastic_joints(f.sub("flexible_joints"), f"{where}.flexible_joints")
              if f.has("flexible_joints") else ())
    return Plant(
        name=name, description=str(f.data.get("description", "")), links=links, joints=joints,
        payload=parse_payload(f.sub("payload"), f"{where}.payload") if f.has("payload") else None,
        n=f.integer("n", 0, minimum=1) if f.has("n") else None,
        step=f.number("step", positive=True) if f.has("step") else None,
        noise=noise, delay=f.number("delay", 0.0, nonneg=True),
        text=yaml.safe_dump(data, sort_keys=False))


def load_plant(source: str | Path) -> Plant:
    """A plant from a file path, or from YAML text (a mapping, as a node parameter may hold)."""
    text = str(source)
    if "\n" in text or text.lstrip().startswith("{"):
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(f"plant: not valid YAML ({exc})".replace("\n", " ")) from exc
        return parse_plant(data, "plant")
    path = Path(source)
    return parse_plant(read_yaml(path, "plant file"), f"plant({path.name})", path.stem)


def plant_parameter(value: str) -> Plant | None:
    """The plant a node parameter names: None for '', else :func:`load_plant` of YAML text, a
    path or the name of a shipped plant (``config/plants/``)."""
    if not value:
        return None
    if "\n" in value or value.lstrip().startswith("{"):
        return load_plant(value)
    from flexarm_ros.description.paths import shipped

    return load_plant(shipped(value, "plants", "plant"))


def plant_config(cfg: ManipulatorConfig, plant: Plant) -> ManipulatorConfig:
    """The robot ``cfg`` as the plant really is: every flexible link's EI, GJ and damping
    scaled, the plant's joint elasticity, payload, n and integrator step. Raises ConfigError for
    a link the spec does not have."""
    names = {b.name for b in cfg.links}
    unknown = sorted(set(plant.links) - names - {ALL_LINKS})
    if unknown:
        raise ConfigError(f"plant.flexible_links: {unknown} are not flexible links of the spec; "
                          f"name some of {sorted(names)} or '{ALL_LINKS}'")
    if plant.n is not None:
        cfg = cfg.with_flexible(n=plant.n)
    links = []
    for b in cfg.links:
        ch = plant.links.get(b.name, plant.links.get(ALL_LINKS, LinkChange()))
        beam = replace(b.beam, EI_y=b.beam.EI_y * ch.EI, EI_z=b.beam.EI_z * ch.EI,
                       GJ=b.beam.GJ * ch.GJ)
        links.append(replace(b, beam=beam, damping=cfg.link_settings(b).damping * ch.damping))
    cfg = replace(cfg, links=tuple(links))
    if plant.joints:
        given = {j.joint for j in plant.joints}
        cfg = replace(cfg, elastic_joints=tuple(j for j in cfg.elastic_joints
                                                if j.joint not in given) + plant.joints)
    if plant.payload is not None:
        cfg = cfg.with_payload(plant.payload)
    if plant.step is not None:
        cfg = cfg.with_integrator(step=plant.step)
    return cfg


def plant_model(cfg: ManipulatorConfig, plant: Plant) -> Any:
    """The RFE model of the plant (:func:`plant_config` discretised)."""
    from flexarm_ros.model.builder import build_model

    return build_model(plant_config(cfg, plant))


def delayed(traj: JointTrajectory, delay: float) -> JointTrajectory:
    """``traj`` as the drives execute it ``delay`` s late: its first point held for ``delay``
    s, then the trajectory (exact for a trajectory that starts at rest, as published ones do)."""
    if delay <= 0:
        return traj
    first = lambda a: a[:1]
    return JointTrajectory(
        np.r_[0.0, traj.t + delay], np.vstack([first(traj.positions), traj.positions]),
        np.vstack([np.zeros_like(first(traj.velocities)), traj.velocities]),
        np.vstack([np.zeros_like(first(traj.accelerations)), traj.accelerations]),
        np.vstack([first(traj.efforts), traj.efforts]), traj.joint_names)


@dataclass(frozen=True)
class Measurement:
    """What a real arm's sensors record of one run, sampled at ``t`` (s from the command's
    receipt): drive positions, rates and efforts (``/joint_states``, columns ``drive_names``)
    and the end point P in the base frame (``~/end_effector_pose``, a tracker), noisy."""

    t: np.ndarray
    theta: np.ndarray
    theta_d: np.ndarray
    efforts: np.ndarray
    P: np.ndarray
    drive_names: tuple[str, ...]


@dataclass(frozen=True)
class PlantRun:
    """One run on the plant: the trajectory commanded, the measurement, and the truth (the
    plant's noise-free simulation on its integrator grid, for judging only)."""

    trajectory: JointTrajectory
    measurement: Measurement
    truth: Simulation


def noisy(values: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """``values`` plus zero-mean Gaussian noise of standard deviation ``sigma``."""
    values = np.asarray(values, dtype=float)
    return values + rng.normal(0.0, sigma, values.shape) if sigma > 0 else values.copy()


def noisy_state(state: Any, noise: Noise, rng: np.random.Generator) -> Any:
    """An :class:`~flexarm_ros.execution.run.ArmState` as the sensors report it: the drive
    positions, rates, efforts and P with the plant's noise (what the simulator publishes)."""
    return replace(state, theta=noisy(state.theta, noise.joint_position, rng),
                   theta_d=noisy(state.theta_d, noise.joint_velocity, rng),
                   moments=noisy(state.moments, noise.joint_effort, rng),
                   P=noisy(state.P, noise.end_point, rng))


def measure(sim: Simulation, noise: Noise, rate: float, rng: np.random.Generator,
            ) -> Measurement:
    """Sample ``sim`` at ``rate`` Hz (linear interpolation between integrator steps, as the
    simulator node publishes) and add the sensors' noise."""
    t = np.arange(int(np.floor(sim.t[-1] * rate + 1e-9)) + 1) / rate
    at = lambda a: np.column_stack([np.interp(t, sim.t, c) for c in np.asarray(a).T])
    return Measurement(t, noisy(at(sim.theta), noise.joint_position, rng),
                       noisy(at(sim.theta_d), noise.joint_velocity, rng),
                       noisy(at(sim.moments), noise.joint_effort, rng),
                       noisy(at(sim.P), noise.end_point, rng), tuple(sim.drive_names))


def run_on_plant(model: Any, plant: Plant, traj: JointTrajectory, hold_time: float, *,
                 run: int = 0, rate: float = 50.0, step: float | None = None) -> PlantRun:
    """Execute ``traj`` on the plant's ``model`` (:func:`plant_model`) from rest in static
    equilibrium at its first point: the command ``plant.delay`` s late, interpolated like
    joint_trajectory_controller, held ``hold_time`` s after its end; measured at ``rate`` Hz
    with the plant's noise of run number ``run``. ``step``: the integrator step (default the
    plant model's)."""
    executed = delayed(traj.reordered(model.drive_names), plant.delay)
    t = time_grid(traj.duration + hold_time, step or model.config.integrator.step)
    pos, vel, acc = commanded(executed, t)
    sim = simulate_drives(model, t, pos, vel, acc)
    return PlantRun(traj, measure(sim, plant.noise, rate, plant.noise.rng(run)), sim)
