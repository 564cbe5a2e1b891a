"""Whole-process timings of the ``flexarm`` command (issue 12's and 23's start-up targets).

Run: ``python benchmarks/bench_startup.py [--runs 5] [--tree DIR] [--vs DIR]``. Times, as a user
waits for them, the processes ``flexarm plan --preset paper`` and ``--preset full`` (the paper's
problem and the default one, each with its four figures, the input-shaping baselines,
result.json and the CSVs) and ``flexarm simulate`` (the paper's motion, CSV out), each once
first to fill the numba cache, then ``--runs`` times: wall time from start to exit, and the CPU
time (user + system) of the process and its children (the figure processes). Prints min /
median / max. The command is the installed ``flexarm`` next to this interpreter if there is
one, else ``python -m flexarm_ros.cli`` from this source tree; with ``--tree DIR``,
``python -m flexarm_ros.cli`` from that source tree (another commit, for a before/after; give
each tree its own ``NUMBA_CACHE_DIR``); with ``--vs DIR``, that tree's runs alternate with the
command's (its cache: ``FLEXARM_VS_NUMBA_CACHE_DIR``), so that a before/after on a shared
machine sees the same load.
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


def cases(base: list[str], work: str) -> dict[str, list[str]]:
    """The processes timed, by name, as ``base`` (the command) runs them."""
    out = {f"flexarm plan --preset {preset} --out DIR":
           base + ["plan", "--preset", preset, "--out", str(Path(work) / "plan")]
           for preset in ("paper", "full")}
    out["flexarm simulate --out run.csv"] = base + ["simulate", "--out",
                                                    str(Path(work) / "run.csv")]
    return out


def row(name: str, runs: list[tuple[float, float]]) -> str:
    walls = [w for w, _ in runs]
    return (f"| `{name}` | {min(walls):.2f} / {statistics.median(walls):.2f} / {max(walls):.2f} s"
            f" | {min(c for _, c in runs):.2f} / {statistics.median(c for _, c in runs):.2f} s |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--tree", type=Path, help="time python -m flexarm_ros.cli of this source tree")
    ap.add_argument("--vs", type=Path, help="another source tree, timed in turn with the command "
                    "(A B A B ...: both see the same load); give it its own NUMBA_CACHE_DIR "
                    "through FLEXARM_VS_NUMBA_CACHE_DIR")
    args = ap.parse_args()
    work = tempfile.mkdtemp(prefix="bench_startup_")
    base, env = command(args.tree)
    commands = {"": (base, env)}
    if args.vs:
        vs_base, vs_env = command(args.vs)
        vs_env = dict(vs_env or os.environ)
        if os.environ.get("FLEXARM_VS_NUMBA_CACHE_DIR"):
            vs_env["NUMBA_CACHE_DIR"] = os.environ["FLEXARM_VS_NUMBA_CACHE_DIR"]
        commands[f" (vs: {args.vs})"] = (vs_base, vs_env)
    tree = f" (PYTHONPATH={args.tree})" if args.tree else ""
    print(f"command: {' '.join(base)}{tree}; load average {os.getloadavg()[0]:.2f}; "
          f"{args.runs} runs after one warm-up each" + (", in turn with --vs" if args.vs else ""))
    print("| process | wall min / median / max | CPU (incl. children) min / median |")
    print("|---|---|---|")
    try:
        for name in cases(base, work):
            argvs = {k: cases(b, work)[name] for k, (b, _) in commands.items()}
            runs: dict[str, list[tuple[float, float]]] = {k: [] for k in commands}
            for k, argv in argvs.items():
                timed(argv, commands[k][1], work)  # warm-up: compiles or loads the numba cache
            for _ in range(args.runs):
                for k, argv in argvs.items():
                    runs[k].append(timed(argv, commands[k][1], work))
            for k in commands:
                print(row(name + k, runs[k]))
        print(f"load average at the end {os.getloadavg()[0]:.2f}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
