"""Benchmark of the model core: one 5 s simulation of the paper's 90-degree motion (the paper
arm read from config/robots/paper_arm, URDF + flexible spec), of the UR5 with two flexible links
(config/robots/ur5_flexible, needs example-robot-data) and one evaluation of the equations of
motion (5), and the cost of the simulation against the number of rfe n (1, 2, 5, 10, 20: 3 to 60
flexible coordinates). Run: ``python benchmarks/bench_model.py`` (``--n 5 20`` for some n only).

Prints a Markdown table to paste into docs/BENCHMARKS.md: per row the median wall time and the
least process CPU time of the repeats (after a warm-up call that loads the compiled kernels); on
the shared machine the CPU minimum is the figure that survives the load (state ``uptime``).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the source tree, not an install
from flexarm_ros.description.motion import load_motion, paper_motion
from flexarm_ros.description.paths import default_config_dir
from flexarm_ros.description.spec import load_manipulator, paper_config
from flexarm_ros.errors import ConfigError
from flexarm_ros.model import build_model, kernels, simulate
from flexarm_ros.model.drives import drive_arrays
from flexarm_ros.model.sensitivities import trajectory_sensitivities
from flexarm_ros.model.simulate import simulate_drives, time_grid


def _times(fn, repeats: int) -> tuple[float, float]:
    """(median wall time, least process CPU time) of ``repeats`` calls after a warm-up call."""
    fn()
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - t0)
    return statistics.median(wall), min(cpu)


def _eom_1000(K, g, q, qd, qdd, R, p, z, tau, A) -> None:
    for _ in range(1000):
        kernels.fk(K, q, R, p, z)
        kernels.rnea(K, q, qd, qdd, g, R, p, z, tau)
        kernels.crba(K, R, p, z, A)


def _search_rows(motion, repeats: int) -> list[tuple[str, tuple[float, float]]]:
    """What the full preset's search runs: a 9 s simulation at h = 10 ms, n = 5, without drive
    moments and of P alone, and one forward-sensitivity pass through it for 36 values on the
    corrected drives (linearised every 16th step, one thread): the pass in simulations."""
    model = build_model(paper_config())
    t = time_grid(9.0, 0.01)
    th, thd, thdd = drive_arrays(motion, t, model.drive_names)

    def sim():
        return simulate_drives(model, t, th, thd, thdd, moments=False, only_P=True)

    run, cols, m = sim(), np.array([0, 1, 2]), 36
    U = np.random.default_rng(0).normal(size=(t.size, 3, cols.size, m)) * 1e-3
    Phi0 = np.zeros((model.flex_index.size, m))
    t_sim = _times(sim, repeats)
    t_pass = _times(lambda: trajectory_sensitivities(model, run, cols, U, Phi0, every=16, threads=1),
                    repeats)
    return [(f"9 s simulation as the search runs it (n = 5, h = 10 ms, {t.size - 1} steps, P only)",
             t_sim),
            (f"one sensitivity pass through it (36 values, every 16th step linearised, one thread): "
             f"{t_pass[1] / t_sim[1]:.2f} simulations (CPU)", t_pass)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--n", type=int, nargs="+", default=[1, 2, 5, 10, 20],
                    help="numbers of rfe of the flexible link to simulate")
    args = ap.parse_args()
    motion = paper_motion()
    rows = []
    for n in args.n:
        for variant in ("nonlinear", "linear"):
            cfg = paper_config().with_flexible(n=n, variant=variant)
            model = build_model(cfg)
            t = _times(lambda m=model: simulate(m, motion), args.repeats)
            steps = round(motion.simulated_time / cfg.integrator.step)
            rows.append((f"5 s simulation, paper 90 deg, n = {n} ({len(model.flex_index)} flexible "
                         f"coordinates), {variant}, h = {cfg.integrator.step * 1e3:g} ms "
                         f"({steps} steps)", t))
    robot = Path(default_config_dir()) / "robots" / "ur5_flexible"
    try:
        ur5 = build_model(load_manipulator(robot / "flexible.yaml"))
    except ConfigError as exc:
        print(f"skipping the UR5: {exc}", file=sys.stderr)
    else:
        ur5_motion = load_motion(robot / "motion.yaml", drives=ur5.drive_names)
        t = _times(lambda: simulate(ur5, ur5_motion, t_end=5.0), args.repeats)
        rows.append((f"5 s simulation, UR5 (example-robot-data) with flexible forearm + 1 m "
                     f"extension, n = 5 each ({len(ur5.flex_index)} flexible coordinates), "
                     f"h = {ur5.config.integrator.step * 1e3:g} ms", t))
    rows += _search_rows(motion, args.repeats)
    for n in (5, 10):
        model = build_model(paper_config().with_flexible(n=n))
        nj = model.kernel.qidx.shape[0]
        R, p, z = np.empty((nj, 3, 3)), np.empty((nj, 3)), np.empty((nj, 3))
        q = np.random.default_rng(0).uniform(-1, 1, model.nq)
        qd, qdd, tau, A = q.copy(), q.copy(), np.zeros(model.nq), np.zeros((model.nq, model.nq))

        t = _times(partial(_eom_1000, model.kernel, model.gravity, q, qd, qdd, R, p, z, tau, A),
                   max(3, args.repeats // 4))
        t = (t[0] / 1000, t[1] / 1000)
        rows.append((f"one evaluation of eq. (5): kinematics + RNEA + mass matrix, n = {n} "
                     f"({model.nq} coordinates)", t))
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}")
    print(f"load average (uptime): {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print("| what | median wall time | least CPU time |\n|---|---|---|")
    for what, (wall, cpu) in rows:
        print(f"| {what} | {_fmt(wall)} | {_fmt(cpu)} |")


def _fmt(t: float) -> str:
    return f"{t * 1e3:.3f} ms" if t > 1e-4 else f"{t * 1e6:.2f} µs"


if __name__ == "__main__":
    main()
