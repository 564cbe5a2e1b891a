"""``flexarm batch --address`` against a real Ray cluster: a head node started with
``ray start --head`` and a second node with ``ray start --address`` (both on this machine, one
CPU each), the batch driven by the ``flexarm`` command as a process.

Run: ``python benchmarks/bench_ray_cluster.py [--grid config/grids/paper_small.yaml] [--items 8]``
Plans the first ``--items`` items of the grid (into fresh library directories) on: the head node
alone (1 CPU), the two-node cluster (2 CPUs), and for comparison a local Ray of ``--workers 1``
and ``--workers 2``; checks that every run gives the same decisive values; prints a Markdown
table for docs/BENCHMARKS.md (wall time of the whole command, items/s, speed-up per added
worker, both for the whole command and for its planning alone, from the tasks' submission to the
last result, as ``flexarm batch`` reports it). The two ``ray start --block`` commands are this
script's children: stopping them stops exactly this cluster, on every way out (``ray stop``
would stop every Ray of the machine).
"""

from __future__ import annotations

import argparse
import os
import re
import signal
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


def ray_node(*args: str, log: Path) -> subprocess.Popen:
    """``ray start --block ...`` as a child, returned once it says the node runs."""
    with open(log, "wb") as out:
        proc = subprocess.Popen([str(Path(sys.executable).parent / "ray"), "start", "--block",
                                 "--num-cpus=1", "--disable-usage-stats", *args], stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True)
    deadline = time.monotonic() + 300
    while b"Ray runtime started" not in log.read_bytes():
        if proc.poll() is not None or time.monotonic() > deadline:
            raise SystemExit(f"ray start {' '.join(args)} failed: {log.read_text()[-1500:]}")
        time.sleep(0.2)
    return proc


def stop_nodes(nodes: list[subprocess.Popen]) -> None:
    for proc in reversed(nodes):
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(90)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)


def batch(grid: Path, out: Path, *extra: str) -> tuple[float, float]:
    """The whole command's wall time and its planning time (as the command reports it)."""
    start = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "flexarm_ros.cli", "batch", "--grid", str(grid),
                          "--out", str(out), *extra], cwd=ROOT, capture_output=True, text=True,
                         timeout=3600)
    wall = time.perf_counter() - start
    if run.returncode:
        raise SystemExit(f"flexarm batch {' '.join(extra)} failed: {run.stderr[-1500:]}")
    planning = re.search(r"planning \(after Ray's start\): ([0-9.]+) s", run.stdout)
    return wall, float(planning.group(1)) if planning else float("nan")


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
                         *batch(gfile, out, "--workers", str(workers))))
            libs.append(out)
        address = f"127.0.0.1:{PORT}"
        nodes: list[subprocess.Popen] = []
        try:
            nodes.append(ray_node("--head", f"--port={PORT}", "--node-ip-address=127.0.0.1",
                                  "--include-dashboard=false", log=Path(tmp) / "head.log"))
            out = Path(tmp) / "head"
            rows.append(("cluster: head node only", 1, *batch(gfile, out, "--address", address)))
            libs.append(out)
            nodes.append(ray_node(f"--address={address}", "--node-ip-address=127.0.0.1",
                                  "--dashboard-agent-listen-port=52366",
                                  log=Path(tmp) / "node.log"))
            out = Path(tmp) / "two"
            rows.append(("cluster: head + second node", 2,
                         *batch(gfile, out, "--address", address)))
            libs.append(out)
        finally:
            stop_nodes(nodes)
        first = read_columns(libs[0])
        order = np.argsort(first["key"])
        for lib in libs[1:]:
            cols = read_columns(lib)
            o = np.argsort(cols["key"])
            np.testing.assert_allclose(np.asarray(cols["knots_rad"])[o],
                                       np.asarray(first["knots_rad"])[order], rtol=1e-9, atol=1e-12)
    load = os.getloadavg()[0]
    print(f"{items} items of {Path(args.grid).name}; load average {load:.1f} before the runs' end\n")
    print("| run | CPUs | wall (whole command) | items/s | speed-up vs 1 CPU of its kind | "
          "planning alone (after Ray's start) | items/s | speed-up |")
    print("|---|---|---|---|---|---|---|---|")
    base = {"local": rows[0][2:], "cluster": rows[2][2:]}
    for name, cpus, wall, planning in rows:
        ref_wall, ref_planning = base["cluster" if name.startswith("cluster") else "local"]
        print(f"| {name} | {cpus} | {wall:.1f} s | {items / wall:.2f} | {ref_wall / wall:.2f}x | "
              f"{planning:.1f} s | {items / planning:.2f} | {ref_planning / planning:.2f}x |")
    print("\nevery run gave the same decisive values (rtol 1e-9)")


if __name__ == "__main__":
    main()
