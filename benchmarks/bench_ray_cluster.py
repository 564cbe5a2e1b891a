"""``flexarm batch --address`` against a real Ray cluster: a head node started with
``ray start --head`` and a second node with ``ray start --address`` (both on this machine, one
CPU each), the batch driven by the ``flexarm`` command as a process.

Run: ``python benchmarks/bench_ray_cluster.py [--grid config/grids/paper_small.yaml] [--items 8]``
Plans the first ``--items`` items of the grid (into fresh library directories) on: the head node
alone (1 CPU), the two-node cluster (2 CPUs), and for comparison a local Ray of ``--workers 1``
and ``--workers 2``; checks that every run gives the same decisive values; prints a Markdown
table for docs/BENCHMARKS.md (wall time of the whole command, items/s, speed-up per added
worker). The cluster is stopped (``ray stop``) on every way out.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from flexarm_ros.planner.library import read_columns

PORT = 6399


def ray_cmd(*args: str) -> None:
    subprocess.run([str(Path(sys.executable).parent / "ray"), *args], check=True,
                   capture_output=True, text=True, timeout=300)


def batch(grid: Path, out: Path, *extra: str) -> float:
    start = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "flexarm_ros.cli", "batch", "--grid", str(grid),
                          "--out", str(out), *extra], cwd=ROOT, capture_output=True, text=True,
                         timeout=3600)
    if run.returncode:
        raise SystemExit(f"flexarm batch {' '.join(extra)} failed: {run.stderr[-1500:]}")
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default=str(ROOT / "config/grids/paper_small.yaml"))
    ap.add_argument("--items", type=int, default=8)
    args = ap.parse_args()
    data = yaml.safe_load(Path(args.grid).read_text())
    rows, libs = [], []
    with tempfile.TemporaryDirectory() as tmp:
        if "sample" in data:  # a random sample: its first --items draws
            data["sample"] = {**data["sample"], "count": min(args.items, data["sample"]["count"])}
            items = data["sample"]["count"]
        else:  # the first --items combinations: trim the grid's lists (and its drives')
            grid = data["grid"] = yaml.safe_load(yaml.safe_dump(data["grid"]))
            axes = [grid[k] for k in grid if isinstance(grid[k], list)]
            axes += [box for d in grid.get("drives", {}).values() for box in d.values()]
            while np.prod([len(v) for v in axes]) > args.items:
                max((v for v in axes if len(v) > 1), key=len).pop()
            items = int(np.prod([len(v) for v in axes]))
        gfile = Path(tmp) / "grid.yaml"
        if "robot" in data:  # relative to the grid file, which is copied elsewhere
            data["robot"] = str((Path(args.grid).resolve().parent / data["robot"]).resolve())
        gfile.write_text(yaml.safe_dump(data))
        batch(gfile, Path(tmp) / "warm_up", "--workers", "1")  # kernels compiled and cached
        for workers in (1, 2):
            out = Path(tmp) / f"local{workers}"
            rows.append((f"local Ray, --workers {workers}", workers,
                         batch(gfile, out, "--workers", str(workers))))
            libs.append(out)
        address = f"127.0.0.1:{PORT}"
        try:
            ray_cmd("start", "--head", f"--port={PORT}", "--num-cpus=1",
                    "--include-dashboard=false", "--disable-usage-stats")
            out = Path(tmp) / "head"
            rows.append(("cluster: head node only", 1, batch(gfile, out, "--address", address)))
            libs.append(out)
            ray_cmd("start", f"--address={address}", "--num-cpus=1")
            out = Path(tmp) / "two"
            rows.append(("cluster: head + second node", 2, batch(gfile, out, "--address", address)))
            libs.append(out)
        finally:
            subprocess.run([str(Path(sys.executable).parent / "ray"), "stop", "--force"],
                           capture_output=True, timeout=120)
        first = read_columns(libs[0])
        order = np.argsort(first["key"])
        for lib in libs[1:]:
            cols = read_columns(lib)
            o = np.argsort(cols["key"])
            np.testing.assert_allclose(np.asarray(cols["knots_rad"])[o],
                                       np.asarray(first["knots_rad"])[order], rtol=1e-9, atol=1e-12)
    load = os.getloadavg()[0]
    print(f"{items} items of {Path(args.grid).name}; load average {load:.1f} before the runs' end\n")
    print("| run | CPUs | wall (whole command) | items/s | speed-up vs 1 CPU of its kind |")
    print("|---|---|---|---|---|")
    base = {"local": rows[0][2], "cluster": rows[2][2]}
    for name, cpus, wall in rows:
        ref = base["cluster" if name.startswith("cluster") else "local"]
        print(f"| {name} | {cpus} | {wall:.1f} s | {items / wall:.2f} | {ref / wall:.2f}x |")
    print("\nevery run gave the same decisive values (rtol 1e-9)")


if __name__ == "__main__":
    main()
