"""``flexarm batch --address`` against a real Ray cluster (issue 23): a head node started with
``ray start --head`` and a second node with ``ray start --address``, both on this machine with
one CPU each, the batch driven by the ``flexarm`` command as a process, as a user would.

The truth: every item's knots equal :func:`plan_item` run in this process on the same model,
settings and item (the serial planner), and the journal names two different Ray nodes (a local
Ray has one). Both ``ray start`` commands run with ``--block`` as children of this test, so
stopping them stops exactly this cluster (``ray stop`` would stop every Ray of the machine).
A batch without ``--address`` run beside that cluster starts a Ray of its own.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from flexarm_ros.model import build_model
from flexarm_ros.planner.library import load_grid, plan_item

pytest.importorskip("ray")

RAY = Path(sys.executable).parent / "ray"
PATIENCE = float(os.environ.get("FLEXARM_TEST_PATIENCE", "3"))
# n = 2, a 10 ms search step, least squares: an item plans in well under a second
CHEAP = {"n": 2, "presets": ["paper"], "overrides": {"method": "least-squares", "step": 0.01}}
GRID = {"drives": {"theta1": {"start": [0.0], "end": [30.0, 60.0, 90.0]},
                   "theta2": {"start": [45.0], "end": [46.0, 50.0]}},
        "duration": [2.0], "payload": [0.0]}


def _free_ports(count: int) -> list[int]:
    """``count`` distinct ports free on the loopback now (bound together, then released)."""
    socks = [socket.socket() for _ in range(count)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def _start(args: list[str], log: Path) -> subprocess.Popen:
    """``ray start ... --block`` as a child in its own session, its output to ``log``; returns
    once it says the node runs (or raises with the log's tail)."""
    with open(log, "wb") as out:
        proc = subprocess.Popen([str(RAY), "start", "--block", "--num-cpus=1",
                                 "--disable-usage-stats", *args], stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True)
    deadline = time.monotonic() + 60 * PATIENCE
    while b"Ray runtime started" not in log.read_bytes():
        if proc.poll() is not None or time.monotonic() > deadline:
            _stop(proc)
            raise AssertionError(f"ray start {' '.join(args)}: {log.read_text()[-2000:]}")
        time.sleep(0.2)
    return proc


def _stop(proc: subprocess.Popen) -> None:
    """SIGTERM to ``ray start --block``, which stops the node's processes; SIGKILL to the
    whole session if it does not end (Ray's reaper then stops what is left)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(30 * PATIENCE)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(30)


@pytest.fixture
def cluster(tmp_path):
    """The address of a two-node Ray cluster on this machine, stopped after the test."""
    gcs, agent_head, agent_node = _free_ports(3)
    head = _start(["--head", f"--port={gcs}", "--node-ip-address=127.0.0.1",
                   "--include-dashboard=false", f"--dashboard-agent-listen-port={agent_head}"],
                  tmp_path / "head.log")
    nodes = [head]
    try:
        nodes.append(_start([f"--address=127.0.0.1:{gcs}", "--node-ip-address=127.0.0.1",
                             f"--dashboard-agent-listen-port={agent_node}"],
                            tmp_path / "node.log"))
        yield f"127.0.0.1:{gcs}"
    finally:
        for proc in reversed(nodes):
            _stop(proc)


def test_a_batch_on_a_two_node_cluster_shares_the_items_and_equals_the_serial_planner(
        cluster, tmp_path):
    grid_file = tmp_path / "grid.yaml"
    grid_file.write_text(yaml.safe_dump({**CHEAP, "grid": GRID}))
    out = tmp_path / "library"
    run = subprocess.run([sys.executable, "-m", "flexarm_ros.cli", "batch", "--grid",
                          str(grid_file), "--out", str(out), "--address", cluster],
                         capture_output=True, text=True, timeout=300 * PATIENCE)
    assert run.returncode == 0, run.stderr[-3000:]
    records = [json.loads(line) for line in (out / "items.jsonl").read_text().splitlines()]
    grid = load_grid(grid_file)
    assert len(records) == len(grid.items) == 6
    assert all(r["status"] == "done" for r in records), [r["failure"] for r in records]
    nodes = {r["node"] for r in records}
    assert len(nodes) == 2, f"one Ray node planned every item: {nodes}"
    assert "planned on 2 Ray nodes" in run.stdout + run.stderr
    # a batch without --address beside the running cluster starts a Ray of its own (ray.init
    # without an address joins any Ray on the machine and there refused --workers)
    local = tmp_path / "local"
    run = subprocess.run([sys.executable, "-m", "flexarm_ros.cli", "batch", "--grid",
                          str(grid_file), "--out", str(local), "--workers", "1"],
                         capture_output=True, text=True, timeout=300 * PATIENCE)
    assert run.returncode == 0, run.stderr[-3000:]
    local_records = [json.loads(x) for x in (local / "items.jsonl").read_text().splitlines()]
    assert len(local_records) == 6 and len({r["node"] for r in local_records} - nodes) == 1
    model = build_model(grid.robot)
    by_key = {r["key"]: r for r in records}
    for item in grid.items:
        serial = plan_item(model, grid.settings, grid.family, item).record
        for library in (by_key, {r["key"]: r for r in local_records}):
            np.testing.assert_allclose(library[item.key]["knots_rad"], serial["knots_rad"],
                                       rtol=1e-9, atol=1e-12)
