"""``flexarm plan --minimise-time`` (issue 22): the shortest motion from the motion file's start
to its end pose that keeps the drive limits and the residual bound, with the baselines on the
same model and limits (:mod:`flexarm_ros.planner.cycle_time`), written as a plan is."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from flexarm_ros.errors import ConfigError


def cmd_plan_minimise_time(args: argparse.Namespace) -> int:
    """Plan, score the baselines and the project's planner at the file's t_k, write result.json,
    trajectory.csv and cycle_time.png."""
    from flexarm_ros.cli import _default_motion, _model_config, plan_settings
    from flexarm_ros.cycle_figures import plot_duration_residual
    from flexarm_ros.description.motion import load_motion
    from flexarm_ros.execution.checks import within_joint_limits
    from flexarm_ros.model import build_model
    from flexarm_ros.planner.cycle_baselines import point_of_plan, study
    from flexarm_ros.planner.cycle_time import cycle_settings, move_of
    from flexarm_ros.trajectory import validate

    if not args.residual_bound > 0:
        raise ConfigError(f"--residual-bound: {args.residual_bound} must be > 0 m (e.g. 1e-4)")
    if not args.jerk_time > 0:
        raise ConfigError(f"--jerk-time: {args.jerk_time} must be > 0 s (e.g. 0.05)")
    settings = plan_settings(args)
    model = build_model(_model_config(args))
    motion_file = _default_motion(args)
    motion = load_motion(motion_file, drives=model.drive_names, prismatic=model.prismatic_drives)
    model = model.with_payload(motion.payload)
    move, limits, bounds = move_of(model, motion, settings, args.jerk_time)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    say = lambda line: print(line, file=sys.stderr, flush=True)
    say(f"minimising the duration: T* = {move.lower_bound(bounds):.3f} s, residual bound "
        f"{1e3 * args.residual_bound:g} mm, n = {model.n}")
    cycle = cycle_settings(settings, knots=args.knots, max_evaluations=args.max_evaluations)
    found, summary = study(model, move, bounds, cycle, args.residual_bound, progress=say,
                           with_baselines=not args.no_baseline)
    if found.best is None:
        (out / "result.json").write_text(json.dumps(summary, indent=2))  # every candidate
        raise ConfigError(f"--minimise-time: no duration up to 2 T* kept the limits and the "
                          f"residual bound {args.residual_bound:g} m; raise --residual-bound")
    traj = found.best.trajectory
    validate(traj)
    within_joint_limits(model, traj, "plan --minimise-time: the trajectory")  # URDF limits
    summary.update(motion=str(motion_file), n=model.n)
    if not args.no_baseline:  # the project's planner at the file's t_k, timed
        start, cpu = time.perf_counter(), time.process_time()
        summary["points"]["file_plan"] = point_of_plan(model, motion, settings)
        fixed, fixed_cpu = time.perf_counter() - start, time.process_time() - cpu
        summary.update(fixed_time_plan_s=fixed, planning_time_ratio=found.planning_time_s / fixed,
                       fixed_time_plan_cpu_s=fixed_cpu,
                       planning_cpu_ratio=found.planning_cpu_s / fixed_cpu)
    (out / "result.json").write_text(json.dumps(summary, indent=2))
    traj.to_csv(out / "trajectory.csv")
    fig = plot_duration_residual(summary, out / "cycle_time.png", Path(motion_file).stem)
    b = found.best
    print(f"shortest motion {b.duration:.3f} s = {b.duration / found.lower_bound_s:.3f} T* "
          f"(T* = {found.lower_bound_s:.3f} s), active limit: {found.active_limit}; residual "
          f"{1e3 * b.residual_m:.4f} mm (h = {1e3 * b.residual_step_s:g} ms, step-converged); "
          "limits used " + ", ".join(f"{k} {100 * v:.1f} %" for k, v in b.ratios.items()))
    for k in ("rigid", "zv", "zvd", "file_plan")[:0 if args.no_baseline else 4]:
        p = summary["points"][k]
        print(f"{k:>10}: {p['duration_s']:.3f} s, residual "
              f"{1e3 * p['peak_residual_P_vibration_m']:.4f} mm")
    fixed = summary.get("fixed_time_plan_s")
    print(f"planned in {found.planning_time_s:.1f} s, CPU {found.planning_cpu_s:.1f} s "
          f"({len(found.tried)} plans"
          + (f"; the fixed-time plan: {fixed:.1f} s, CPU {summary['fixed_time_plan_cpu_s']:.1f} s"
             if fixed else "")
          + f"); written: {out / 'result.json'}, trajectory.csv, {fig.name}")
    return 0


