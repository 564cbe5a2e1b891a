"""Benchmark of the planner on the paper's two cases and the full formulation.

Run: ``python benchmarks/bench_planner.py`` (add ``--quick`` for the paper's 90-degree case only;
``--speed`` for the speed targets of issue 12 alone: the full preset and the paper's objective by
least squares, each planned once to load the compiled kernels and then ``--runs`` times, search
wall and CPU time, simulations and Jacobians (sensitivity passes) per run).
Prints a Markdown table for docs/BENCHMARKS.md: search time (the optimisation alone), simulations,
objective reduction, and the quality metrics (paper's F, RMS 3D error of P, peak residual
deflection after t_k) of the *published* trajectory executed again with a step-converged
integrator (the step it converged at is printed).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the source tree, not an install
from flexarm_ros.description.motion import paper_motion
from flexarm_ros.description.spec import paper_config
from flexarm_ros.model import build_model
from flexarm_ros.planner import PAPER, PRESETS, plan
from flexarm_ros.planner.shaping import shaped_baseline


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--speed", action="store_true")
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    model = build_model(paper_config())  # n = 5, nonlinear, h = 5 ms
    full = PRESETS["full"]
    if args.speed:
        for name, settings in (("full preset, 90 deg", full), ("paper's objective by least "
                               "squares, 90 deg", replace(PAPER, method="least-squares"))):
            plan(model, paper_motion(90), settings)  # loads the compiled kernels
            for _ in range(args.runs):
                t0 = time.perf_counter()
                r = plan(model, paper_motion(90), settings)
                print(f"{name}: search {r.search_time:.3f} s (CPU {r.search_cpu_time:.3f} s), "
                      f"{r.evaluations} simulations, {r.jacobians} Jacobians; whole plan() "
                      f"{time.perf_counter() - t0:.2f} s",
                      flush=True)
        return
    cases = [("paper 90 deg: Nelder-Mead, theta2, n3 = 5 (paper's settings; search at 20 ms)", 90,
              PAPER),
             ("same, integrator step 5 ms during the search", 90, replace(PAPER, step=0.005)),
             ("same problem, least squares with exact Jacobians (sensitivities)", 90,
              replace(PAPER, method="least-squares"))]
    if not args.quick:
        cases += [
            ("paper 180 deg: Nelder-Mead, theta2, n3 = 7 (paper's settings)", 180,
             replace(PAPER, knots=7)),
            ("90 deg: least squares, theta2, n3 = 5, rest-to-rest, radial", 90,
             replace(full, drives=("theta2",), knots=5, objective="radial", residual_time=0.0,
                     approach_time=0.0, limits=PAPER.limits)),
            ("90 deg: full preset (theta1-3, n3 = 12, 3D error, 2 s residual x100, limits, "
             "2 s approach from the resting pose)", 90, full),
            ("same, finite-difference Jacobians (2 threads)", 90,
             replace(full, jacobian="finite-differences")),
            ("90 deg: full preset without approach (the arm must rest at the corrected start)", 90,
             replace(full, approach_time=0.0)),
            ("180 deg: full preset", 180, full),
            ("90 deg: full preset + theta4y", 90,
             replace(full, drives=("theta1", "theta2", "theta3", "theta4y"))),
        ]
    print("| case | search time | simulations | objective reduction | paper's F before -> after "
          "| RMS 3D error of P before -> after | peak residual deflection after t_k | step |")
    print("|---|---|---|---|---|---|---|---|")
    for name, end, settings in cases:
        r = plan(model, paper_motion(end), settings)
        b, a = r.metrics_before, r.metrics_after
        res = a.get("peak_residual_deflection_m")
        res_b = b.get("peak_residual_deflection_m")
        print(f"| {name} | {r.search_time:.2f} s | {r.evaluations} | {100 * r.reduction:.1f} % "
              f"| {b['F_paper_m2']:.3e} -> {a['F_paper_m2']:.3e} m² "
              f"({100 * (1 - a['F_paper_m2'] / b['F_paper_m2']):.1f} %) "
              f"| {1e3 * b['rms_3d_error_m']:.1f} -> {1e3 * a['rms_3d_error_m']:.1f} mm "
              f"({100 * (1 - a['rms_3d_error_m'] / b['rms_3d_error_m']):.1f} %) "
              f"| {'-' if res is None else f'{1e3 * res_b:.3f} -> {1e3 * res:.3f} mm'} "
              f"| {1e3 * a['step_s']:g} ms |", flush=True)
        if settings.boundary == "natural":
            o = r.optimised_metrics
            print(f"| (the optimised natural spline itself, before blending to rest) | | | | "
                  f"{b['F_paper_m2']:.3e} -> {o['F_paper_m2']:.3e} m² "
                  f"({100 * (1 - o['F_paper_m2'] / b['F_paper_m2']):.1f} %) "
                  f"| {1e3 * b['rms_3d_error_m']:.1f} -> {1e3 * o['rms_3d_error_m']:.1f} mm | - "
                  f"| {1e3 * o['step_s']:g} ms |", flush=True)
        if settings is full:
            for kind in ("zv", "zvd"):
                s = shaped_baseline(model, paper_motion(end), kind, settings)
                m = s["metrics"]
                print(f"| {end} deg: input shaping {kind.upper()} ({s['mode_frequency_hz']:.3f} Hz, "
                      f"zeta {s['mode_damping']:.4f}) | - | - | - | {b['F_paper_m2']:.3e} -> "
                      f"{m['F_paper_m2']:.3e} m² | {1e3 * b['rms_3d_error_m']:.1f} -> "
                      f"{1e3 * m['rms_3d_error_m']:.1f} mm | {1e3 * res_b:.3f} -> "
                      f"{1e3 * m['peak_residual_deflection_m']:.3f} mm | {1e3 * m['step_s']:g} ms |",
                      flush=True)


if __name__ == "__main__":
    main()
