"""Batch planning on Ray: every item of a grid (:mod:`flexarm_ros.planner.library`) as a Ray
task, on a local Ray with the machine's cores or on a running cluster.

The model and the settings go into Ray's object store once (``ray.put``). Before the items,
one warm-up task per CPU loads the planner and its compiled kernels in every worker (about 1 s
a worker, paid once per worker, not per item: Ray keeps the worker for the job's later tasks).
Then each task gets the references and plans one item
(:func:`flexarm_ros.planner.library.plan_item`), the longest motions first (the planning cost
grows with the motion time: the last items to finish are short ones, so the workers end
together), at most :data:`IN_FLIGHT_PER_CPU` tasks per CPU submitted at a time (the driver's
work per result stays small and constant however large the grid). The driver writes every
result as it arrives (:meth:`Library.add`: trajectory, then the journal line, flushed), so a
killed run loses at most the items in flight and a re-run skips the finished ones. Ray is
imported here only, when a batch runs: the rest of the package does not pay its import.
"""

from __future__ import annotations

import itertools
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flexarm_ros.errors import ConfigError
from flexarm_ros.model.builder import build_model
from flexarm_ros.planner.library import Grid, ItemOutcome, Library, LibraryItem, plan_item
from flexarm_ros.planner.settings import settings_with_overrides

IN_FLIGHT_PER_CPU = 2
"""Tasks submitted per CPU of the Ray at a time: one running and one queued, so that a worker
starts its next item as soon as it returns one, while the driver waits on a short list (the
whole grid at once made every ``ray.wait`` walk every pending item: 1.4 ms with 2000)."""

LEAN_RAY_CONFIG: dict[str, Any] = {
    "enable_metrics_collection": False,
    "task_events_report_interval_ms": 0,
    "enable_timeline": False,
    "event_stats": False,
    "debug_dump_period_milliseconds": 0,
    "raylet_report_resources_period_milliseconds": 1000,
    "raylet_check_gc_period_milliseconds": 1000,
    "local_fs_monitor_interval_ms": 1000,
}
"""Ray settings (``src/ray/common/ray_config_def.h``) for a Ray this module starts: no metrics,
task events, timeline or event-loop statistics (observability only: a batch reports its own
progress), and the raylet's 100 ms periodic checks at 1 s (one node, nothing to balance
against). An idle local Ray with 2 workers then takes 3.1 % of a core instead of 4.2 %
(docs/BENCHMARKS.md); every core's share not taken by Ray's daemons goes to the planning. A
cluster's nodes take their settings from ``ray start`` (``RAY_<name>`` environment variables)."""


@dataclass
class BatchReport:
    """What a batch run did: items of the grid, skipped (finished before), planned now, failed
    now (with their reasons), the run's wall time, the library's columnar file; on Ray also the
    warm-up of its ``workers`` (the planner and its kernels loaded in each, in parallel), the
    planning time (from the items' submission, after the warm-up, to the last result: what
    scales with workers, without Ray's start, the robot's build and the warm-up) and the items
    each Ray node planned."""

    total: int
    skipped: int
    planned: int
    failed: list[tuple[str, str]] = field(default_factory=list)
    wall_time: float = 0.0
    item_times: list[float] = field(default_factory=list)
    reductions: list[float] = field(default_factory=list)
    columns_file: Path | None = None
    nodes: dict[str, int] = field(default_factory=dict)
    planning_time: float = 0.0
    warm_up_time: float = 0.0
    workers: int = 0

    def lines(self) -> list[str]:
        """The summary printed at the end of a run."""
        out = [f"{self.total} items: {self.skipped} finished before, {self.planned} planned now "
               f"({len(self.failed)} failed) in {self.wall_time:.1f} s"]
        if self.item_times:
            t = np.asarray(self.item_times)
            out.append(f"item wall time: mean {t.mean():.2f} s, max {t.max():.2f} s; "
                       f"{self.planned / max(self.wall_time, 1e-9):.2f} items/s")
            if self.warm_up_time > 0:
                out.append(f"workers ready (planner and kernels loaded in {self.workers} in "
                           f"parallel): {self.warm_up_time:.1f} s")
            if self.planning_time > 0:
                out.append(f"planning (after Ray's start and the warm-up): "
                           f"{self.planning_time:.1f} s, "
                           f"{self.planned / self.planning_time:.2f} items/s, "
                           f"{t.sum() / self.planning_time:.2f} items in flight on average")
        if self.reductions:
            r = np.asarray(self.reductions)
            out.append(f"objective reduction (re-simulated, step-converged): median "
                       f"{np.median(r):.1f} %, min {r.min():.1f} %")
        if len(self.nodes) > 1:  # a cluster: how the items were shared
            shares = ", ".join(f"{node[:8]} {count}" for node, count in
                               sorted(self.nodes.items(), key=lambda kv: -kv[1]))
            out.append(f"planned on {len(self.nodes)} Ray nodes (items per node id): {shares}")
        out += [f"failed {k}: {why}" for k, why in self.failed[:10]]
        if self.columns_file is not None:
            out.append(f"written: {self.columns_file}")
        return out


class Progress:
    """A progress line with rate and ETA, at most once a second (and at the end)."""

    def __init__(self, total: int, write: Callable[[str], None]) -> None:
        self.total, self.write = total, write
        self.done = self.failed = 0
        self.start = self.last = time.perf_counter()

    def update(self, failed: bool, final: bool = False) -> None:
        self.done += 1
        self.failed += failed
        now = time.perf_counter()
        if now - self.last < 1.0 and self.done < self.total and not final:
            return
        self.last = now
        elapsed = now - self.start
        eta = elapsed / self.done * (self.total - self.done)
        width = 30
        bar = "#" * int(width * self.done / max(self.total, 1))
        self.write(f"[{bar:<{width}}] {self.done}/{self.total} {100 * self.done / self.total:5.1f} %"
                   f"  {self.failed} failed  elapsed {elapsed:6.1f} s  ETA {eta:6.1f} s")


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _record(report: BatchReport, lib: Library, outcome: ItemOutcome, progress: Progress) -> None:
    lib.add(outcome)
    r = outcome.record
    report.planned += 1
    report.item_times.append(r["wall_time_s"])
    if r.get("node"):
        report.nodes[r["node"]] = report.nodes.get(r["node"], 0) + 1
    if r["status"] == "failed":
        report.failed.append((r["key"], r["failure"]))
    else:
        report.reductions.append(r["summary"]["reduction_percent"])
    progress.update(r["status"] == "failed")


def _open_library(out: str | Path, grid: Grid, write: Callable[[str], None]) -> Library:
    """:meth:`Library.open` for ``grid``, saying what a torn journal line it dropped held."""
    lib = Library.open(out, grid)
    if lib.dropped:
        write(f"library {lib.path}: the last line of items.jsonl was torn (a killed run): its "
              f"{lib.dropped} bytes moved to items.torn; that item is planned again")
    return lib


def run_serial(grid: Grid, out: str | Path, *, write: Callable[[str], None] = _stderr,
               ) -> BatchReport:
    """The same batch as :func:`run_batch`, in a plain loop in this process (the reference the
    Ray run is compared with, and the benchmark's serial baseline)."""
    start = time.perf_counter()
    lib = _open_library(out, grid, write)
    todo = [it for it in grid.items if it.key not in lib.finished]
    report = BatchReport(len(grid.items), len(grid.items) - len(todo), 0)
    model = build_model(grid.robot)
    progress = Progress(len(todo), write)
    for item in todo:
        _record(report, lib, plan_item(model, grid.settings, grid.family, item), progress)
    report.columns_file = lib.write_columns()
    report.wall_time = time.perf_counter() - start
    return report


def _plan_on_a_node(base, settings, family, item: LibraryItem) -> ItemOutcome:
    """:func:`plan_item` as a Ray task: its record also names the Ray node that planned it
    (``node``, the node id in hex), so a cluster run says how its items were shared; the
    trajectory comes back as its CSV text, formatted here (~13 ms an item: in the driver it
    was work done one item after another, which every added worker waited on)."""
    import ray

    outcome = plan_item(base, settings, family, item)
    outcome.record["node"] = ray.get_runtime_context().get_node_id()
    if outcome.trajectory is not None:
        outcome.trajectory_csv, outcome.trajectory = outcome.trajectory.csv_text(), None
    return outcome


def _warm_up(base, settings, family, items: list[LibraryItem]) -> float:
    """A Ray task run once in each worker before the items: imports the planner (its module is
    this task's) and loads numba's compiled kernels from the disk cache by planning each of
    ``items`` (the shortest motion of each preset) on the one-element model with one
    evaluation (the kernels are typed by the arrays' kinds, not their sizes: the same machine
    code as the real items'). Without it a worker's first item paid about 1 s more
    (docs/BENCHMARKS.md), inside the planning. Returns the worker's CPU seconds so far."""
    small = build_model(base.config.with_flexible(n=1))
    for item in items:
        quick = {item.preset: settings_with_overrides(settings[item.preset],
                                                      {"max_evaluations": 1})}
        plan_item(small, quick, family, item)  # never raises: a failed item is a record
    return time.process_time()


def _failed_outcome(item: LibraryItem, exc: BaseException) -> ItemOutcome:
    """The record of an item whose task itself died (worker crash, object lost)."""
    return ItemOutcome({"key": item.key, "preset": item.preset, **item.parameters.degrees(),
                        "status": "failed", "failure": f"{type(exc).__name__}: {exc}",
                        "wall_time_s": float("nan")})


def check_address(address: str, timeout: float = 5.0) -> None:
    """Refuse, in one line, a cluster address nothing answers at: ``ray.init`` retries a dead
    address for minutes, printing C++ warnings. ``host:port`` (the GCS of ``ray start --head``)
    or ``ray://host:port`` (Ray Client) is probed with one TCP connection; ``auto`` is Ray's
    own search and is left to it."""
    if address == "auto":
        return
    host, sep, port = address.split("://", 1)[-1].rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ConfigError(f"--address {address}: not host:port (the address `ray start --head` "
                          "prints, e.g. 127.0.0.1:6379, or ray://host:10001)")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout).close()
    except OSError as exc:
        raise ConfigError(f"--address {address}: no Ray cluster answers there "
                          f"({exc.strerror or exc}); start one with `ray start --head "
                          f"--port={port}`, or give the address it printed") from None


def longest_first(items: list[LibraryItem]) -> list[LibraryItem]:
    """``items`` by falling motion time t_k (stable): an item's planning cost grows with the
    simulated time (correlation 0.7 over 24 full-preset items), so submitted in this order the
    last items left are short and the workers finish within a short item of each other."""
    return sorted(items, key=lambda it: -it.parameters.duration)


def _start_ray(address: str | None, workers: int | None,
               ray_options: dict[str, Any] | None) -> None:
    """``ray.init`` of the cluster at ``address``, or of a Ray of this run's own with
    ``workers`` CPUs (default: the machine's cores) and :data:`LEAN_RAY_CONFIG`."""
    import ray

    options = {"include_dashboard": False, "log_to_driver": False, "logging_level": "ERROR",
               **(ray_options or {})}
    if address:
        ray.init(address=address, **options)
        return
    # workers at this process's priority (Ray's default is nice 15: starved on a busy
    # machine; `nice -n 10 flexarm batch` runs them at 10). address "local": a Ray of this
    # run's own; without it ray.init joins any Ray running on the machine (another user's
    # cluster, another batch) and refuses num_cpus there
    options["_system_config"] = {**LEAN_RAY_CONFIG, "worker_niceness": os.nice(0),
                                 **options.get("_system_config", {})}
    ray.init(address="local", num_cpus=workers or os.cpu_count() or 1, **options)


def _plan_on_ray(grid: Grid, lib: Library, todo: list[LibraryItem], report: BatchReport,
                 write: Callable[[str], None], pending: dict[Any, LibraryItem]) -> None:
    """Warm every worker up (:func:`_warm_up`), then plan ``todo`` as Ray tasks, at most
    :data:`IN_FLIGHT_PER_CPU` per CPU in flight (``pending``, the caller's, so that it can
    cancel them), recording each result as it arrives."""
    import ray

    cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
    report.workers = min(cpus, len(todo))
    model_ref = ray.put(build_model(grid.robot))  # shipped to the workers once
    settings_ref, family_ref = ray.put(grid.settings), ray.put(grid.family)
    first = list({it.preset: it for it in longest_first(todo)}.values())  # the shortest of
    # each preset: the warm-up's simulations are the shortest
    warm = ray.remote(num_cpus=1, max_retries=0)(_warm_up)
    start = time.perf_counter()
    try:  # one per CPU at once: each takes a CPU, so each runs in a worker of its own
        ray.get([warm.remote(model_ref, settings_ref, family_ref, first)
                 for _ in range(report.workers)])
    except (ray.exceptions.RayError, OSError):
        pass  # a worker that cannot warm up fails its items, each with its reason
    report.warm_up_time = time.perf_counter() - start
    task = ray.remote(num_cpus=1, max_retries=0)(_plan_on_a_node)
    queue: Iterator[LibraryItem] = iter(longest_first(todo))

    def submit(count: int) -> None:
        for it in itertools.islice(queue, count):
            pending[task.remote(model_ref, settings_ref, family_ref, it)] = it

    progress = Progress(len(todo), write)
    submitted = time.perf_counter()
    submit(IN_FLIGHT_PER_CPU * cpus)
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                item = pending.pop(ref)
                try:
                    outcome = ray.get(ref)
                except (ray.exceptions.RayError, OSError) as exc:
                    outcome = _failed_outcome(item, exc)
                _record(report, lib, outcome, progress)
            submit(len(ready))
    finally:
        report.planning_time = time.perf_counter() - submitted


def run_batch(grid: Grid, out: str | Path, *, address: str | None = None,
              workers: int | None = None, write: Callable[[str], None] = _stderr,
              ray_options: dict[str, Any] | None = None) -> BatchReport:
    """Plan every item of ``grid`` not yet in the library at ``out``, as Ray tasks.

    address: a running Ray cluster (``ray://host:10001`` or ``host:6379``; every node needs
    this package installed); None starts a local Ray with ``workers`` CPUs (default: the
    machine's cores). If Ray is already initialised in this process (a test, a notebook), that
    Ray is used and left running. Each finished item is written at once; the columnar file is
    rewritten at the end (also after Ctrl-C: the finished items are kept), and a Ray started
    here is shut down on every way out (end, exception, Ctrl-C, SIGTERM with the caller's
    handler raising as ``flexarm``'s does)."""
    if address:
        check_address(address)
    import ray  # lazily: only a batch pays Ray's import

    start = time.perf_counter()
    lib = _open_library(out, grid, write)
    todo = [it for it in grid.items if it.key not in lib.finished]
    report = BatchReport(len(grid.items), len(grid.items) - len(todo), 0)
    if not todo:
        report.columns_file = lib.write_columns()
        report.wall_time = time.perf_counter() - start
        return report
    started = not ray.is_initialized()
    # ray.init replaces SIGTERM's handler with sys.exit from inside its calls (on 08c2785 a
    # SIGTERM exited 1 with a C++ stack and left Ray's agents running): the caller's handler
    # (flexarm's raises like Ctrl-C) is put back, so SIGTERM reaches the finally below
    sigterm = (signal.getsignal(signal.SIGTERM)
               if threading.current_thread() is threading.main_thread() else None)
    if started:
        _start_ray(address, workers, ray_options)
        if sigterm is not None:
            signal.signal(signal.SIGTERM, sigterm)
    pending: dict[Any, LibraryItem] = {}
    try:
        _plan_on_ray(grid, lib, todo, report, write, pending)
    finally:
        if not started:  # a Ray of the caller's runs on: stop this batch's tasks in it
            for ref in pending:
                ray.cancel(ref, force=True)
        report.columns_file = lib.write_columns()
        report.wall_time = time.perf_counter() - start
        if started:
            ray.shutdown()
    return report
