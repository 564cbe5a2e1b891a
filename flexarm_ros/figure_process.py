"""Figures drawn in forked processes, so that matplotlib's import and rendering overlap the work.

matplotlib costs ``flexarm plan`` about 0.4 s to import and 0.4 s to draw its four figures, a
third of the command on this two-core machine (docs/BENCHMARKS.md, start-up). A process forked
when the command starts imports it on the core the single-threaded search leaves free, then forks
a sibling that has it imported already; each makes the blank figures of its half (axes, grids,
ticks: a fifth of a figure's time) while it waits, and when the result is there draws into them.
Where ``fork`` is unavailable, or a process died or failed, its figures are drawn in this
process instead, after one line on stderr saying why: a figure is never lost.

The processes ignore SIGINT (a Ctrl-C is the command's to handle; it then closes their pipes),
leave when their pipe closes, and never run the command's exit handlers or flush its buffers
(they end with ``os._exit``).
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable
from multiprocessing import Pipe
from multiprocessing.connection import Connection
from pathlib import Path
from types import SimpleNamespace
from typing import Any

__all__ = ["FigureProcess", "close_figure_processes", "draw_plan_figures", "plan_figure_data",
           "start_figure_processes"]


def _fork(child: Callable[[], None]) -> int:
    """Fork; the child runs ``child()`` and ends with ``os._exit`` (0, or 1 after an exception),
    the parent gets its pid. OSError if no process can be forked."""
    pid = os.fork()
    if pid == 0:
        code = 0
        try:
            child()
        except BaseException:
            code = 1
        finally:
            os._exit(code)
    return pid


def _serve_one(conn: Connection, plots: Any, failure: str, part: tuple[int, int]) -> None:
    """Make the blank figures of ``part`` (the one this process is given), then draw the one job
    that comes over ``conn`` into them and answer (``plots``: :mod:`flexarm_ros.plots`, None if
    it failed to import, ``failure`` saying why)."""
    blanks = None
    if plots is not None:
        try:
            blanks = plots.blank_plan_figures(part)
        except Exception:  # the job makes its figures itself (and says so if that fails too)
            blanks = None
    try:
        result, out_dir, part = conn.recv()
    except (EOFError, OSError):
        return  # the command ended without figures
    try:
        if plots is None:
            conn.send(("error", failure))
        else:
            files = plots.plot_plan(result, out_dir, part=part, blanks=blanks)
            conn.send(("ok", [str(p) for p in files]))
    except Exception as exc:
        try:
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
        except OSError:
            pass


def _figure_worker(conns: list[Connection]) -> None:
    """The first forked process: import matplotlib and draw a first figure (fonts, text
    layout: the first figure of a process costs ~0.1 s more), fork one sibling per further pipe
    (they inherit all that), serve the first pipe, wait for the siblings. Pipe k is given part
    (k, len(conns)) of the figures (:func:`draw_plan_figures`): each process makes its blank
    figures ahead."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    count = len(conns)
    try:
        from flexarm_ros import plots

        plots.warm_up()
        failure = ""
    except Exception as exc:  # reported when the job comes: the command draws it itself
        plots, failure = None, f"{type(exc).__name__}: {exc}"
    siblings = []
    for k, conn in enumerate(conns[1:], start=1):

        def sibling(k: int = k, conn: Connection = conn) -> None:
            for other in conns[:k] + conns[k + 1:]:
                other.close()
            _serve_one(conn, plots, failure, (k, count))

        try:
            siblings.append(_fork(sibling))
        except OSError:
            continue  # that pipe gets EOF below: the command draws its part itself
    for conn in conns[1:]:
        conn.close()
    _serve_one(conns[0], plots, failure, (0, count))
    for pid in siblings:
        os.waitpid(pid, 0)


def plan_figure_data(result: Any) -> SimpleNamespace:
    """What :func:`flexarm_ros.plots.plot_plan` reads of a ``PlanResult``, as plain arrays in
    namespaces: unpickled in a figure process it imports nothing of the planner (whose import
    brings numba: 0.3 s of CPU per process, for nothing)."""

    def pick(obj: Any, *names: str) -> SimpleNamespace:
        return SimpleNamespace(**{n: getattr(obj, n) for n in names})

    return SimpleNamespace(
        nominal=pick(result.nominal, "t", "P", "P_rigid", "theta_d", "tip_deflection"),
        executed=pick(result.executed, "t", "P", "theta_d", "tip_deflection"),
        compensated=pick(result.compensated, "t", "theta", "theta_d"),
        trajectory=pick(result.trajectory, "t", "positions", "joint_names", "duration"),
        nominal_trajectory=pick(result.nominal_trajectory, "t", "positions"),
        settings=pick(result.settings, "boundary"),
        decisive_values=dict(result.decisive_values), knot_times=result.knot_times)


class FigureProcess:
    """The command's end of one figure process: it draws a part of a plan's figures."""

    def __init__(self, conn: Connection, pid: int | None) -> None:
        self._conn, self._pid = conn, pid  # pid: the forked child this process must reap

    def submit(self, result: Any, out_dir: str | Path, part: tuple[int, int]) -> None:
        """Draw ``part`` (index, count) of :func:`flexarm_ros.plots.plot_plan`'s figures."""
        self._conn.send((result, str(out_dir), part))

    def wait(self, timeout: float = 600.0) -> list[Path]:
        """The files drawn; RuntimeError naming the cause if the process failed or died."""
        try:
            if not self._conn.poll(timeout):
                raise RuntimeError(f"no answer in {timeout:g} s")
            status, value = self._conn.recv()
        except (EOFError, OSError) as exc:
            raise RuntimeError(f"the process ended without an answer ({type(exc).__name__})"
                               ) from None
        if status != "ok":
            raise RuntimeError(value)
        return [Path(p) for p in value]

    def close(self) -> None:
        """Close the pipe: the process leaves when it sees that (or when its job is done)."""
        self._conn.close()

    def reap(self) -> None:
        """Wait for the forked child to exit (after every pipe is closed: it waits for its
        siblings, and they for their pipes)."""
        if self._pid is not None:
            pid, self._pid = self._pid, None
            try:
                os.waitpid(pid, 0)
            except ChildProcessError:
                pass


def close_figure_processes(processes: list[FigureProcess]) -> None:
    """Close every pipe, then reap: what a command does at its end, whatever happened."""
    for proc in processes:
        proc.close()
    for proc in processes:
        proc.reap()


def _single_threaded() -> bool:
    """Whether this process runs one thread, native threads included (Linux: /proc)."""
    import threading

    try:
        return len(os.listdir("/proc/self/task")) == 1
    except OSError:
        return threading.active_count() == 1


def start_figure_processes(count: int = 2) -> list[FigureProcess]:
    """``count`` figure processes, forked now (before the slow work, so that they import
    matplotlib meanwhile); none where ``fork`` is unavailable or fails (then the figures are
    drawn in this process, :func:`draw_plan_figures`), and none from a process with other
    threads: a forked child gets only the calling thread, and a lock another thread held at the
    fork stays locked in it forever (the ``flexarm`` command is single-threaded there; a
    caller of :func:`flexarm_ros.cli.main` that runs ROS or thread pools draws in-process)."""
    if not hasattr(os, "fork") or count < 1 or not _single_threaded():
        return []
    pipes = [Pipe() for _ in range(count)]
    sys.stdout.flush()
    sys.stderr.flush()
    def worker() -> None:
        for ours, _ in pipes:
            ours.close()
        _figure_worker([theirs for _, theirs in pipes])

    try:
        pid = _fork(worker)
    except OSError as exc:  # no processes or memory left
        print(f"figures: drawn in this process (fork: {exc})", file=sys.stderr)
        for a, b in pipes:
            a.close()
            b.close()
        return []
    for _, theirs in pipes:
        theirs.close()
    return [FigureProcess(ours, pid if i == 0 else None) for i, (ours, _) in enumerate(pipes)]


def draw_plan_figures(result: Any, out_dir: str | Path, processes: list[FigureProcess],
                      while_drawing: Any = None) -> tuple[list[Path], Any]:
    """:func:`flexarm_ros.plots.plot_plan` split over ``processes`` (all in this process if
    there are none); ``while_drawing()`` runs here meanwhile, its value is returned with the
    files (in plot_plan's order)."""
    count = len(processes)
    failed: dict[int, str] = {}
    data = plan_figure_data(result) if processes else None
    for i, proc in enumerate(processes):
        try:
            proc.submit(data, out_dir, (i, count))
        except OSError as exc:  # the process is gone already
            failed[i] = f"{type(exc).__name__}: {exc}"
    done = while_drawing() if while_drawing is not None else None
    if not processes:
        from flexarm_ros.plots import plot_plan

        return plot_plan(result, out_dir), done
    parts: list[list[Path]] = []
    for i, proc in enumerate(processes):
        try:
            if i in failed:
                raise RuntimeError(failed[i])
            parts.append(proc.wait())
        except RuntimeError as exc:
            print(f"figures: part {i + 1} of {count} drawn in this process: the figure process "
                  f"failed ({exc})", file=sys.stderr)
            from flexarm_ros.plots import plot_plan

            parts.append(plot_plan(result, out_dir, part=(i, count)))
    close_figure_processes(processes)
    # part i holds figures i, i + count, ...: interleave them back into plot_plan's order
    return [part[k] for k in range(max(map(len, parts))) for part in parts if k < len(part)], done
