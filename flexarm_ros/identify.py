"""Identification of the spec's parameters from recorded runs (``flexarm identify``): an
output-error fit.

Signals used are those a real arm provides: the trajectory commanded (the input; the drives
follow it, as joint_trajectory_controller makes them), the drive efforts of ``/joint_states``
(motor currents: they carry the payload's and the arm's gravity and inertia moments) and the
end point P from a tracker or camera (the simulator's ``~/end_effector_pose``: it carries the
deflection and its vibration, i.e. EI and the damping). The drive positions of
``/joint_states`` follow the command and carry nothing of the arm the command does not; they
carry when the drives follow it: the command delay (``delay``).

The parameters (``--fit``): ``ei`` a factor on the bending stiffness EI of every flexible link,
``gj`` on its torsional stiffness GJ, ``damping`` on the sdes' damping coefficient, and
``payload`` the mass (kg) of a point payload at the spec's payload frame and centre of mass
(without one in the spec: at P), ``joint_stiffness`` and ``joint_damping`` factors on the
stiffness and damping of every joint (gearbox) spring of the spec (``flexible_joints:``: its
catalogue values are the start), ``delay`` the command delay (s) between a command's receipt
and the drives (:func:`fit_delay`: from the drive positions against the command, before the
others, which are then fitted with the runs executed that late). The factors are fitted as
logarithms (positive by construction), the mass unbounded (a negative one lightens the body that carries it: a
spec heavier than the arm). The joint springs are seen in P (the link side lags the motor by
the twist) and in the efforts (the spring's moment is the drive's): the drive positions of a
simulator are the motor side's.

Output error: for each run, the model with parameters p executes the commanded trajectory from
rest (:func:`~flexarm_ros.execution.plant.run_on_plant`'s execution, noise-free) and its P and
efforts at the measurement's instants are compared with the measured ones, each signal divided
by its noise level sigma (P: m, efforts: N m). Levenberg-Marquardt / trust-region least squares
with forward-difference sensitivities (one simulation per parameter per iteration), each factor
kept within 1/20 and 20 times the spec's value (:data:`FACTOR_RANGE`). Each value's
uncertainty is the square root of the diagonal of the inverse Fisher information (J^T J)^-1 of
the weighted residuals at the optimum, with each signal's sigma re-estimated from its residuals
(the noise a real arm has is not known beforehand).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from flexarm_ros.description.spec import ManipulatorConfig, Payload
from flexarm_ros.errors import ConfigError
from flexarm_ros.execution.plant import ALL_LINKS, LinkChange, Measurement, Plant, plant_model
from flexarm_ros.model.simulate import simulate_drives, time_grid
from flexarm_ros.trajectory import JointTrajectory, commanded

PARAMETERS = ("ei", "gj", "damping", "payload", "joint_stiffness", "joint_damping", "delay")
"""What ``--fit`` may name (see the module docstring)."""
FACTOR_RANGE = 20.0
"""A fitted factor stays within 1/20 and 20 times the spec's value."""
MAX_DELAY = 0.2
"""s: the longest command delay :func:`fit_delay` considers."""


@dataclass(frozen=True)
class RecordedRun:
    """One run: the trajectory commanded and what was measured."""

    trajectory: JointTrajectory
    measurement: Measurement


@dataclass
class Identification:
    """The fit: ``values`` (factor or kg) and ``sigma`` (one standard deviation, from the Fisher
    information) by parameter, their correlation matrix, the condition number of the Fisher
    information in relative units (:func:`relative_condition`: how evenly the runs determine
    the values), the noise levels found in the residuals, and the RMS misfit of each signal
    before (at the spec) and after."""

    names: tuple[str, ...]
    values: dict[str, float]
    sigma: dict[str, float]
    correlation: np.ndarray
    noise: dict[str, float]
    misfit_before: dict[str, float]
    misfit_after: dict[str, float]
    evaluations: int
    payload: Payload | None = None
    condition: float = 1.0  # of the relative Fisher information: :func:`relative_condition`
    config: ManipulatorConfig | None = field(default=None, repr=False)
    delay: float = 0.0  # s: the command delay fitted (``delay`` in ``names``), else 0

    def lines(self) -> list[str]:
        unit = {"payload": "kg", "delay": "s"}
        out = [f"{n}: {self.values[n]:.5g} +- {self.sigma[n]:.2g} {unit.get(n, '(factor)')}"
               for n in self.names]
        drives = (f"drive positions {self.noise['joint_position']:.3g} rad"
                  if "joint_position" in self.noise else "")
        if self.names == ("delay",):  # fitted from the drive positions alone
            return out + [f"noise found: {drives}"]
        out.append(f"condition number of the relative Fisher information {self.condition:.3g}")
        out.append("noise found: P {:.3g} mm, efforts {:.3g} N m".format(
            1e3 * self.noise["P"], self.noise["effort"]) + (", " + drives if drives else ""))
        out.append("RMS misfit P {:.3f} -> {:.3f} mm, efforts {:.3f} -> {:.3f} N m ({} "
                   "simulations)".format(1e3 * self.misfit_before["P"], 1e3 * self.misfit_after["P"],
                                          self.misfit_before["effort"], self.misfit_after["effort"],
                                          self.evaluations))
        return out

    def summary(self) -> dict[str, Any]:
        return {"values": self.values, "sigma": self.sigma, "correlation":
                self.correlation.tolist(), "noise": self.noise, "misfit_before":
                self.misfit_before, "misfit_after": self.misfit_after,
                "evaluations": self.evaluations, "condition": self.condition}


def payload_site(cfg: ManipulatorConfig) -> Payload:
    """Where the fitted payload sits: the spec's payload (its frame, centre of mass and
    inertia), else a point mass at P."""
    if cfg.payload is not None:
        return cfg.payload
    frame = cfg.end_point.frame if cfg.end_point is not None else ""
    if not frame:
        raise ConfigError("--fit payload: the spec has neither a payload nor an end_point frame; "
                          "add `payload: {frame: ..., mass: 0}` to say where it sits")
    offset = cfg.end_point.offset if cfg.end_point is not None else (0.0, 0.0, 0.0)
    return Payload(frame=frame, mass=0.0, com=tuple(offset))


def simulated_signals(model: Any, run: RecordedRun, delay: float = 0.0,
                      ) -> tuple[np.ndarray, np.ndarray]:
    """P and the drive efforts (columns ``model.drive_names``) of ``model`` executing the run's
    trajectory from rest ``delay`` s late (:func:`~flexarm_ros.execution.plant.delayed`),
    noise-free, at the run's measurement instants."""
    from flexarm_ros.execution.plant import delayed

    m = run.measurement
    traj = delayed(run.trajectory.reordered(model.drive_names), delay)
    t = time_grid(m.t[-1], model.config.integrator.step)
    sim = simulate_drives(model, t, *commanded(traj, t))
    return _at(m.t, t, sim.P), _at(m.t, t, sim.moments)


def _drive_positions(run: RecordedRun, delay: float) -> tuple[np.ndarray, np.ndarray]:
    """The measured drive positions of ``run`` and those commanded at its instants by its
    trajectory executed ``delay`` s late (columns: the trajectory's joints), and the commanded
    rates."""
    from flexarm_ros.execution.plant import delayed

    m = run.measurement
    names = list(m.drive_names)
    missing = [j for j in run.trajectory.joint_names if j not in names]
    if missing:
        raise ConfigError(f"--fit delay: the run's joint states lack the drive {missing[0]!r} "
                          "its trajectory commands; record /joint_states of every drive")
    pos, vel, _ = commanded(delayed(run.trajectory, delay), m.t)
    return m.theta[:, [names.index(j) for j in run.trajectory.joint_names]], pos, vel


def fit_delay(runs: list[RecordedRun], max_delay: float = MAX_DELAY
              ) -> tuple[float, float, float]:
    """The command delay tau (s) between a command's receipt and the drives: an output-error
    fit of the drive positions of ``/joint_states`` to the commanded trajectory executed tau s
    late, theta_measured(t) = theta_commanded(t - tau) + noise (the drives follow the command as
    joint_trajectory_controller interpolates it; with a joint spring they are its motor side),
    all runs and drives together; the instants of a run count from the command's receipt. A
    scalar least squares: the misfit on a grid of 1 ms over [0, ``max_delay``], refined by
    bounded Brent around its least. Its standard deviation from the Fisher information,
    sigma_theta / sqrt(sum of the commanded rates squared) (d theta / d tau = -rate), with
    sigma_theta the RMS residual. Returns (tau, its standard deviation, the RMS residual in
    rad). It needs motion: a run at rest says nothing of a delay."""
    from scipy.optimize import minimize_scalar

    if not runs:
        raise ConfigError("identify: no run to fit (give bags with completed trajectories)")

    def misfit(tau: float) -> float:
        return float(sum(np.sum((meas - pos) ** 2) for meas, pos, _ in
                         (_drive_positions(r, tau) for r in runs)))

    grid = np.arange(0.0, max_delay + 5e-4, 1e-3)
    k = int(np.argmin([misfit(tau) for tau in grid]))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    tau = float(minimize_scalar(misfit, bounds=(lo, hi), method="bounded",
                                options={"xatol": 1e-7}).x) if hi > lo else float(grid[k])
    parts = [_drive_positions(r, tau) for r in runs]
    samples = sum(meas.size for meas, _, _ in parts)
    information = sum(float(np.sum(vel**2)) for _, _, vel in parts)
    if not information > 0:
        raise ConfigError("--fit delay: the drives never move in the runs given; fit it from "
                          "a run of a motion")
    rms = float(np.sqrt(misfit(tau) / samples))
    return tau, rms / np.sqrt(information), rms


def _at(t_out: np.ndarray, t: np.ndarray, a: np.ndarray) -> np.ndarray:
    """The columns of ``a`` (on ``t``) interpolated linearly at ``t_out``."""
    return np.column_stack([np.interp(t_out, t, c) for c in a.T])


class _Fit:
    """The output-error problem: parameter vector z -> weighted residuals of every run."""

    def __init__(self, cfg: ManipulatorConfig, runs: list[RecordedRun], names: tuple[str, ...],
                 sigma_P: float, sigma_effort: float) -> None:
        from flexarm_ros.model.builder import build_model

        self.cfg, self.runs, self.names = cfg, runs, names
        self.drive_names = tuple(build_model(cfg).drive_names)
        self.site = payload_site(cfg)
        self.sigma = {"P": sigma_P, "effort": sigma_effort}
        self.evaluations = 0
        self.delay = 0.0  # s: the command delay the runs are simulated with (fit_delay's)

    def start(self, values: dict[str, float] | None = None) -> np.ndarray:
        """z of ``values`` (missing ones: the spec's)."""
        v = {"payload": self.site.mass, **(values or {})}
        return np.array([v.get(n, 1.0) if n == "payload" else math.log(v.get(n, 1.0))
                         for n in self.names])

    def values(self, z: np.ndarray) -> dict[str, float]:
        return {n: (float(v) if n == "payload" else math.exp(v)) for n, v in zip(self.names, z)}

    def plant(self, z: np.ndarray) -> Plant:
        v = self.values(z)
        change = LinkChange(EI=v.get("ei", 1.0), GJ=v.get("gj", 1.0), damping=v.get("damping", 1.0))
        payload = replace(self.site, mass=v["payload"]) if "payload" in v else None
        ks, kd = v.get("joint_stiffness", 1.0), v.get("joint_damping", 1.0)
        joints = tuple(replace(j, stiffness=j.stiffness * ks, damping=j.damping * kd)
                       for j in self.cfg.elastic_joints)
        return Plant(links={ALL_LINKS: change}, payload=payload, joints=joints)

    def signals(self, z: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """(P, efforts) of the model with parameters z at each run's measurement instants."""
        model = plant_model(self.cfg, self.plant(z))
        self.evaluations += 1
        return [simulated_signals(model, run, self.delay) for run in self.runs]

    def misfits(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unweighted misfits of P (m) and the efforts (N m), all runs stacked."""
        sig = self.signals(z)
        dP = np.concatenate([(P - r.measurement.P).ravel() for (P, _), r in zip(sig, self.runs)])
        dM = np.concatenate([(M - r.measurement.efforts[:, self._cols(r)]).ravel()
                             for (_, M), r in zip(sig, self.runs)])
        return dP, dM

    def _cols(self, run: RecordedRun) -> list[int]:
        names = list(run.measurement.drive_names)
        return [names.index(d) for d in self.drive_names]

    def residuals(self, z: np.ndarray) -> np.ndarray:
        key = z.tobytes()
        if key not in self._latest:
            dP, dM = self.misfits(z)
            self._latest = {key: np.r_[dP / self.sigma["P"], dM / self.sigma["effort"]]}
        return self._latest[key]

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        """Forward differences, one simulation of every run per parameter: steps of 1e-3 in
        the logarithm of a factor (0.1 %) and of 1e-3 max(1, m) kg in the payload's mass."""
        r0 = self.residuals(z)
        cols = []
        for k, name in enumerate(self.names):
            h = 1e-3 * max(1.0, abs(z[k])) if name == "payload" else 1e-3
            e = z.copy()
            e[k] += h
            dP, dM = self.misfits(e)
            cols.append((np.r_[dP / self.sigma["P"], dM / self.sigma["effort"]] - r0) / h)
        return np.column_stack(cols)

    _latest: dict = {}


def identify(cfg: ManipulatorConfig, runs: list[RecordedRun], fit: tuple[str, ...] = (
        "ei", "damping", "payload"), *, sigma_P: float = 1e-4, sigma_effort: float = 0.5,
             max_evaluations: int = 60, start: dict[str, float] | None = None
             ) -> Identification:
    """Fit the parameters ``fit`` (of :data:`PARAMETERS`) of ``cfg`` to ``runs`` (see the
    module docstring); ``sigma_P`` (m) and ``sigma_effort`` (N m): the noise levels that weigh
    the signals against each other (re-estimated from the residuals for the uncertainties);
    ``start``: values to start from (an earlier fit's; default: the spec's)."""

    names = tuple(dict.fromkeys(fit))
    unknown = [n for n in names if n not in PARAMETERS]
    if unknown or not names:
        raise ConfigError(f"--fit: {list(unknown) or '(nothing)'}: name some of {list(PARAMETERS)}, "
                          "comma-separated (e.g. ei,damping,payload)")
    if not runs:
        raise ConfigError("identify: no run to fit (give bags with completed trajectories)")
    joint_names = [n for n in names if n.startswith("joint_")]
    if joint_names and not cfg.elastic_joints:
        raise ConfigError(f"--fit {joint_names[0]}: the spec has no joint spring; add "
                          "`flexible_joints: {JOINT: {stiffness: ..., damping: ...}}` with the "
                          "gearbox's catalogue values (the start of the fit)")
    if "joint_damping" in names and not all(j.damping > 0 for j in cfg.elastic_joints):
        raise ConfigError("--fit joint_damping: a joint spring of the spec has damping 0; give "
                          "it a positive catalogue value (the fit scales it)")
    delay = fit_delay(runs) if "delay" in names else None  # the drive positions carry it alone
    if delay is not None and len(names) == 1:
        return _delay_only(cfg, delay)
    problem = _Fit(cfg, runs, tuple(n for n in names if n != "delay"), sigma_P, sigma_effort)
    problem.delay = delay[0] if delay is not None else 0.0
    ident = _parameter_fit(problem, start, max_evaluations)
    return ident if delay is None else _with_delay(ident, delay, names)


def _delay_only(cfg: ManipulatorConfig, delay: tuple[float, float, float]) -> Identification:
    """The identification of the command delay alone (:func:`fit_delay`'s (tau, sigma, RMS))."""
    tau, sd, rms = delay
    return Identification(names=("delay",), values={"delay": tau}, sigma={"delay": sd},
                          correlation=np.ones((1, 1)), noise={"P": math.nan, "effort": math.nan,
                                                              "joint_position": rms},
                          misfit_before={"P": math.nan, "effort": math.nan},
                          misfit_after={"P": math.nan, "effort": math.nan}, evaluations=0,
                          config=cfg, delay=tau)


def _with_delay(ident: Identification, delay: tuple[float, float, float],
                names: tuple[str, ...]) -> Identification:
    """``ident`` (the other parameters, fitted with the runs executed ``delay[0]`` s late) with
    the delay among its values, in the order of ``names``; uncorrelated with the others (it
    is fitted from the drive positions alone, which the others do not change)."""
    tau, sd, rms = delay
    values, sigma = {**ident.values, "delay": tau}, {**ident.sigma, "delay": sd}
    k = len(ident.names)
    corr = np.eye(k + 1)
    corr[:k, :k] = ident.correlation
    order = [(ident.names + ("delay",)).index(n) for n in names]
    return replace(ident, names=names, values={n: values[n] for n in names},
                   sigma={n: sigma[n] for n in names}, correlation=corr[np.ix_(order, order)],
                   noise={**ident.noise, "joint_position": rms}, delay=tau)


def _parameter_fit(problem: _Fit, start: dict[str, float] | None, max_evaluations: int,
                   ) -> Identification:
    """The output-error fit of ``problem``'s parameters from ``start`` (module docstring)."""
    from scipy.optimize import least_squares

    cfg, names = problem.cfg, problem.names
    sigma_P, sigma_effort = problem.sigma["P"], problem.sigma["effort"]
    before = problem.misfits(problem.start())
    z0 = problem.start(start)
    scale = np.array([max(1.0, problem.site.mass) if n == "payload" else 0.1 for n in names])
    # factors between 1/FACTOR_RANGE and FACTOR_RANGE times the spec's: a run that hardly sees
    # a joint spring must not send it to zero stiffness (a damper); the mass is unbounded
    wide = math.log(FACTOR_RANGE)
    lower = np.array([-np.inf if n == "payload" else -wide for n in names])
    z0 = np.clip(z0, lower + 1e-9, -lower - 1e-9)
    res = least_squares(problem.residuals, z0, jac=problem.jacobian, method="trf", x_scale=scale,
                        bounds=(lower, -lower), ftol=1e-10, xtol=1e-10, max_nfev=max_evaluations)
    dP, dM = problem.misfits(res.x)
    noise = {"P": float(np.sqrt(np.mean(dP**2))), "effort": float(np.sqrt(np.mean(dM**2)))}
    nP = dP.size
    J = res.jac.copy()  # d residual / dz, the residual weighted by the assumed sigmas
    J[:nP] *= sigma_P / max(noise["P"], 1e-300)
    J[nP:] *= sigma_effort / max(noise["effort"], 1e-300)
    cov_z = np.linalg.pinv(J.T @ J)
    values = problem.values(res.x)
    # the factors are exp(z): d value = value dz
    grad = np.array([1.0 if n == "payload" else values[n] for n in names])
    cov = cov_z * np.outer(grad, grad)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    corr = cov / np.outer(np.where(sd > 0, sd, 1.0), np.where(sd > 0, sd, 1.0))
    rms = lambda a: float(np.sqrt(np.mean(a**2)))
    from flexarm_ros.execution.plant import plant_config

    ident_plant = problem.plant(res.x)
    return Identification(
        names=names, values=values, sigma=dict(zip(names, sd.tolist())), correlation=corr,
        noise=noise, misfit_before={"P": rms(before[0]), "effort": rms(before[1])},
        misfit_after={"P": noise["P"], "effort": noise["effort"]}, evaluations=problem.evaluations,
        payload=ident_plant.payload, config=plant_config(cfg, ident_plant),
        condition=relative_condition(cov, names, values))


def relative_condition(cov: np.ndarray, names: tuple[str, ...], values: dict[str, float]
                       ) -> float:
    """The condition number of the Fisher information (the inverse of ``cov``) in relative
    units: each factor per its value, the payload per max(|m|, 1 kg). Large when some
    combination of the values is far less determined than another (the excitation's measure)."""
    scale = np.array([max(abs(values[n]), 1.0) if n == "payload" else abs(values[n])
                      for n in names])
    rel = cov / np.outer(scale, scale)
    return float(np.linalg.cond(rel)) if np.isfinite(rel).all() else math.inf


def identified_spec(spec_path: str | Path, cfg: ManipulatorConfig, ident: Identification
                    ) -> str:
    """The spec file ``spec_path`` rewritten with the identified values (a mapping to dump
    as YAML): EI and GJ by scaling each flexible link's Young's modulus / shear modulus (a
    section's material made explicit) or its stiffness entries, the damping per link, the
    payload, the joint springs; its URDF and motion as absolute paths; the values with their
    uncertainties in a comment at its top."""
    import yaml

    from flexarm_ros.description.fields import read_yaml

    p = Path(spec_path)
    data = read_yaml(p, "flexible-link spec")
    for key in ("urdf", "motion"):
        if isinstance(data.get(key), str):
            data[key] = str((p.parent / data[key]).resolve())
    v = ident.values
    kE, kG, kd = v.get("ei", 1.0), v.get("gj", 1.0), v.get("damping", 1.0)
    links = data.get("flexible_links") or {}
    by_name = {b.name: b for b in cfg.links}
    top_material = data.get("material")
    for name, entry in links.items():
        b = by_name[str(name)]
        entry["damping"] = cfg.link_settings(b).damping * kd
        if "stiffness" in entry:
            s = entry["stiffness"]
            for k in ("EI", "EI_y", "EI_z"):
                if k in s:
                    s[k] = float(s[k]) * kE
            if "GJ" in s:
                s["GJ"] = float(s["GJ"]) * kG
        else:
            mat = dict(entry.get("material") or top_material or {})
            E = float(mat["youngs_modulus"])
            nu = float(mat.get("poisson_ratio", 0.3))
            G = float(mat.get("shear_modulus", E / (2.0 * (1.0 + nu))))
            mat["youngs_modulus"], mat["shear_modulus"] = E * kE, G * kG
            entry["material"] = mat
    if any(n.startswith("joint_") for n in ident.names) and ident.config is not None:
        data["flexible_joints"] = {j.joint: {"stiffness": float(j.stiffness),
                                             "damping": float(j.damping)}
                                   for j in ident.config.elastic_joints}
    if ident.payload is not None:
        pl = ident.payload
        data["payload"] = {"frame": pl.frame, "mass": float(pl.mass), "com": list(pl.com),
                           "inertia": [list(r) for r in pl.inertia]}
    head = [f"# identified by `flexarm identify` from {spec_path} (one standard deviation, "
            "Fisher information):"] + [f"#   {line}" for line in ident.lines()]
    return "\n".join(head) + "\n" + yaml.safe_dump(data, sort_keys=False)
