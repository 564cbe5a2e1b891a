"""Old code against new code: the trajectories of every shipped robot, written by one tree and
compared with another's (issue 23: a speed change must leave the results equal to <= 1e-9).

Run each tree in its own process with its own numba cache, then compare:

    NUMBA_CACHE_DIR=$(mktemp -d) PYTHONPATH=OLD python benchmarks/compare_trees.py dump old.npz
    NUMBA_CACHE_DIR=$(mktemp -d) PYTHONPATH=NEW python benchmarks/compare_trees.py dump new.npz
    python benchmarks/compare_trees.py compare old.npz new.npz

``dump`` simulates with whatever ``flexarm_ros`` is first on the path (state it: it prints the
file it imported): the paper arm (n = 1, 2, 5, 10, 20, both variants, 5 s at h = 5 ms, as
``simulate`` runs it: phi, phi', phi'', P, the rigid P, the tip deflection, the drive moments),
the planner's runs (n = 5, h = 10 ms, 9 s: P only without moments, and a sensitivity pass dP for
36 values, every 16th and every step linearised), and each robot in config/robots with a
motion.yaml. ``compare`` prints the largest absolute difference of every array and fails (exit
1) if one exceeds ``--tol`` (default 1e-9) or an array is missing or differently shaped.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def _arrays(prefix: str, sim) -> dict[str, np.ndarray]:
    out = {}
    for name in ("phi", "phi_d", "phi_dd", "moments", "P", "P_rigid", "tip_deflection", "iterations"):
        value = getattr(sim, name)
        if value is not None:
            out[f"{prefix}/{name}"] = np.asarray(value, dtype=float)
    return out


def dump(path: str) -> None:
    import flexarm_ros
    from flexarm_ros.description.motion import load_motion, paper_motion
    from flexarm_ros.description.paths import default_config_dir
    from flexarm_ros.description.spec import load_manipulator, paper_config
    from flexarm_ros.errors import ConfigError
    from flexarm_ros.model import build_model, simulate
    from flexarm_ros.model.drives import drive_arrays
    from flexarm_ros.model.sensitivities import trajectory_sensitivities
    from flexarm_ros.model.simulate import simulate_drives, time_grid

    print(f"flexarm_ros from {Path(flexarm_ros.__file__).parent}", file=sys.stderr)
    data: dict[str, np.ndarray] = {}
    motion = paper_motion()
    for n in (1, 2, 5, 10, 20):
        for variant in ("nonlinear", "linear"):
            model = build_model(paper_config().with_flexible(n=n, variant=variant))
            data.update(_arrays(f"paper_n{n}_{variant}", simulate(model, motion)))
    model = build_model(paper_config())
    t = time_grid(9.0, 0.01)
    th, thd, thdd = drive_arrays(motion, t, model.drive_names)
    for moments, only_p in ((False, True), (True, True), (False, False)):
        run = simulate_drives(model, t, th, thd, thdd, moments=moments, only_P=only_p)
        data.update(_arrays(f"search_moments{int(moments)}_onlyP{int(only_p)}", run))
    run = simulate_drives(model, t, th, thd, thdd, moments=False, only_P=True)
    cols, m = np.array([0, 1, 2]), 36
    U = np.random.default_rng(0).normal(size=(t.size, 3, cols.size, m)) * 1e-3
    Phi0 = np.random.default_rng(1).normal(size=(model.flex_index.size, m)) * 1e-4
    for every in (1, 16):
        for exact in (True, False):
            data[f"dP_every{every}_exact{int(exact)}"] = trajectory_sensitivities(
                model, run, cols, U, Phi0, every=every, exact=exact, threads=1)
    data["dP_every16_threads2"] = trajectory_sensitivities(model, run, cols, U, Phi0, every=16,
                                                           threads=2)
    for robot in sorted((Path(default_config_dir()) / "robots").iterdir()):
        if not (robot / "motion.yaml").is_file():
            continue
        try:
            model = build_model(load_manipulator(robot / "flexible.yaml"))
        except ConfigError as exc:
            print(f"skipping {robot.name}: {exc}", file=sys.stderr)
            continue
        for variant in ("nonlinear", "linear"):
            sim = simulate(model, load_motion(robot / "motion.yaml", drives=model.drive_names),
                           variant=variant)
            data.update(_arrays(f"{robot.name}_{variant}", sim))
    np.savez(path, **data)
    print(f"{len(data)} arrays written to {path}", file=sys.stderr)


def compare(old: str, new: str, tol: float) -> int:
    a, b = np.load(old), np.load(new)
    bad = sorted(set(a.files) ^ set(b.files))
    for name in bad:
        print(f"{name}: only in {'the old' if name in a.files else 'the new'} file")
    worst = 0.0
    for name in sorted(set(a.files) & set(b.files)):
        x, y = a[name], b[name]
        if x.shape != y.shape:
            print(f"{name}: shape {x.shape} != {y.shape}")
            bad.append(name)
            continue
        d = float(np.max(np.abs(x - y))) if x.size else 0.0
        scale = float(np.max(np.abs(x))) if x.size else 0.0
        worst = max(worst, d)
        flag = "" if d <= tol else "  > tol"
        print(f"{name:45s} max |old - new| = {d:.3e} (max |old| {scale:.3e}){flag}")
        if d > tol:
            bad.append(name)
    print(f"{len(a.files)} arrays, largest difference {worst:.3e}; "
          f"{'all within' if not bad else f'{len(bad)} not within'} {tol:g}")
    return 1 if bad else 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("dump")
    d.add_argument("out")
    c = sub.add_parser("compare")
    c.add_argument("old")
    c.add_argument("new")
    c.add_argument("--tol", type=float, default=1e-9)
    args = ap.parse_args()
    if args.cmd == "dump":
        dump(args.out)
    else:
        sys.exit(compare(args.old, args.new, args.tol))


if __name__ == "__main__":
    main()
