"""Benchmark of tasks in space and filter mode on every shipped robot (issue 20), at each robot's
default discretisation (the spec's n).

Run: ``python benchmarks/bench_robot_tasks.py [CASE ...]`` (cases: ur5_lin, ur5_circ,
two_links_lin, paper_ptp, ur5_filter; default: all). Cases: the UR5 example's LIN of 0.5 m in
2 s and CIRC (half circle r = 0.25 m in 3.5 s) of the extension's tip (``config/tasks/ur5_*.yaml``),
a LIN of 0.5 m in 2 s of two_flexible_links (``two_links_lin.yaml``), the PTP task from the
paper arm's rest pose (``ptp.yaml``) and a rigid quintic PTP of the UR5 as a 50 Hz
JointTrajectory through filter mode
(:func:`~flexarm_ros.planner.path_compensation.compensate_trajectory`). For each:
max / RMS 3-D error of P against the path, residual vibration of P over the 2 s hold, distance
of P's rest position from the goal -- uncompensated, static compensation only, full
compensation -- each the published trajectory re-executed with a step-converged integrator
(halved from the spec's step until the figures change < 2 %), and the planning time. Prints a
Markdown table.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # the source tree, not an install
from flexarm_ros.description.spec import load_manipulator
from flexarm_ros.model import build_model
from flexarm_ros.planner.path_compensation import compensate_trajectory, plan_path
from flexarm_ros.planner.tasks import build_reference, load_task
from flexarm_ros.trajectory import JointTrajectory

ROBOTS = ROOT / "config" / "robots"
TASKS = ROOT / "config" / "tasks"
CASES = {
    "ur5_lin": ("ur5_flexible", "ur5_lin", "UR5 LIN 0.5 m in 2 s"),
    "ur5_circ": ("ur5_flexible", "ur5_circ", "UR5 CIRC r = 0.25 m, half circle in 3.5 s"),
    "two_links_lin": ("two_flexible_links", "two_links_lin", "two_flexible_links LIN 0.5 m in 2 s"),
    "paper_ptp": ("paper_arm", "ptp", "paper arm PTP from the rest pose (ptp.yaml)"),
    "ur5_filter": ("ur5_flexible", None, "UR5 quintic PTP, 3 s, 50 Hz JointTrajectory (filter mode)"),
}


def ur5_quintic_ptp(names: tuple[str, ...], duration: float = 3.0, rate: float = 50.0,
                    ) -> JointTrajectory:
    """The UR5 from (0, -90, 90, -90, -90, 0) deg to (60, -70, 70, -90, -90, 0): pan, lift and
    elbow minimum-jerk (lift + elbow + wrist_1 = -90 deg: the extension stays vertical),
    sampled at ``rate``: a rigid planner's output."""
    t = np.linspace(0.0, duration, int(round(duration * rate)) + 1)
    s = t / duration
    b = 10 * s**3 - 15 * s**4 + 6 * s**5
    bd = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
    bdd = (60 * s - 180 * s**2 + 120 * s**3) / duration**2
    a = np.radians([0, -90, 90, -90, -90, 0])
    d = np.radians([60, 20, -20, 0, 0, 0])
    pos = a + np.outer(b, d)
    return JointTrajectory(t, pos, np.outer(bd, d), np.outer(bdd, d), np.zeros_like(pos), names)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*", help=f"of {list(CASES)}; default: all")
    ap.add_argument("--n", type=int, default=None, help="sdes per flexible link (default: spec)")
    args = ap.parse_args()
    unknown = sorted(set(args.cases) - set(CASES))
    if unknown:  # checked here: argparse's choices refuse an empty list for nargs="*" (3.11)
        ap.error(f"cases: {unknown} are not among {list(CASES)}")
    print("| case | variant | max 3-D error of P | RMS 3-D error | residual vibration of P "
          "| rest offset from goal | step | planning time |")
    print("|---|---|---|---|---|---|---|---|", flush=True)
    for case in args.cases or list(CASES):
        robot, task_name, label = CASES[case]
        cfg = load_manipulator(ROBOTS / robot / "flexible.yaml")
        model = build_model(cfg if args.n is None else cfg.with_flexible(n=args.n))
        start = time.perf_counter()
        if task_name:
            task = load_task(TASKS / f"{task_name}.yaml")
            p = plan_path(model, build_reference(model, task).reference(), hold=task.hold)
        else:
            _, p = compensate_trajectory(model, ur5_quintic_ptp(model.drive_names), hold=2.0)
        wall = time.perf_counter() - start
        for v in (p.uncompensated, p.static, p.full):
            m = v.metrics
            when = (f"{p.static_time + p.result.search_time:.1f} s ({p.result.evaluations} "
                    f"simulations), {wall:.0f} s with the scoring" if v is p.full else "-")
            print(f"| {label} (n = {model.n}) | {v.name} | {1e3 * m['max_3d_error_m']:.3f} mm "
                  f"| {1e3 * m['rms_3d_error_m']:.3f} mm "
                  f"| {1e3 * m['peak_residual_P_vibration_m']:.4f} mm "
                  f"| {1e3 * m['final_P_offset_m']:.4f} mm | {1e3 * m['step_s']:g} ms "
                  f"(change {100 * m['step_change']:.2f} %) | {when} |", flush=True)


if __name__ == "__main__":
    main()
