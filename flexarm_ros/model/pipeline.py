"""Two GIL-free passes over ranges of steps, pipelined in two threads where a CPU is free: the
forward sensitivities (:mod:`~flexarm_ros.model.sensitivities`) compute the steps' matrices of
one range in a second thread while the recursion runs through the previous range.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable


def pass_threads() -> int:
    """How many threads a pass of :func:`pipeline` runs in: 2 where this process has two CPUs or
    more, the machine has one idle (:func:`machine_busy`) and the caller is the main thread (a
    caller that runs passes in its own thread pool, as the robust mode's ensemble does, keeps
    the CPUs busy already); else 1. On a busy machine the second thread would only take turns with the first
    (and the pass wait for it): measured, a search then takes 5-10 % longer."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        cpus = os.cpu_count() or 1
    if cpus < 2 or threading.current_thread() is not threading.main_thread():
        return 1
    return 1 if machine_busy(cpus) else 2


def machine_busy(cpus: int) -> bool:
    """Whether the machine has no CPU to spare: the threads running or ready to run now (this
    one included; Linux: /proc/loadavg's current count) or the load average of the last minute
    (this process included) reach ``cpus``. Where neither is known: not busy."""
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):  # Windows
        return False
    try:
        with open("/proc/loadavg", encoding="ascii") as f:
            runnable = int(f.read().split()[3].split("/")[0])
    except (OSError, ValueError, IndexError):  # not Linux: the load average alone
        runnable = 0
    return runnable >= cpus or load >= cpus


def pipeline(first: Callable[[tuple[int, int]], bool],
              then: Callable[[tuple[int, int]], bool], ranges: list[tuple[int, int]],
              threads: int, slots: int) -> bool:
    """first(r), then then(r), for the ranges r in order, stopping at the first False; with 2
    threads first runs in a thread of its own (started here, joined before returning: no
    thread outlives a pass) up to ``slots`` ranges ahead (the workspace holds that many),
    while this thread runs ``then`` behind it (both are calls of GIL-free kernels). True if
    every call returned True."""
    if threads < 2 or len(ranges) < 2:
        return all(first(r) and then(r) for r in ranges)
    done = [threading.Event() for _ in ranges]
    freed = [threading.Event() for _ in ranges]
    results = [False] * len(ranges)
    stop = threading.Event()

    def ahead() -> None:
        try:
            for i, r in enumerate(ranges):
                if i >= slots:
                    freed[i - slots].wait()
                if stop.is_set() or not first(r):
                    break
                results[i] = True
                done[i].set()
        finally:
            for e in done:  # what is left (a failure or stop) wakes the other thread
                e.set()

    worker = threading.Thread(target=ahead, name="sensitivities", daemon=True)
    try:
        worker.start()
    except RuntimeError:  # no thread to be had (a process at its limit): one after the other
        return all(first(r) and then(r) for r in ranges)
    ok = True
    try:
        for i, r in enumerate(ranges):
            done[i].wait()
            if not (results[i] and then(r)):
                ok = False
                break
            freed[i].set()
    finally:
        stop.set()
        for e in freed:
            e.set()
        worker.join()
    return ok
