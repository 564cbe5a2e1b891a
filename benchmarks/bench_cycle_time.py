"""Benchmark of ``flexarm plan --minimise-time`` (issue 22): the paper's 90-degree move (2 rad/s,
3 rad/s^2: the full preset's limits) and the UR5 move (URDF velocity 3.15 rad/s and effort
150 / 28 N m, the preset's 3 rad/s^2), each with its baselines on the same model and limits
(the rigid time-optimal S-curve, ZV- and ZVD-shaped, the project's planner at the file's t_k),
then the sweep over the residual bound (1, 0.1, 0.01 mm; 0.1 mm is the main run).

Run: ``python benchmarks/bench_cycle_time.py [--quick] [--out out/bench_cycle_time]``: the
command itself (``flexarm_ros.cli.main``, in this process, from the source tree), one output
directory per run; prints a Markdown table and writes docs/img/cycle_time_*.png
(``--quick``: the paper move at 0.1 mm only).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # the source tree, not an install
from flexarm_ros.cli import main
from flexarm_ros.cycle_figures import plot_bound_sweep, plot_duration_residual

CASES = {
    "paper 90 deg": ["--robot", "paper_arm", "--motion", "paper_90"],
    "UR5 move": ["--robot", "ur5_flexible", "--motion", "ur5_flexible_move"],
}
BOUNDS = (1e-3, 1e-4, 1e-5)


def run(name: str, args: list[str], bound: float, out: Path, baselines: bool) -> dict:
    """One ``flexarm plan --minimise-time`` run; its result.json with the wall time."""
    d = out / f"{name.split()[0].lower()}_{bound:g}"
    argv = ["plan", *args, "--minimise-time", "--residual-bound", f"{bound:g}", "--out", str(d)]
    start = time.perf_counter()
    code = main(argv + ([] if baselines else ["--no-baseline"]))
    wall = time.perf_counter() - start
    if not (d / "result.json").is_file():
        return {"duration_s": None, "residual_bound_m": bound, "failed": code}
    result = json.loads((d / "result.json").read_text())
    result["wall_s"] = wall
    return result


def table(results: dict[str, dict]) -> list[str]:
    rows = ["| motion | T* | --minimise-time (r = 0.1 mm) | active limit | its residual | "
            "limits used (v / a / effort) | rigid S-curve: duration, residual | + ZV | + ZVD | "
            "planner at the file's t_k | planning time, process CPU (ratio to the fixed-time plan); "
            "wall |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in results.items():
        if r.get("duration_s") is None:
            rows.append(f"| {name} | - | none feasible | | | | | | | | |")
            continue
        p = r["points"]
        mm = lambda k, p=p: f"{1e3 * p[k]['peak_residual_P_vibration_m']:.3f} mm"
        lim = r["limit_ratios"]
        rows.append(
            f"| {name} | {r['lower_bound_T_star_s']:.3f} s | {r['duration_s']:.3f} s "
            f"({r['duration_over_T_star']:.3f} T*) | {r['active_limit']} | "
            f"{1e3 * r['peak_residual_P_vibration_m']:.4f} mm (h = "
            f"{1e3 * r['residual_step_s']:g} ms) | {100 * lim['velocity']:.1f} / "
            f"{100 * lim['acceleration']:.1f} / {100 * lim['effort']:.1f} % | "
            f"{p['rigid']['duration_s']:.3f} s, {mm('rigid')} | {p['zv']['duration_s']:.3f} s, "
            f"{mm('zv')} | {p['zvd']['duration_s']:.3f} s, {mm('zvd')} | "
            f"{p['file_plan']['duration_s']:.2f} s, {mm('file_plan')} | "
            f"CPU {r['planning_cpu_s']:.0f} s ({r['planning_cpu_ratio']:.1f}x of "
            f"{r['fixed_time_plan_cpu_s']:.1f} s); wall {r['planning_time_s']:.0f} s "
            f"({r['planning_time_ratio']:.1f}x) |")
    return rows


def main_bench() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default="out/bench_cycle_time")
    ap.add_argument("--case", choices=sorted(CASES), help="run this motion only (with --bound)")
    ap.add_argument("--bound", type=float, help="run this residual bound only (m)")
    ap.add_argument("--collect", action="store_true", help="only read the runs' result.json "
                    "files in --out, print the tables and draw the figures")
    args = ap.parse_args()
    out = Path(args.out)
    img = ROOT / "docs" / "img"
    cases = dict(list(CASES.items())[:1]) if args.quick else CASES
    if args.case:
        cases = {args.case: CASES[args.case]}
    bounds = (args.bound,) if args.bound else ((1e-4,) if args.quick else BOUNDS)
    results: dict[str, dict[float, dict]] = {}
    for name, cargs in cases.items():
        for b in bounds:
            d = out / f"{name.split()[0].lower()}_{b:g}"
            if args.collect:
                if (d / "result.json").is_file():
                    results.setdefault(name, {})[b] = json.loads((d / "result.json").read_text())
                continue
            results.setdefault(name, {})[b] = run(name, cargs, b, out, baselines=b == 1e-4)
    main_runs = {n: r[1e-4] for n, r in results.items() if 1e-4 in r}
    for name, r in main_runs.items():
        if r.get("duration_s") is not None:
            slug = name.split()[0].lower()
            plot_duration_residual(r, img / f"cycle_time_{slug}.png", f"{name}: duration vs residual")
    print("\n".join(table(main_runs)))
    missing = {"duration_s": None, "not_run": True}
    sweeps = {n: [r.get(b, missing) for b in BOUNDS] for n, r in results.items()
              if len(r) > 1}
    if sweeps:
        print("\n| motion | r = 1 mm | r = 0.1 mm | r = 0.01 mm |\n|---|---|---|---|")
        for name, rows in sweeps.items():
            cell = lambda r: ("not run" if r.get("not_run") else "none feasible"
                              if r.get("duration_s") is None else
                              f"{r['duration_s']:.3f} s ({r['duration_over_T_star']:.3f} T*, "
                              f"{1e3 * r['peak_residual_P_vibration_m']:.4f} mm, "
                              f"{r['active_limit']})")
            print(f"| {name} | " + " | ".join(cell(r) for r in rows) + " |")
        plot_bound_sweep({n: [r for r in rows if r.get("duration_s") is not None]
                          for n, rows in sweeps.items()}, img / "cycle_time_sweep.png")
    return 0


if __name__ == "__main__":
    sys.exit(main_bench())
