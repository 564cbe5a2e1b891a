"""``flexarm plan``: a motion (the compensation problem of eqs. 7-9, with figures 8-11), a task
in space (uncompensated / static / full compensation of P along its path), the learned planner
alone or as the optimiser's start; ``--minimise-time`` goes on to :mod:`.cycle`."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from flexarm_ros.cli import _default_motion, _model_config, plan_settings
from flexarm_ros.description.motion import load_motion
from flexarm_ros.description.paths import shipped
from flexarm_ros.errors import ConfigError


def cmd_plan_task(args: argparse.Namespace) -> int:
    """``flexarm plan --task FILE``: a task in space, uncompensated / static / full."""
    from flexarm_ros.execution.checks import within_joint_limits
    from flexarm_ros.model import build_model
    from flexarm_ros.planner.path_compensation import check_task, plan_path, task_settings
    from flexarm_ros.planner.settings import settings_with_overrides
    from flexarm_ros.planner.tasks import build_reference, load_task
    from flexarm_ros.plots import plot_task

    task = load_task(shipped(args.task, "tasks", "--task"))
    model = build_model(_model_config(args))
    check_task(model, task, 1e9 * args.memory_budget)  # before the inverse kinematics
    reference = build_reference(model, task).reference()
    finite = lambda v: v if np.isfinite(v) else None
    given = {"knots": args.knots, "max_evaluations": args.max_evaluations, "step": args.step,
             "sample_rate": args.rate, "drives": args.drives,
             "max_velocity": args.max_velocity or finite(task.max_velocity),
             "max_acceleration": args.max_acceleration or finite(task.max_acceleration),
             "memory_budget": 1e9 * args.memory_budget}
    settings_for = lambda ref: settings_with_overrides(task_settings(ref, task.hold), given)
    settings = settings_for(reference)
    if task.minimise_time is not None and task.path_error_bound is None:
        raise ConfigError(f"--task {args.task}: minimise_time of a PTP is planned by the planner "
                          "node's ~/task, or here as flexarm plan --motion M --minimise-time")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from flexarm_ros.planner.settings import corrected_drives
    print(f"planning task {args.task}: {reference.duration:.2f} s + {task.hold:g} s hold, drives "
          f"{','.join(corrected_drives(model, settings))}, n3 = {settings.knots}, n = {model.n}",
          file=sys.stderr)
    search = None
    if task.path_error_bound is not None:  # the shortest LIN/CIRC (issue 22)
        from flexarm_ros.planner.cycle_path import minimum_time_path

        best, search = minimum_time_path(
            model, task, lambda ref: plan_path(model, ref, hold=task.hold,
                                               settings=settings_for(ref)),
            task.minimise_time, task.path_error_bound, progress=lambda c: print(
                f"  t = {c.duration:.3f} s: path error {1e3 * c.path_error_m:.3f} mm, residual "
                f"{1e3 * c.residual_m:.4f} mm, limits " + ", ".join(
                    f"{k} {v:.3f}" for k, v in c.ratios.items())
                + (" feasible" if c.feasible else f" breaks {','.join(c.violated)}"),
                file=sys.stderr, flush=True))
        p = best.plan
        reference, settings = p.reference, p.result.settings
    else:
        p = plan_path(model, reference, hold=task.hold, settings=settings,
                      progress=lambda e, f, t: print(f"  evaluation {e:5d}  F = {f:.6e}  "
                                                     f"{t:6.1f} s", file=sys.stderr, flush=True))
    within_joint_limits(model, p.full.trajectory, "plan: the compensated trajectory",
                        settings.limits)
    summary = {"task": args.task, "description": task.description, "n": model.n,
               "duration_s": reference.duration, "hold_s": task.hold,
               "approach_s": settings.approach_time, **p.summary()}
    if search is not None:
        summary["minimise_time"] = search
    (out / "result.json").write_text(json.dumps(summary, indent=2))
    p.full.trajectory.to_csv(out / "trajectory.csv")
    p.uncompensated.trajectory.to_csv(out / "nominal_trajectory.csv")
    p.static.trajectory.to_csv(out / "static_trajectory.csv")
    fig = plot_task(p, out, task.description)
    for v in (p.uncompensated, p.static, p.full):
        m = v.metrics
        print(f"{v.name:>13}: P vs the path max {1e3 * m['max_3d_error_m']:8.2f} mm, RMS "
              f"{1e3 * m['rms_3d_error_m']:8.2f} mm; residual vibration "
              f"{1e3 * m['peak_residual_P_vibration_m']:7.3f} mm; rests "
              f"{1e3 * m['final_P_offset_m']:7.2f} mm from the goal (h = {1e3 * m['step_s']:g} ms)")
    print(f"planned in {p.planning_time:.1f} s ({p.result.evaluations} simulations); written: "
          f"{out / 'result.json'}, trajectory.csv, nominal_trajectory.csv, static_trajectory.csv, "
          f"{fig.name}")
    return 0


def cmd_plan_learned(args: argparse.Namespace) -> int:
    """``flexarm plan --method learned|learned+refine --model MODEL``: the learned planner's
    prediction (re-simulated for its figures), or the optimiser started from it."""
    from flexarm_ros.execution.checks import within_joint_limits
    from flexarm_ros.model import build_model
    from flexarm_ros.planner import learned
    from flexarm_ros.planner.library import item_model, payload_mass

    if not args.model:
        raise ConfigError(f"--model: --method {args.method} needs a model file (flexarm train)")
    cfg = _model_config(args)
    planner = learned.LearnedPlanner.load(args.model, cfg)
    motion_file = _default_motion(args)
    base = build_model(cfg)  # the robot's own payload is part of the arm
    motion = load_motion(motion_file, drives=base.drive_names, prismatic=base.prismatic_drives)
    payload = payload_mass(cfg, motion.payload)  # kg at P on top of the own
    model = item_model(base, payload)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cold = learned.answer(planner, model, motion, payload)  # loads the compiled kernels
    answer = learned.answer(planner, model, motion, payload)  # what a running process pays
    for w in answer.warnings:
        print(f"warning: learned model extrapolates: {w}", file=sys.stderr)
    if answer.withheld:
        print(f"warning: the prediction scores F {answer.check[0]:.4e} > {answer.check[1]:.4e} "
              "without correction (on the self-check's grid; nothing searched around it scored "
              "better): none published; use learned+refine",
              file=sys.stderr)
    s = answer.settings
    summary = {"motion": str(motion_file), "n": model.n,
               "model_file": args.model, "preset": planner.meta["preset"], **answer.summary()}
    nominal_m, nominal = learned.score(model, motion, s, answer.nominal_trajectory)
    if args.method == "learned":
        m, traj = learned.score(model, motion, s, answer.trajectory)
        summary.update(method="learned", evaluations=0)
        if m["objective"] >= nominal_m["objective"]:
            print(f"warning: the learned prediction is no better than no correction here (F "
                  f"{m['objective']:.4e} >= {nominal_m['objective']:.4e}); use --method "
                  "learned+refine", file=sys.stderr)
    else:
        result, _ = learned.refine(planner, model, motion, payload)
        m, traj = result.metrics_after, result.trajectory
        summary.update(method="learned+refine", evaluations=result.evaluations,
                       search_time_s=result.search_time, refined=result.summary())
    within_joint_limits(model, traj, f"plan: the {args.method} trajectory", s.limits)
    summary.update(objective=s.objective, objective_before=nominal_m["objective"],
                   objective_after=m["objective"], metrics_before=nominal_m, metrics_after=m)
    (out / "result.json").write_text(json.dumps(summary, indent=2))
    traj.to_csv(out / "trajectory.csv")
    nominal.to_csv(out / "nominal_trajectory.csv")
    print(f"{summary['method']} ({args.model}, preset {planner.meta['preset']}): inference "
          f"{1e3 * answer.inference_time:.1f} ms (the process's first: "
          f"{1e3 * cold.inference_time:.0f} ms, loading the compiled kernels), "
          f"{summary['evaluations']} evaluations; objective "
          f"({s.objective}) {nominal_m['objective']:.4e} -> {m['objective']:.4e}: reduced "
          f"{100 * (1 - m['objective'] / nominal_m['objective']):.1f} % (re-simulated at h = "
          f"{1e3 * m['step_s']:g} ms, step-converged)")
    print(f"written: {out / 'result.json'}, trajectory.csv, nominal_trajectory.csv")
    return 0


def cmd_plan(args: argparse.Namespace) -> int:
    if args.task:
        return cmd_plan_task(args)
    if args.method in ("learned", "learned+refine"):
        return cmd_plan_learned(args)
    if args.minimise_time:  # issue 22
        from flexarm_ros.commands.cycle import cmd_plan_minimise_time

        return cmd_plan_minimise_time(args)
    from flexarm_ros.figure_process import close_figure_processes, start_figure_processes

    figure_processes = start_figure_processes()  # first: they import matplotlib meanwhile
    try:
        return _plan_with_figures(args, figure_processes)
    finally:
        close_figure_processes(figure_processes)


def _plan_with_figures(args: argparse.Namespace, figure_processes) -> int:
    """``flexarm plan`` with a motion: plan, score, write, draw (in ``figure_processes``)."""
    from concurrent.futures import ThreadPoolExecutor

    from flexarm_ros.execution.checks import nominal_samples, within_joint_limits
    from flexarm_ros.figure_process import draw_plan_figures
    from flexarm_ros.model import build_model
    from flexarm_ros.planner import plan
    from flexarm_ros.planner.settings import corrected_drives
    from flexarm_ros.planner.shaping import shaped_baseline

    settings = plan_settings(args)
    model = build_model(_model_config(args))
    motion_file = _default_motion(args)
    motion = load_motion(motion_file, drives=model.drive_names, prismatic=model.prismatic_drives)
    nominal = nominal_samples(model, motion)
    within_joint_limits(model, nominal, "--motion")  # before the search
    within_joint_limits(model, nominal, "--motion, under the plan's drive limits (the preset's, "
                        "or --max-velocity / --max-acceleration: raise them, or give the motion "
                        "a longer duration)", settings.limits)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    def progress(evaluation: int, objective: float, elapsed: float) -> None:
        print(f"  evaluation {evaluation:5d}  F = {objective:.6e}  {elapsed:6.1f} s",
              file=sys.stderr, flush=True)

    print(f"planning: {settings.method}, drives {','.join(corrected_drives(model, settings))}, "
          f"n3 = {settings.knots},"
          f" objective {settings.objective}, n = {model.n}", file=sys.stderr)
    robust = ()
    if args.robust or args.preset == "robust":
        from flexarm_ros.planner.robust import ROBUST_SET, vary
        robust = tuple(vary(model, v) for v in ROBUST_SET)
    with ThreadPoolExecutor(1) as pool:
        # the input-shaping baselines do not depend on the plan: scored meanwhile (the kernels
        # release the GIL, so on the core the single-threaded search leaves free)
        baselines = None if args.no_baseline else pool.submit(
            lambda: {k: shaped_baseline(model, motion, k, settings) for k in ("zv", "zvd")})
        result = plan(model, motion, settings, progress=progress, robust=robust)
        within_joint_limits(model, result.trajectory, "plan: the compensated trajectory",
                            result.settings.limits)
        summary = result.summary()
        summary["motion"] = str(motion_file)
        summary["n"] = model.n
        if baselines is not None:
            summary["input_shaping"] = baselines.result()

    def files() -> None:  # while the figure processes draw
        (out / "result.json").write_text(json.dumps(summary, indent=2))
        result.trajectory.to_csv(out / "trajectory.csv")
        result.nominal_trajectory.to_csv(out / "nominal_trajectory.csv")

    plots, _ = draw_plan_figures(result, out, figure_processes, files)
    mb, ma = result.metrics_before, result.metrics_after
    print(f"objective ({settings.objective}) {result.objective_before:.4e} -> "
          f"{result.objective_after:.4e}: reduced {100 * result.reduction:.1f} % in "
          f"{result.evaluations} evaluations, {result.search_time:.2f} s (published trajectory "
          f"re-simulated at h = {1e3 * ma['step_s']:g} ms, step-converged)")
    print(f"paper's F (eq. 8) {mb['F_paper_m2']:.4e} -> {ma['F_paper_m2']:.4e} m^2 "
          f"({100 * (1 - ma['F_paper_m2'] / mb['F_paper_m2']):.1f} %); RMS 3D error of P "
          f"{1e3 * mb['rms_3d_error_m']:.3g} -> {1e3 * ma['rms_3d_error_m']:.3g} mm "
          f"({100 * (1 - ma['rms_3d_error_m'] / mb['rms_3d_error_m']):.1f} %)")
    if result.correction_withheld:
        print("no correction published: the search's best, re-simulated step-converged, scored "
              "worse than none")
    for k, b in summary.get("input_shaping", {}).items():
        print(f"input shaping {k.upper()} ({b['mode_frequency_hz']:.3f} Hz): paper's F "
              f"{b['metrics']['F_paper_m2']:.4e}, RMS 3D error {1e3 * b['metrics']['rms_3d_error_m']:.1f} mm")
    print(f"written: {out / 'result.json'}, trajectory.csv, nominal_trajectory.csv, "
          + ", ".join(p.name for p in plots))
    return 0
