"""``flexarm batch --address`` against a real Ray cluster: a head node started with
``ray start --head`` and a second node with ``ray start --address`` (both on this machine, one
CPU each), the batch driven by the ``flexarm`` command as a process.

Run: ``python benchmarks/bench_ray_cluster.py [--grid config/grids/paper_small.yaml] [--items 8]``
Plans the first ``--items`` items of the grid (into fresh library directories) on: the head node
alone (1 CPU), the two-node cluster (2 CPUs), and for comparison a local Ray of ``--workers 1``
and ``--workers 2``; checks that every run gives the same decisive values; prints two Markdown
tables for docs/BENCHMARKS.md:

* wall time of the whole command, items/s, speed-up per added worker, both for the whole command
  and for its planning alone (from the items' submission, after Ray's start and the workers'
  warm-up, to the last result, as ``flexarm batch`` reports it);
* the CPU seconds per item of every process of the run (:mod:`proc_cpu`: the driver, the Ray
  workers, the raylets and GCS, Ray's agents and monitors; a cluster's node processes counted
  from the batch's start to its end) against the serial planner's (:func:`plan_item` in a loop
  in one process, its kernels loaded): the overhead, a figure that survives a loaded machine
  where the wall-time ratios do not;
* the machine's own ceiling for two workers: two serial planners side by side against one
  (:func:`machine_ceiling`).

The two ``ray start --block`` commands are this script's children: stopping them stops exactly
this cluster, on every way out (``ray stop`` would stop every Ray of the machine). ``--lean``
starts the cluster's nodes with ``RAY_<name>`` environment variables of
:data:`flexarm_ros.planner.batch.LEAN_RAY_CONFIG` (what a local batch's Ray gets).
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
from proc_cpu import TreeSampler

from flexarm_ros.planner.library import read_columns

PORT = 6399
KINDS = ("worker", "driver", "raylet", "gcs", "agents", "monitors", "other")

SERIAL = """
import sys, time
from flexarm_ros.planner.library import load_grid, plan_item
from flexarm_ros.model import build_model
grid = load_grid(sys.argv[1])
model = build_model(grid.robot)
plan_item(model, grid.settings, grid.family, grid.items[0])  # the kernels loaded
start = time.process_time()
for item in grid.items:
    plan_item(model, grid.settings, grid.family, item)
print((time.process_time() - start) / len(grid.items))
"""
"""The serial planner's CPU seconds per item, in a process of the installed package (whose
kernel cache ``flexarm compile`` filled; the checkout's would compile first)."""


def machine_ceiling(gfile: Path) -> float:
    """The throughput of two serial planners side by side (no Ray; each plans every item after
    its kernels are loaded, :data:`SERIAL`) over one alone: what two processes can get from
    this machine's two cores at all (shared caches, memory, clocks), the ceiling of any
    two-worker batch. From the processes' wall times (``SERIAL`` timed by the wall clock)."""
    script = SERIAL.replace("time.process_time()", "time.perf_counter()")

    def started() -> subprocess.Popen:
        return subprocess.Popen([sys.executable, "-c", script, str(gfile)], cwd="/tmp",
                                stdout=subprocess.PIPE, text=True)

    def per_item(procs: list[subprocess.Popen]) -> list[float]:
        return [float(p.communicate()[0]) for p in procs]

    one = per_item([started()])[0]
    two = max(per_item([started(), started()]))
    return 2 * one / two


def ray_node(*args: str, log: Path, env: dict[str, str] | None = None) -> subprocess.Popen:
    """``ray start --block ...`` as a child, returned once it says the node runs."""
    with open(log, "wb") as out:
        proc = subprocess.Popen([str(Path(sys.executable).parent / "ray"), "start", "--block",
                                 "--num-cpus=1", "--disable-usage-stats", *args], stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True,
                                env={**os.environ, **(env or {})})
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


def batch(grid: Path, out: Path, *extra: str, nodes: list[subprocess.Popen] = ()
          ) -> tuple[float, float, dict[str, float]]:
    """The whole command's wall time, its planning time (as the command reports it) and the CPU
    seconds by kind of process: the command's tree, and the ``nodes``' trees (a cluster's
    processes) from before the command to its end."""
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "flexarm_ros.cli", "batch", "--grid",
                             str(grid), "--out", str(out), *extra], cwd="/tmp",
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sampler = TreeSampler(proc.pid, [p.pid for p in nodes])
    stdout, stderr = proc.communicate(timeout=3600)
    wall = time.perf_counter() - start
    cpu = sampler.stop()
    if proc.returncode:
        raise SystemExit(f"flexarm batch {' '.join(extra)} failed: {stderr[-1500:]}")
    planning = re.search(r"planning \(after [^)]*\): ([0-9.]+) s", stdout)
    return wall, float(planning.group(1)) if planning else float("nan"), cpu


def trimmed_grid(path: str, items: int, tmp: Path) -> tuple[Path, int]:
    """The grid file at ``path`` cut to its first ``items`` items, written into ``tmp``."""
    data = yaml.safe_load(Path(path).read_text())
    if "sample" in data:  # a random sample: its first --items draws
        data["sample"] = {**data["sample"], "count": min(items, data["sample"]["count"])}
        count = data["sample"]["count"]
    else:  # the first --items combinations: trim the grid's lists (and its drives')
        grid = data["grid"] = yaml.safe_load(yaml.safe_dump(data["grid"]))
        axes = [grid[k] for k in grid if isinstance(grid[k], list)]
        axes += [box for d in grid.get("drives", {}).values() for box in d.values()]
        while np.prod([len(v) for v in axes]) > items:
            max((v for v in axes if len(v) > 1), key=len).pop()
        count = int(np.prod([len(v) for v in axes]))
    if "robot" in data:  # relative to the grid file, which is copied elsewhere
        data["robot"] = str((Path(path).resolve().parent / data["robot"]).resolve())
    gfile = tmp / "grid.yaml"
    gfile.write_text(yaml.safe_dump(data))
    return gfile, count


def lean_env() -> dict[str, str]:
    """:data:`LEAN_RAY_CONFIG` as the ``RAY_<name>`` variables ``ray start`` reads."""
    from flexarm_ros.planner.batch import LEAN_RAY_CONFIG

    return {f"RAY_{k}": str(int(v) if isinstance(v, bool) else v)
            for k, v in LEAN_RAY_CONFIG.items()}


def cluster_rows(gfile: Path, tmp: Path, env: dict[str, str]) -> list[tuple]:
    """The head node alone, then head + a second node, each planning ``gfile`` into a library."""
    address = f"127.0.0.1:{PORT}"
    nodes: list[subprocess.Popen] = []
    rows = []
    try:
        nodes.append(ray_node("--head", f"--port={PORT}", "--node-ip-address=127.0.0.1",
                              "--include-dashboard=false", log=tmp / "head.log", env=env))
        rows.append(("cluster: head node only", 1, tmp / "head",
                     *batch(gfile, tmp / "head", "--address", address, nodes=nodes)))
        nodes.append(ray_node(f"--address={address}", "--node-ip-address=127.0.0.1",
                              "--dashboard-agent-listen-port=52366", log=tmp / "node.log",
                              env=env))
        rows.append(("cluster: head + second node", 2, tmp / "two",
                     *batch(gfile, tmp / "two", "--address", address, nodes=nodes)))
    finally:
        stop_nodes(nodes)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default=str(ROOT / "config/grids/paper_small.yaml"))
    ap.add_argument("--items", type=int, default=8)
    ap.add_argument("--lean", action="store_true", help="the cluster's nodes with "
                    "LEAN_RAY_CONFIG as RAY_<name> variables")
    ap.add_argument("--no-cluster", action="store_true", help="the local runs only")
    args = ap.parse_args()
    loads = [os.getloadavg()[0]]
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        gfile, items = trimmed_grid(args.grid, args.items, tmp)
        subprocess.run([sys.executable, "-m", "flexarm_ros.cli", "compile"], cwd="/tmp",
                       check=True, capture_output=True)  # kernels cached (fast when they are)
        serial = float(subprocess.run([sys.executable, "-c", SERIAL, str(gfile)], cwd="/tmp",
                                      check=True, capture_output=True, text=True).stdout)
        ceiling = machine_ceiling(gfile)
        rows = [("local Ray, --workers 1", 1, tmp / "local1",
                 *batch(gfile, tmp / "local1", "--workers", "1")),
                ("local Ray, --workers 2", 2, tmp / "local2",
                 *batch(gfile, tmp / "local2", "--workers", "2"))]
        loads.append(os.getloadavg()[0])
        if not args.no_cluster:
            rows += cluster_rows(gfile, tmp, lean_env() if args.lean else {})
        loads.append(os.getloadavg()[0])
        first = read_columns(rows[0][2])
        order = np.argsort(first["key"])
        for row in rows[1:]:
            cols = read_columns(row[2])
            o = np.argsort(cols["key"])
            np.testing.assert_allclose(np.asarray(cols["knots_rad"])[o],
                                       np.asarray(first["knots_rad"])[order], rtol=1e-9, atol=1e-12)
    print(f"{items} items of {Path(args.grid).name}; load average (1 min) "
          f"{', '.join(f'{x:.1f}' for x in loads)} (start, after the local runs, end)\n")
    print("| run | CPUs | wall (whole command) | items/s | speed-up vs 1 CPU of its kind | "
          "planning alone (after Ray's start and the warm-up) | items/s | speed-up |")
    print("|---|---|---|---|---|---|---|---|")
    base = {"local": rows[0][3:5], "cluster": rows[2][3:5] if len(rows) > 2 else (1, 1)}
    for name, cpus, _, wall, planning, _ in rows:
        ref_wall, ref_planning = base["cluster" if name.startswith("cluster") else "local"]
        print(f"| {name} | {cpus} | {wall:.1f} s | {items / wall:.2f} | {ref_wall / wall:.2f}x | "
              f"{planning:.1f} s | {items / planning:.2f} | {ref_planning / planning:.2f}x |")
    print(f"\nCPU seconds per item, every process of the run (the serial planner: {serial:.3f} s "
          "an item, kernels loaded)\n")
    print("| run | all | overhead vs serial | " + " | ".join(KINDS) + " | worker processes |")
    print("|---|---|---|" + "---|" * (len(KINDS) + 1))
    for name, _, _, _, _, cpu in rows:
        total = sum(cpu.get(k, 0.0) for k in KINDS) / items
        print(f"| {name} | {total:.3f} | {100 * (total / serial - 1):+.0f} % | "
              + " | ".join(f"{cpu.get(k, 0.0) / items:.3f}" for k in KINDS)
              + f" | {cpu['worker processes']} |")
    print("\nevery run gave the same decisive values (rtol 1e-9)")
    print(f"two serial planners side by side (no Ray, each planning every item): {ceiling:.2f}x "
          "the throughput of one: this machine's ceiling for two workers")


if __name__ == "__main__":
    main()
