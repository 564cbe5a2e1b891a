"""Benchmark of batch planning: the same items as a serial loop and on a local Ray with 1 and 2
workers (CPUs).

Run: ``python benchmarks/bench_batch.py [--grid config/grids/paper_library.yaml] [--items 12]``
(the first ``--items`` items of the grid; each run into a fresh library directory). Prints a
Markdown table for docs/BENCHMARKS.md: wall time of the planning (Ray already started; its
start is timed separately), items/s, speed-up over the serial loop. Every item is planned and
scored (re-simulated, step-converged) as in the library.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the source tree, not an install
from flexarm_ros.planner.batch import run_batch, run_serial
from flexarm_ros.planner.library import load_grid

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default=str(ROOT / "config/grids/paper_library.yaml"))
    ap.add_argument("--items", type=int, default=12)
    args = ap.parse_args()
    import ray

    grid = load_grid(args.grid)
    grid = replace(grid, items=grid.items[:args.items])
    quiet = lambda line: None
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        run_serial(replace(grid, items=grid.items[:1]), Path(tmp) / "warm", write=quiet)  # compile
        serial = run_serial(grid, Path(tmp) / "serial", write=quiet)
        rows.append(("serial loop (this process)", "-", serial.wall_time))
        for workers in (1, 2):
            t0 = time.perf_counter()
            ray.init(address="local", num_cpus=workers, include_dashboard=False, log_to_driver=False,
                     logging_level="ERROR", _system_config={"worker_niceness": os.nice(0)})
            started = time.perf_counter() - t0
            run_batch(replace(grid, items=grid.items[:workers]), Path(tmp) / f"warm{workers}",
                      write=quiet)  # the workers load the compiled kernels
            report = run_batch(grid, Path(tmp) / f"ray{workers}", write=quiet)
            ray.shutdown()
            rows.append((f"Ray, {workers} worker(s)", f"{started:.1f}", report.wall_time))
    print(f"{len(grid.items)} items of {args.grid} (presets {sorted(grid.settings)}, "
          f"n = {grid.robot.flexible.n})\n")
    print("| run | Ray start (s) | planning wall time (s) | items/s | speed-up |")
    print("|---|---|---|---|---|")
    for name, start, wall in rows:
        print(f"| {name} | {start} | {wall:.1f} | {len(grid.items) / wall:.2f} | "
              f"{rows[0][2] / wall:.2f} |")


if __name__ == "__main__":
    main()
