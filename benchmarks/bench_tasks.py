"""Benchmark of tasks in space and filter mode (issue 11): the paper arm (n = 5, h = 5 ms search).

Run: ``python benchmarks/bench_tasks.py`` (``--quick``: the LIN only). Cases: a 1.5 m LIN of P in
3 s (``config/tasks/line.yaml``), a half circle of radius 0.5 m in 4 s (``config/tasks/circ.yaml``)
and a rigid quintic PTP given as a sampled JointTrajectory (50 Hz, as MoveIt publishes) through
the filter-mode core (:func:`~flexarm_ros.planner.path_compensation.compensate_trajectory`).
For each: max / RMS 3-D error of P against the path, residual vibration of P over the 2 s hold,
distance of P's rest position from the goal -- uncompensated, static compensation only, full
compensation -- each the published trajectory re-executed with a step-converged integrator
(halved from 5 ms until < 1 % change), and the planning time (static compensation + the
search; and with the scoring). Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # the source tree, not an install
from flexarm_ros.description.motion import DRIVES
from flexarm_ros.model import build_model
from flexarm_ros.planner.path_compensation import compensate_trajectory, plan_path
from flexarm_ros.planner.tasks import build_reference, load_task
from flexarm_ros.trajectory import JointTrajectory


def quintic_ptp(duration: float = 4.0, rate: float = 50.0) -> JointTrajectory:
    """theta1 0 -> 60 deg, theta2 60 -> 50, theta3 -30 -> -10, theta4y 120 -> 130 (link 4 stays
    vertical), minimum-jerk, sampled at ``rate``: a rigid planner's output."""
    t = np.linspace(0.0, duration, int(round(duration * rate)) + 1)
    s = t / duration
    b = 10 * s**3 - 15 * s**4 + 6 * s**5
    bd = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
    bdd = (60 * s - 180 * s**2 + 120 * s**3) / duration**2
    a = np.radians([0, 60, -30, 0, 120, 0])
    d = np.radians([60, -10, 20, 0, 10, 0])
    pos = a + np.outer(b, d)
    return JointTrajectory(t, pos, np.outer(bd, d), np.outer(bdd, d), np.zeros_like(pos), DRIVES)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    model = build_model()
    cases = [("LIN 1.5 m in 3 s (line.yaml)", "line")]
    if not args.quick:
        cases += [("CIRC r = 0.5 m, half circle in 4 s (circ.yaml)", "circ"),
                  ("quintic PTP, 4 s, as a 50 Hz JointTrajectory (filter mode)", None)]
    print("| case | variant | max 3-D error of P | RMS 3-D error | residual vibration of P "
          "| rest offset from goal | step | planning time |")
    print("|---|---|---|---|---|---|---|---|")
    for name, task_name in cases:
        if task_name:
            task = load_task(ROOT / "config" / "tasks" / f"{task_name}.yaml")
            p = plan_path(model, build_reference(model, task).reference(), hold=task.hold)
        else:
            _, p = compensate_trajectory(model, quintic_ptp(), hold=2.0)
        for v in (p.uncompensated, p.static, p.full):
            m = v.metrics
            when = (f"{p.static_time + p.result.search_time:.1f} s (static {p.static_time:.1f} s"
                    f" + search {p.result.search_time:.1f} s, {p.result.evaluations} "
                    f"simulations); with the step-converged scoring {p.planning_time:.1f} s"
                    if v is p.full else "-")
            print(f"| {name} | {v.name} | {1e3 * m['max_3d_error_m']:.2f} mm "
                  f"| {1e3 * m['rms_3d_error_m']:.2f} mm "
                  f"| {1e3 * m['peak_residual_P_vibration_m']:.3f} mm "
                  f"| {1e3 * m['final_P_offset_m']:.2f} mm | {1e3 * m['step_s']:g} ms | {when} |",
                  flush=True)


if __name__ == "__main__":
    main()
