"""CPU seconds of process trees, read from Linux's ``/proc`` (the benchmarks' load-proof figure:
a process's CPU time does not grow when other sessions share the cores, its wall time does).

:class:`TreeSampler` polls the tree under a root process (a ``flexarm batch`` command: its own
Ray's GCS, raylet, agents and workers are its descendants) and keeps each process's last CPU
time, so processes that exit before the end are counted up to their last sample (at most one
``period`` lost each). :func:`snapshot` and :func:`by_kind` split a tree's CPU by the kind of
process (driver, Ray worker, raylet, GCS, agents, monitors).
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100

KINDS = (("ray::DashboardAgent", "agents"), ("ray::RuntimeEnvAgent", "agents"),
         ("dashboard/agent.py", "agents"), ("runtime_env/agent", "agents"), ("ray::", "worker"),
         ("default_worker.py", "worker"), ("log_monitor.py", "monitors"),
         ("monitor.py", "monitors"), ("dashboard.py", "monitors"))
"""The marks in the command line of each kind of Ray process (the first match wins; the
raylet's and the GCS's own executables are told first, by name): a worker retitles itself
``ray::IDLE`` or ``ray::<task>``; ``monitors``: the log monitor, the autoscaler's monitor and
the dashboard's API server of a head node."""


def snapshot() -> dict[int, tuple[int, float, str]]:
    """Every process now: pid -> (parent pid, CPU seconds user + system, command line)."""
    procs = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:  # exited meanwhile
            continue
        rest = stat[stat.rfind(")") + 2:].split()
        procs[int(entry.name)] = (int(rest[1]), (int(rest[11]) + int(rest[12])) / TICK, cmd)
    return procs


def descendants(roots: list[int], procs: dict[int, tuple[int, float, str]]) -> list[int]:
    """``roots`` (those alive) and every process below them."""
    children: dict[int, list[int]] = {}
    for pid, (ppid, _, _) in procs.items():
        children.setdefault(ppid, []).append(pid)
    out, stack = [], list(roots)
    while stack:
        pid = stack.pop()
        if pid in procs:
            out.append(pid)
        stack += children.get(pid, [])
    return out


def kind(cmd: str) -> str:
    exe = Path(cmd.split(" ", 1)[0]).name
    if exe in ("raylet", "gcs_server"):
        return "gcs" if exe == "gcs_server" else "raylet"
    return next((name for mark, name in KINDS if mark in cmd), "other")


def by_kind(cpu: dict[int, tuple[str, float]]) -> dict[str, float]:
    """Sum of pid -> (kind, CPU seconds) by kind."""
    out: dict[str, float] = {}
    for name, seconds in cpu.values():
        out[name] = out.get(name, 0.0) + seconds
    return out


def tree_cpu(roots: list[int], driver: int | None = None) -> dict[int, tuple[str, float]]:
    """pid -> (kind, CPU seconds) of the trees under ``roots`` now; ``driver`` is kind driver."""
    procs = snapshot()
    return {pid: ("driver" if pid == driver else kind(procs[pid][2]), procs[pid][1])
            for pid in descendants(roots, procs)}


class TreeSampler:
    """The CPU of the trees under ``root`` (itself of kind ``driver``) and ``others`` (a
    cluster's ``ray start`` processes, whose workers end with the job: sampled while they run),
    every ``period`` seconds on a thread until :meth:`stop`; :attr:`cpu` keeps each pid's last
    value, less what it had at the start (a cluster's processes started before)."""

    def __init__(self, root: int, others: list[int] = (), period: float = 0.1) -> None:
        self.root, self.roots, self.period = root, [root, *others], period
        self.before = tree_cpu(list(others))
        self.cpu: dict[int, tuple[str, float]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            for pid, (name, seconds) in tree_cpu(self.roots, driver=self.root).items():
                known = self.cpu.get(pid)  # an exiting process has no command line left
                seconds -= self.before.get(pid, (name, 0.0))[1]
                self.cpu[pid] = (known[0] if known and name == "other" else name, seconds)
            self._stop.wait(self.period)

    def stop(self) -> dict[str, float]:
        """CPU seconds by kind; ``worker processes``: the Ray workers that took over 0.3 s."""
        self._stop.set()
        self._thread.join()
        busy = sum(1 for name, seconds in self.cpu.values() if name == "worker" and seconds > 0.3)
        return {**by_kind(self.cpu), "worker processes": busy}
