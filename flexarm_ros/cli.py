"""The ``flexarm`` command: inspect the model, simulate a motion, plan a compensated trajectory.

Angles on the command line and in motion files are in degrees; everything else is SI.
Errors exit with status 2 and one line ``flexarm: error: ...``.
"""

from __future__ import annotations

import argparse
import csv
import json
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from flexarm_ros.commands import closed_loop
from flexarm_ros.description.motion import load_motion
from flexarm_ros.description.paths import default_motion_file, shipped
from flexarm_ros.description.spec import ManipulatorConfig, load_manipulator
from flexarm_ros.errors import ConfigError


def _spec_and_urdf(args: argparse.Namespace) -> tuple[Path | None, str | None]:
    """(flexible spec, URDF file) from --robot DIR-or-URDF-or-SPEC and --flexible SPEC: a
    directory holds flexible.yaml (naming its URDF); a URDF without a spec is a rigid robot."""
    spec = getattr(args, "flexible", None) or getattr(args, "config", None)
    spec = shipped(spec, "robots", "--flexible") if spec else None
    robot = getattr(args, "robot", None)
    urdf = None
    if robot:
        r = shipped(robot, "robots", "--robot")
        if r.is_dir():
            spec = spec or r / "flexible.yaml"
        elif r.suffix in (".yaml", ".yml"):
            spec = spec or r
        else:
            urdf = str(r)
    return (Path(spec) if spec else None), urdf


def _default_motion(args: argparse.Namespace) -> Path | None:
    """--motion (a path or a shipped motion's name), else the robot's default motion
    (:func:`~flexarm_ros.description.paths.default_motion_file`: its spec's ``motion:``, or
    motion.yaml next to its spec)."""
    if getattr(args, "motion", None):
        return shipped(args.motion, "motions", "--motion")
    spec, urdf = _spec_and_urdf(args)
    if spec is None and urdf is not None:
        raise ConfigError("--motion: a URDF without a spec has no default motion; give --motion "
                          "FILE naming its joints")
    motion = default_motion_file(spec)
    if motion is None:
        raise ConfigError(f"--motion: {spec} names no motion (motion:) and has no motion.yaml "
                          "beside it; give --motion FILE naming the robot's joints")
    return motion


def _model_config(args: argparse.Namespace):
    spec, urdf = _spec_and_urdf(args)
    if urdf is not None and spec is None:  # a URDF alone: every link rigid
        path = Path(urdf)
        if not path.is_file():
            raise ConfigError(f"--robot: URDF file {urdf!r} does not exist")
        cfg = ManipulatorConfig(urdf=path.read_text(), urdf_source=str(path))
    else:
        cfg = load_manipulator(spec, urdf=urdf)
    changes = {}
    if getattr(args, "n", None) is not None:
        changes["n"] = args.n
    if getattr(args, "variant", None):
        changes["variant"] = args.variant
    return cfg.with_flexible(**changes) if changes else cfg


def cmd_model(args: argparse.Namespace) -> int:
    from flexarm_ros.model import build_model, describe

    data = describe(build_model(_model_config(args)))
    if args.json:
        json.dump(data, sys.stdout, indent=2)
        print()
    else:
        print(f"RFE model: n = {data['n']} sdes, {len(data['coordinates'])} coordinates, "
              f"total mass {data['total_mass']:.3f} kg")
        for b in data["bodies"]:
            axes = ", ".join(j["coordinate"] for j in b["joints"])
            print(f"  {b['name']:<8} parent {b['parent']:<8} m = {b['mass']:8.4f} kg  via {axes}")
        for f in data["flexible_coordinates"]:
            print(f"  {f['name']:<10} c = {f['stiffness']:10.2f} N m/rad  d = {f['damping']:.3f}")
    return 0


def simulation_columns(drives: Sequence[str]) -> list[str]:
    """CSV columns before the flexible coordinates (drives by URDF joint name)."""
    return (["t_s"] + [f"{d}_rad" for d in drives]
            + ["P_x_m", "P_y_m", "P_z_m", "P_rigid_x_m", "P_rigid_y_m", "P_rigid_z_m",
               "r_P_m", "r_P_rigid_m", "tip_defl_x_m", "tip_defl_y_m", "tip_defl_z_m"]
            + [f"M_{d}_Nm" for d in drives])


def write_simulation_csv(sim, path: str | Path) -> None:
    """One row per output step: time, drive angles, P, rigid P, radii, tip deflection (of the
    first flexible link, in its undeformed frame), drive moments, then the flexible coordinates
    (rad; prismatic drives in m and N)."""
    header = simulation_columns(sim.drive_names) + [f"{n}_rad" for n in sim.flex_names]
    rows = np.column_stack([sim.t, sim.theta, sim.P, sim.P_rigid, sim.radius, sim.radius_rigid,
                            sim.tip_deflection, sim.moments, sim.phi])
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(np.round(rows, 10).tolist())


def cmd_simulate(args: argparse.Namespace) -> int:
    from flexarm_ros.execution.checks import nominal_samples, simulated_drives, within_joint_limits
    from flexarm_ros.execution.metrics import path_metrics, trapezoid
    from flexarm_ros.model import build_model, simulate
    from flexarm_ros.planner.budget import check_simulation

    if args.plant or args.trajectory or args.record:  # the real arm: docs/closed_loop.md
        return closed_loop.simulate_on_plant(args)
    cfg = _model_config(args)
    model = build_model(cfg.with_integrator(step=args.step) if args.step else cfg)
    motion = load_motion(_default_motion(args), drives=model.drive_names, prismatic=model.prismatic_drives)
    within_joint_limits(model, nominal_samples(model, motion), "--motion")  # before simulating
    check_simulation(model, args.duration or motion.simulated_time, model.config.integrator.step,
                     bool(args.out), 1e9 * args.memory_budget)
    sim = simulate(model, motion, t_end=args.duration)
    within_joint_limits(model, simulated_drives(sim), "simulate: the drive moments M (eq. 5)")
    s = path_metrics(sim.P, sim.P_rigid, trapezoid(sim.t) / sim.t[-1])  # vs the rigid arm
    if args.out:
        write_simulation_csv(sim, args.out)
    tip = float(np.linalg.norm(sim.tip_deflection, axis=1).max())
    print(f"simulated {sim.t[-1]:.2f} s, n = {model.n}, {sim.variant}, step {sim.t[1] - sim.t[0]:g} s:"
          f" max tip deflection {tip * 1e3:.1f} mm; P vs the rigid arm at the same angles: max"
          f" radial error {s['max_radial_error_m'] * 1e3:.1f} mm, max 3D error"
          f" {s['max_3d_error_m'] * 1e3:.1f} mm, RMS 3D error {s['rms_3d_error_m'] * 1e3:.1f} mm;"
          f" wall {sim.wall_time:.3f} s")
    if args.plot:
        from flexarm_ros.plots import plot_simulation

        plot_simulation(sim, args.plot)
        print(f"plot written to {args.plot}")
    if args.out:
        print(f"time histories written to {args.out}")
    return 0


def plan_settings(args: argparse.Namespace):
    """PlanSettings from ``--preset`` and the command-line overrides (degrees nowhere here)."""
    from flexarm_ros.planner.settings import DEFAULT_PRESET, settings_with_overrides

    args.preset = args.preset or DEFAULT_PRESET
    return settings_with_overrides(args.preset, {
        "method": args.method, "knots": args.knots, "objective": args.objective,
        "boundary": args.boundary, "residual_time": args.residual_time,
        "max_evaluations": args.max_evaluations, "step": args.step, "sample_rate": args.rate,
        "drives": args.drives, "max_velocity": args.max_velocity,
        "max_acceleration": args.max_acceleration, "memory_budget": 1e9 * args.memory_budget},
        preset_field="--preset")


def cmd_train(args: argparse.Namespace) -> int:
    """``flexarm train DIR --out MODEL``: fit the learned planner to a library, validated."""
    from flexarm_ros.model import build_model
    from flexarm_ros.planner.learned_train import train

    if not 0 <= args.held_out < 1:
        raise ConfigError(f"--held-out: {args.held_out} must be in [0, 1)")
    if args.evaluate is not None and args.evaluate < 0:
        raise ConfigError(f"--evaluate: {args.evaluate} must be >= 0")
    model = build_model(_model_config(args))  # its own payload; each item adds its own at P
    planner, report = train(args.library, model, preset=args.preset, held_out=args.held_out,
                            evaluate=args.evaluate, seed=args.seed,
                            weighted=args.metric == "hessian",
                            progress=lambda line: print(line, file=sys.stderr, flush=True))
    path = planner.save(args.out)
    print("\n".join(report.lines()))
    print(f"written: {path}")
    return 0


def cmd_plan(args: argparse.Namespace) -> int:
    """``flexarm plan``: :func:`flexarm_ros.commands.plan.cmd_plan`."""
    from flexarm_ros.commands.plan import cmd_plan as plan_command

    return plan_command(args)


def cmd_batch(args: argparse.Namespace) -> int:
    """``flexarm batch``: plan every item of a grid on Ray into a library directory."""
    from flexarm_ros.planner.batch import run_batch, run_serial
    from flexarm_ros.planner.library import load_grid

    if args.workers is not None and args.workers < 0:
        raise ConfigError(f"--workers: {args.workers} must be >= 1 (0: a serial loop, no Ray)")
    grid = load_grid(shipped(args.grid, "grids", "--grid"))
    print(f"batch {args.grid}: {len(grid.items)} items, presets {sorted(grid.settings)}, "
          f"library {args.out}", file=sys.stderr)
    if args.workers == 0:
        report = run_serial(grid, args.out)
    else:
        report = run_batch(grid, args.out, address=args.address, workers=args.workers)
    print("\n".join(report.lines()))
    return 0


def cmd_urdf(args: argparse.Namespace) -> int:
    from flexarm_ros.model import build_model
    from flexarm_ros.model.publish import build_urdf

    text = build_urdf(build_model(_model_config(args)), meshes=args.meshes)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text)
        print(f"URDF written to {args.out}")
    else:
        sys.stdout.write(text)
    return 0


def cmd_compile(args: argparse.Namespace) -> int:
    """``flexarm compile``: :func:`flexarm_ros.warmup.compile_command`."""
    from flexarm_ros.warmup import compile_command

    return compile_command(args.force, main)


def cmd_report(args: argparse.Namespace) -> int:
    from flexarm_ros.report import write_report

    out = args.out or str(Path(args.bag) / "report")
    report = write_report(args.bag, out)
    print(report.text)
    print("written: " + ", ".join(str(p) for p in report.files))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="flexarm", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--robot", help="robot directory (with flexible.yaml), URDF file or spec "
                        "(default: config/robots/paper_arm, the paper's arm)")
        sp.add_argument("--flexible", help="flexible-link spec YAML (which URDF links are beams)")
        sp.add_argument("--config", help=argparse.SUPPRESS)  # the old name of --flexible
        sp.add_argument("--n", type=int, help="number of spring-damping elements of every "
                        "flexible link")
        sp.add_argument("--variant", choices=["nonlinear", "linear"], help="eq. 2 or eq. 3 model")
        sp.add_argument("--memory-budget", type=float, default=1.0, help="GB one request may "
                        "need (counted before any work: planner.budget; default 1)")

    m = sub.add_parser("model", help="print the discretised model (bodies, joints, stiffness)")
    common(m)
    m.add_argument("--json", action="store_true", help="as JSON, to rebuild it in another engine")
    m.set_defaults(func=cmd_model)

    s = sub.add_parser("simulate", help="simulate a motion file (angles in degrees)")
    common(s)
    s.add_argument("--motion", help="motion YAML (default: motion.yaml beside the robot's spec; the "
                   "paper arm: config/motions/paper_90.yaml)")
    s.add_argument("--duration", type=float, help="simulated time in s (default: the motion's)")
    s.add_argument("--step", type=float, help="integrator step in s (default: the config's)")
    s.add_argument("--out", help="CSV file for the time histories")
    s.add_argument("--plot", help="PNG file for a plot of P and the deflection")
    s.set_defaults(func=cmd_simulate)
    closed_loop.add_parsers(sub, common, s)  # simulate --plant, learn, identify
    pl = sub.add_parser("plan", help="plan the drive corrections that compensate the flexibility")
    common(pl)
    pl.add_argument("--motion", help="motion YAML (default: motion.yaml beside the robot's spec; the "
                   "paper arm: config/motions/paper_90.yaml)")
    pl.add_argument("--task", help="task YAML in space (config/tasks/*.yaml: PTP, LIN, CIRC); "
                    "plans uncompensated, static and full compensation of P along its path")
    pl.add_argument("--preset", help="full (the default: drives 1-3, 3D error + residual "
                    "vibration) | paper (section 3 as published) | robust (full with n3 = 20, "
                    "planned with --robust)")
    pl.add_argument("--method", choices=["nelder-mead", "least-squares", "learned",
                                         "learned+refine"],
                    help="the optimiser, or the learned planner (--model) alone or as its start")
    pl.add_argument("--model", help="learned-planner file (flexarm train) for --method learned")
    pl.add_argument("--knots", type=int, help="n3: decisive values per corrected drive")
    pl.add_argument("--drives", help="comma-separated drives to correct, by URDF joint name (the "
                    "paper arm: theta1,theta2,theta3; default: the preset's, 'full' = the robot's "
                    "first three drives)")
    pl.add_argument("--objective", choices=["radial", "p3d"], help="eq. 8 or the 3D error of P")
    pl.add_argument("--boundary", choices=["natural", "rest"], help="paper's spline or rest-to-rest")
    pl.add_argument("--residual-time", type=float, help="s after the motion in the objective")
    pl.add_argument("--max-evaluations", type=int, help="budget of simulations")
    pl.add_argument("--step", type=float, help="integrator step during the optimisation (s)")
    pl.add_argument("--rate", type=float, help="sample rate of the output trajectory (Hz)")
    pl.add_argument("--max-velocity", type=float, help="drive velocity limit (rad/s)")
    pl.add_argument("--max-acceleration", type=float, help="drive acceleration limit (rad/s^2)")
    pl.add_argument("--no-baseline", action="store_true", help="skip the input-shaping baseline")
    pl.add_argument("--robust", action="store_true",
                    help="also minimise the residual vibration at payload +-10/20 %% and EI +-5/10 %% "
                         "(least squares, a residual window; docs/planner.md)")
    pl.add_argument("--minimise-time", action="store_true", help="the shortest motion from the "
                    "motion's start to its end pose within the limits and --residual-bound, with "
                    "the rigid time-optimal, ZV and ZVD baselines (docs/planner.md, issue 22)")
    pl.add_argument("--residual-bound", type=float, default=1e-4,
                    help="with --minimise-time: peak residual vibration of P after the motion (m)")
    pl.add_argument("--jerk-time", type=float, default=0.03, help="with --minimise-time: the "
                    "shortest filter (s), over which the acceleration ramps from and to zero")
    pl.add_argument("--out", default="out/plan", help="output directory (default out/plan)")
    pl.set_defaults(func=cmd_plan)

    b = sub.add_parser("batch", help="plan every motion of a grid on Ray into a trajectory library")
    b.add_argument("--grid", required=True, help="grid YAML (config/grids/*.yaml; docs/planner.md)")
    b.add_argument("--out", required=True, help="library directory (re-run: skips finished items)")
    b.add_argument("--address", help="a running Ray cluster (default: a local Ray)")
    b.add_argument("--workers", type=int, help="CPUs of the local Ray (default: all cores; "
                   "0: a serial loop without Ray)")
    b.set_defaults(func=cmd_batch)

    t = sub.add_parser("train", help="train the learned planner on a trajectory library")
    common(t)
    t.add_argument("library", help="library directory (flexarm batch --out)")
    t.add_argument("--out", required=True, help="model file to write (.npz)")
    t.add_argument("--preset", help="which preset's items (default: the library's only one)")
    t.add_argument("--held-out", type=float, default=0.2,
                   help="fraction of the motions kept out of the fit for validation (default 0.2)")
    t.add_argument("--evaluate", type=int, help="re-simulate at most this many held-out "
                   "motions for the objective (default: all)")
    t.add_argument("--seed", type=int, default=0, help="seed of the held-out split")
    t.add_argument("--metric", choices=("hessian", "plain"), default="hessian",
                   help="fit in the metric of the objective (each item's Gauss-Newton Hessian; "
                   "default) or plain least squares on the decisive values")
    t.set_defaults(func=cmd_train)

    u = sub.add_parser("urdf", help="URDF of the discretised arm (joint names = /joint_states)")
    common(u)
    u.add_argument("--out", help="file to write (default: standard output)")
    u.add_argument("--meshes", choices=("resolve", "path", "keep", "drop"), default="resolve",
                   help="package:// meshes: as file:// URIs of the installed files (default), "
                   "as plain paths (MuJoCo), kept as written, or dropped")
    u.set_defaults(func=cmd_urdf)

    r = sub.add_parser("report", help="figures and a summary of a recorded simulator run")
    r.add_argument("bag", help="bag directory (bags/simulator_...) or its .mcap file")
    r.add_argument("--out", help="output directory (default: BAG/report)")
    r.set_defaults(func=cmd_report)
    c = sub.add_parser("compile", help="compile the model's kernels now (the set-up does it)")
    c.add_argument("--force", action="store_true", help="run the warm-up even if cached")
    c.set_defaults(func=cmd_compile)
    from flexarm_ros.nodes import ros_cli  # rclpy is imported by its verbs only

    ros_cli.add_parser(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "n", None) is not None and args.n < 0:
        parser.error(f"--n: {args.n} must be >= 0")
    if args.func in (cmd_simulate, cmd_plan, cmd_batch, cmd_train):
        from flexarm_ros.warmup import notice_if_cold

        notice_if_cold(args.command)
    try:
        return args.func(args)
    except Exception as exc:
        if not isinstance(exc, (ConfigError, ValueError, RuntimeError, OSError)) and not _bag_error(exc):
            raise
        parser.exit(2, f"flexarm: error: {exc}\n")
    return 0


def _bag_error(exc: Exception) -> bool:
    """A recorder error (BagError), without importing the recorder where no command used it:
    its import (mcap) would cost every ``flexarm plan`` start-up."""
    bag = sys.modules.get("flexarm_ros.recorder.errors")
    return bag is not None and isinstance(exc, bag.BagError)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread where Ctrl-C raises KeyboardInterrupt (a subclass,
    so that every clean-up written for Ctrl-C -- the figure processes, the Ray a batch
    started -- runs for it too)."""


def _terminate(signum: int, frame: object) -> None:
    """SIGTERM's handler: raise :class:`Terminated` once; a second SIGTERM ends at once."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    raise Terminated


def run() -> None:
    """The ``flexarm`` command (console script, ``python -m flexarm_ros.cli``): :func:`main`,
    then the process ends without the interpreter's teardown. With numba's compiled kernels
    loaded, tearing the interpreter down takes about 0.2 s (docs/BENCHMARKS.md, start-up), a
    tenth of a ``flexarm plan``; every file is closed by then (``main`` writes with context
    managers or ``write_text``), so only the standard streams and logging are flushed first.
    Ctrl-C ends it with one line and exit code 130, SIGTERM likewise with exit code 143
    (128 + 15) after the same clean-up; any other exception (a bug) takes Python's normal way
    out, with its traceback."""
    import logging
    import os

    signal.signal(signal.SIGTERM, _terminate)
    try:
        code = main()
    except SystemExit as exc:  # argparse's usage errors and --help, parser.exit
        code = exc.code
    except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM: what was written stays, no traceback
        terminated = isinstance(exc, Terminated)
        print(f"flexarm: {'terminated' if terminated else 'interrupted'}", file=sys.stderr)
        code = 128 + (signal.SIGTERM if terminated else signal.SIGINT)
    if code is None:
        code = 0
    elif not isinstance(code, int):
        print(code, file=sys.stderr)
        code = 1
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (| head) or stream: nothing more to say
            code = code or 1
    os._exit(code)


if __name__ == "__main__":
    run()
