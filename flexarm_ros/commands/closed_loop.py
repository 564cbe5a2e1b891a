"""The closed-loop subcommands of ``flexarm`` (docs/closed_loop.md): ``simulate --plant``,
``learn`` and ``identify``. Their bodies live here; :mod:`flexarm_ros.cli` registers them.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from flexarm_ros.description.paths import shipped
from flexarm_ros.errors import ConfigError


def simulate_on_plant(args: argparse.Namespace) -> int:
    """``flexarm simulate --plant FILE``: the motion (or ``--trajectory CSV``) executed on the
    plant; with ``--record DIR`` a run directory for ``learn`` / ``identify``."""
    from flexarm_ros.cli import _default_motion, _model_config
    from flexarm_ros.description.motion import load_motion
    from flexarm_ros.execution.checks import nominal_samples
    from flexarm_ros.execution.metrics import path_metrics, trapezoid
    from flexarm_ros.execution.plant import load_plant, plant_model, run_on_plant
    from flexarm_ros.execution.recorded import write_run
    from flexarm_ros.trajectory import JointTrajectory

    if not args.plant:
        raise ConfigError("--trajectory/--record: give --plant FILE (the run is executed on a plant)")
    cfg = _model_config(args)
    plant = load_plant(shipped(args.plant, "plants", "--plant"))
    model = plant_model(cfg.with_integrator(step=args.step) if args.step else cfg, plant)
    motion = load_motion(_default_motion(args), drives=model.drive_names,
                         prismatic=model.prismatic_drives)
    if args.trajectory:
        traj = JointTrajectory.from_csv(args.trajectory)
    else:
        traj = nominal_samples(model, motion)
    hold = args.hold if args.hold is not None else max(0.0, motion.simulated_time - motion.duration)
    run = run_on_plant(model, plant, traj, hold, run=args.run, rate=args.rate or 50.0)
    sim = run.truth
    s = path_metrics(sim.P, sim.P_rigid, trapezoid(sim.t) / sim.t[-1])
    print(f"plant {plant.name} ({plant.description or 'no description'}): n = {model.n}, step "
          f"{sim.t[1] - sim.t[0]:g} s, delay {plant.delay:g} s; executed "
          f"{'the trajectory ' + str(args.trajectory) if args.trajectory else 'the motion'} + "
          f"{hold:g} s hold: P vs the rigid arm at the commanded angles: max 3D error "
          f"{1e3 * s['max_3d_error_m']:.2f} mm, RMS {1e3 * s['rms_3d_error_m']:.2f} mm (truth)")
    if args.trajectory:
        from flexarm_ros.planner.ilc import plant_metrics

        m = plant_metrics(model, motion, traj, sim)
        print(f"against the motion's desired path (the rigid arm at the nominal angles, after "
              f"a {traj.duration - motion.duration:g} s approach): RMS 3D error "
              f"{1e3 * m['rms_3d_error_m']:.3f} mm, max {1e3 * m['max_3d_error_m']:.3f} mm; "
              f"residual vibration {1e3 * m['peak_residual_P_vibration_m']:.4f} mm about the "
              f"plant's rest, which is {1e3 * m['final_P_offset_m']:.3f} mm from the path's end")
    if args.record:
        d = write_run(args.record, traj, run.measurement, {
            "plant": plant.name, "plant_text": plant.text, "run": args.run, "hold_s": hold,
            "rate_hz": float(args.rate or 50.0)})
        print(f"run recorded: {d / 'trajectory.csv'}, {d / 'measurement.csv'}, {d / 'run.json'}")
    if args.out:
        from flexarm_ros.cli import write_simulation_csv

        write_simulation_csv(sim, args.out)
        print(f"time histories (truth) written to {args.out}")
    return 0


def cmd_learn(args: argparse.Namespace) -> int:
    """``flexarm learn RUN...``: the next feedforward from the measured error of the last run."""
    from flexarm_ros.cli import _default_motion, _model_config, plan_settings
    from flexarm_ros.description.motion import load_motion
    from flexarm_ros.execution.checks import within_joint_limits
    from flexarm_ros.execution.recorded import read_runs
    from flexarm_ros.model import build_model
    from flexarm_ros.planner.ilc import Learner, LearningSettings
    from flexarm_ros.planner.settings import settings_to_dict
    from flexarm_ros.trajectory import validate

    cfg = _model_config(args)
    model = build_model(cfg)
    runs = [r for source in args.runs for r in read_runs(source, tuple(model.drive_names))]
    identified = None
    if args.identify:
        from flexarm_ros.identify import identify

        extra = [r for source in args.excitation for r in read_runs(source, tuple(model.drive_names))]
        identified = identify(cfg, extra + runs, tuple(n.strip() for n in args.identify.split(",")))
        model = build_model(identified.config)
        values = identified.lines()[:len(identified.names)]
        print("identified from {} run(s): {}".format(len(runs), "; ".join(values)))
    motion = load_motion(_default_motion(args), drives=model.drive_names,
                         prismatic=model.prismatic_drives)
    settings = plan_settings(args)
    learner = Learner(model, motion, settings, LearningSettings(
        damping=args.damping, noise=args.noise_p, trust=args.trust, smooth=args.smooth,
        rms=args.rms))
    xs = [learner.decision_vector(r.trajectory) for r in runs]
    for x, r in zip(xs[:-1], runs[:-1]):
        if args.trust > 0:  # the trust region's state: the earlier runs learned from again
            learner.next(x, r.measurement)
        else:
            learner.remember(x, r.measurement)
    before = learner.cost(runs[-1].measurement)
    x_next = learner.next(xs[-1], runs[-1].measurement)
    traj = learner.trajectory(x_next)
    validate(traj, settings.limits)
    within_joint_limits(model, traj, "learn: the next trajectory")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    traj.to_csv(out / "trajectory.csv")
    errors = learner.errors(runs[-1].measurement)
    rms = float(np.sqrt(np.mean(np.sum(learner.measured_path_error(runs[-1].measurement) ** 2, 1))))
    summary = {"runs": [str(s) for s in args.runs], "measured_cost": before,
               "measured_rms_3d_error_m": rms, "halved": learner.halved,
               "reverted_to_the_best_run": learner.reverted, "trust_radius": learner.radius,
               "rho": None if np.isnan(learner.rho) else learner.rho,
               "at_noise_floor": learner.at_floor,
               "settings": settings_to_dict(learner.settings), "error_entries": int(errors.size),
               "identified": identified.summary() if identified else None}
    (out / "learn.json").write_text(json.dumps(summary, indent=2))
    outcome = ("its step was too long: halved back" if learner.halved else "it got worse: "
               "a shorter step from the best run" if learner.reverted else "at the noise floor: "
               "the same trajectory again" if learner.at_floor else "next step taken")
    print(f"learned from {len(runs)} run(s): the last one's measured cost {before:.4e}, RMS 3D "
          f"error of P {1e3 * rms:.2f} mm (measured, noise included); "
          f"{outcome}; "
          f"written: {out / 'trajectory.csv'}, {out / 'learn.json'}")
    return 0


def cmd_identify(args: argparse.Namespace) -> int:
    """``flexarm identify BAG... --fit ei,damping,payload``: an identified flexible.yaml."""
    from flexarm_ros.cli import _model_config, _spec_and_urdf
    from flexarm_ros.description.paths import PAPER_ARM, default_config_dir
    from flexarm_ros.execution.recorded import read_runs
    from flexarm_ros.identify import identified_spec, identify
    from flexarm_ros.model import build_model

    cfg = _model_config(args)
    drives = tuple(build_model(cfg).drive_names)
    runs = [r for source in args.runs for r in read_runs(source, drives)]
    fit = tuple(n.strip() for n in args.fit.split(",") if n.strip())
    ident = identify(cfg, runs, fit, sigma_P=args.sigma_p, sigma_effort=args.sigma_effort)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    spec, _ = _spec_and_urdf(args)
    spec = spec or default_config_dir() / PAPER_ARM
    (out / "flexible.yaml").write_text(identified_spec(spec, cfg, ident))
    (out / "identification.json").write_text(json.dumps(
        {"runs": [str(s) for s in args.runs], "fit": list(fit), **ident.summary()}, indent=2))
    text = [f"identified from {len(runs)} run(s) of {', '.join(map(str, args.runs))} (n = "
            f"{build_model(cfg).n}):"] + [f"  {line}" for line in ident.lines()]
    (out / "report.txt").write_text("\n".join(text) + "\n")
    fit_figure(cfg, ident.config, runs[0], out / "fit.png", ident.delay)
    print("\n".join(text))
    print(f"written: {out / 'flexible.yaml'}, identification.json, report.txt, fit.png")
    return 0


def fit_figure(before, after, run, path: Path, delay: float = 0.0) -> None:
    """Measured against simulated (the spec ``before``, the identified arm ``after`` with the
    identified command ``delay``, s) for one run: the coordinates of P less their start, and
    the drive efforts."""
    from flexarm_ros.identify import simulated_signals
    from flexarm_ros.model import build_model
    from flexarm_ros.plots import figure

    m = run.measurement
    sims = {label: simulated_signals(build_model(c), run, lag) for label, c, lag in
            (("spec", before, 0.0), ("identified", after, delay))}
    drives = list(build_model(before).drive_names)
    cols = [drives.index(d) for d in drives[:3]]
    fig = figure((15, 7))
    axes = fig.subplots(2, 3, sharex=True)
    for k, ax in enumerate(axes[0]):
        ax.plot(m.t, 1e3 * (m.P[:, k] - m.P[0, k]), "k.", ms=1.5, label="measured")
        for style, (label, (P, _)) in zip(("C1--", "C0"), sims.items()):
            ax.plot(m.t, 1e3 * (P[:, k] - m.P[0, k]), style, lw=1, label=label)
        ax.set(title=f"P {'xyz'[k]} - its start", ylabel="mm")
    names = list(m.drive_names)
    for ax, c in zip(axes[1], cols):
        ax.plot(m.t, m.efforts[:, names.index(drives[c])], "k.", ms=1.5, label="measured")
        for style, (label, (_, M)) in zip(("C1--", "C0"), sims.items()):
            ax.plot(m.t, M[:, c], style, lw=1, label=label)
        ax.set(title=f"effort {drives[c]}", ylabel="N m", xlabel="t [s]")
    axes[0][0].legend(fontsize=8)
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def plan_options(sp: argparse.ArgumentParser) -> None:
    """The planner options ``learn`` shares with ``flexarm plan`` (the runs' trajectories must
    have been planned with them): --preset, --knots, --drives; the others keep the preset's."""
    sp.add_argument("--preset", help="the preset the runs were planned with (default full)")
    sp.add_argument("--knots", type=int, help="n3 the runs were planned with")
    sp.add_argument("--drives", help="comma-separated corrected drives the runs were planned "
                    "with (URDF joint names)")
    sp.set_defaults(method=None, objective=None, boundary=None, residual_time=None,
                    max_evaluations=None, step=None, rate=None, max_velocity=None,
                    max_acceleration=None)


def add_parsers(sub, common, simulate: argparse.ArgumentParser) -> None:
    """Register ``learn`` and ``identify`` on the subparsers ``sub`` (``common``: the robot
    options of every subcommand) and the plant options of ``simulate``."""
    add_plant_options(simulate)
    le = sub.add_parser("learn", help="the next feedforward from the measured error of the last "
                        "run (model-based iterative learning control)")
    common(le)
    le.add_argument("runs", nargs="+", help="run directories (flexarm simulate --plant ... "
                    "--record DIR) or simulator bags, oldest first; the last one is learned from")
    le.add_argument("--motion", help="the motion the runs executed (default: the robot's)")
    plan_options(le)
    le.add_argument("--identify", help="first identify these parameters from the runs "
                    "(e.g. ei,damping,payload) and learn with the identified model")
    le.add_argument("--excitation", action="append", default=[], metavar="RUN",
                    help="with --identify: a run of another motion (the excitation, "
                    "config/motions/identification.yaml) to identify from too; repeatable")
    le.add_argument("--damping", type=float, default=0.0,
                    help="regularisation mu of the learning step, on top of the trust region "
                    "(default 0; larger: smaller steps, for a model trusted less)")
    le.add_argument("--trust", type=float, default=0.0,
                    help="a trust region judged by the measured cost, its first radius this "
                    "share of the measured error (e.g. 0.5; for a model that may be wrong: "
                    "every run is judged by the measurement, a worse one is not built on; "
                    "default 0: the step halved back after a worse run)")
    le.add_argument("--smooth", type=int, default=0,
                    help="with --trust: the first steps within this many values per drive "
                    "(a low-pass on the update; default 0: all the knots)")
    le.add_argument("--rms", action="store_true",
                    help="with --trust: a run counts as better only if its measured RMS error "
                    "of P is lower too (the runs learned from then monotone in both)")
    le.add_argument("--noise-p", type=float, default=1e-4,
                    help="standard deviation of the measured P, m (the tracker's; default 1e-4): "
                    "near this noise floor the steps shrink (0: no such damping)")
    le.add_argument("--out", default="out/learn", help="output directory (default out/learn)")
    le.set_defaults(func=cmd_learn)

    ide = sub.add_parser("identify", help="fit the spec's EI, GJ, damping and payload to "
                         "recorded runs (output error)")
    common(ide)
    ide.add_argument("runs", nargs="+", help="simulator bags or run directories")
    ide.add_argument("--fit", default="ei,damping,payload",
                     help="comma-separated parameters: ei, gj, damping, payload, joint_stiffness, "
                     "joint_damping, delay (the command delay, s, from the drive positions "
                     "against the command; default ei,damping,payload)")
    ide.add_argument("--sigma-p", type=float, default=1e-4,
                     help="assumed noise of P, m (weighs P against the efforts; default 1e-4)")
    ide.add_argument("--sigma-effort", type=float, default=0.5,
                     help="assumed noise of the efforts, N m (default 0.5)")
    ide.add_argument("--out", default="out/identify", help="output directory")
    ide.set_defaults(func=cmd_identify)


def add_plant_options(s: argparse.ArgumentParser) -> None:
    """``flexarm simulate``'s options for a run on a plant."""
    s.add_argument("--plant", help="plant YAML (config/plants/*.yaml): run on an arm that differs "
                   "from the spec, measured with its noise (docs/closed_loop.md)")
    s.add_argument("--trajectory", help="with --plant: a trajectory CSV (a plan's) to execute "
                   "instead of the motion")
    s.add_argument("--hold", type=float, help="with --plant: s held after the end (default: "
                   "the motion's simulated_time - duration)")
    s.add_argument("--record", help="with --plant: a run directory to write (for learn/identify)")
    s.add_argument("--run", type=int, default=0, help="with --plant: the run number (seeds its "
                   "noise)")
    s.add_argument("--rate", type=float, help="with --plant: measurement rate, Hz (default 50)")
