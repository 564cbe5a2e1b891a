"""Whole-process timings of the ``flexarm`` command (issue 12's start-up target).

Run: ``python benchmarks/bench_startup.py [--runs 5] [--tree DIR]``. Times, as a user waits for them, the
processes ``flexarm plan --preset paper`` (the paper's problem with its four figures, the
input-shaping baselines, result.json and the CSVs) and ``flexarm simulate`` (the paper's motion,
CSV out), each once first to fill the numba cache, then ``--runs`` times: wall time from start
to exit, and the CPU time (user + system) of the process and its children (the figure
processes). Prints min / median / max. The command is the installed ``flexarm`` next to this
interpreter if there is one, else ``python -m flexarm_ros.cli`` from this source tree; with
``--tree DIR``, ``python -m flexarm_ros.cli`` from that source tree (another commit, for a
before/after; give each tree its own ``NUMBA_CACHE_DIR``).
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def command(tree: Path | None) -> tuple[list[str], dict[str, str] | None]:
    """The command to time and its environment (None: this one)."""
    exe = Path(sys.executable).parent / "flexarm"
    if tree is None and exe.is_file():
        return [str(exe)], None
    return [sys.executable, "-m", "flexarm_ros.cli"], dict(os.environ,
                                                           PYTHONPATH=str(tree or ROOT))


def timed(argv: list[str], env: dict[str, str] | None, cwd: str) -> tuple[float, float]:
    """Wall and CPU seconds of one run of ``argv`` (which must succeed)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    run = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if run.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed:\n{run.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--tree", type=Path, help="time python -m flexarm_ros.cli of this source tree")
    args = ap.parse_args()
    base, env = command(args.tree)
    work = tempfile.mkdtemp(prefix="bench_startup_")
    cases = {
        "flexarm plan --preset paper --out DIR": base + ["plan", "--preset", "paper", "--out",
                                                          str(Path(work) / "plan")],
        "flexarm simulate --out run.csv": base + ["simulate", "--out", str(Path(work) / "run.csv")],
    }
    tree = f" (PYTHONPATH={args.tree})" if args.tree else ""
    print(f"command: {' '.join(base)}{tree}; load average {os.getloadavg()[0]:.2f}; "
          f"{args.runs} runs after one warm-up each")
    print("| process | wall min / median / max | CPU (incl. children) median |")
    print("|---|---|---|")
    try:
        for name, argv in cases.items():
            timed(argv, env, work)  # warm-up: compiles or loads the numba cache
            runs = [timed(argv, env, work) for _ in range(args.runs)]
            walls = [w for w, _ in runs]
            print(f"| `{name}` | {min(walls):.2f} / {statistics.median(walls):.2f} / "
                  f"{max(walls):.2f} s | {statistics.median(c for _, c in runs):.2f} s |")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
