"""One worker thread that runs requests one at a time, newest first: the nodes' job queue (no ROS).

Both nodes do slow work off their executor (the planner's plans, 1-5 s; the simulator's
integrations) and follow ``joint_trajectory_controller``'s goal rule: a new request replaces the
one that runs and the one that waits. :class:`JobQueue` is that rule, once:

* :meth:`JobQueue.submit` numbers a request (1, 2, ...) and queues it. A *preempting* job (the
  default) preempts every preempting job still queued (their outcome: ``preempted``, not
  ``started``) and asks the running one to stop. A job submitted with ``preempting=False`` (the
  simulator's scoring of a run against a late reference) neither preempts nor is preempted.
* The worker runs the jobs in the order they were submitted: ``work(job)``. Work that can stop
  early checks :meth:`Job.check` (or :attr:`Job.stop`), which raises :class:`JobCancelledError` once
  the job was asked to stop; work that cannot (one integration) runs to its end and its result
  is dropped.
* :meth:`JobQueue.cancel` stops the running job and drops the queued ones; :meth:`JobQueue.close`
  does the same, refuses later submissions and ends the worker.
* Every submitted job gets exactly one :class:`Outcome`, through the ``on_outcome`` callback:
  ``done`` (with the result), ``failed`` (the exception ``work`` raised), ``preempted`` (with
  the number of the job that preempted it) or ``cancelled`` (with the reason given to
  :meth:`~JobQueue.cancel` or :meth:`~JobQueue.close`). A job asked to stop after its work
  returned is ``preempted``/``cancelled`` too, never ``done``: its result was not wanted any more;
  once a job is decided ``done`` (under the queue's lock) it is no longer running, so a cancel
  or a new job that comes while its outcome is published does not claim to stop it. The work
  runs with the job's check as the cancel hook of :mod:`flexarm_ros.cancel`: the integration,
  the sensitivities and the static compensation stop within one chunk.
  Outcomes of jobs that never started are given by the thread that dropped them (the submitter,
  the canceller), outside the queue's lock; the others by the worker. An exception raised by
  ``on_outcome`` is handed to ``on_error`` and the worker carries on.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Generic, Literal, TypeVar

from flexarm_ros.cancel import cancellable

R = TypeVar("R")

Status = Literal["done", "failed", "preempted", "cancelled"]


class JobCancelledError(Exception):
    """Raised by :meth:`Job.check` inside the work of a job that was asked to stop."""


@dataclass
class Job(Generic[R]):
    """A numbered request. ``stop`` is set (and ``stopped_by`` says why) once it should stop."""

    number: int
    request: R
    preempting: bool = True
    stop: threading.Event = field(default_factory=threading.Event)
    stopped_by: tuple[Status, int | None, str] | None = None  # (status, preempting job, reason)
    started: bool = False

    def check(self) -> None:
        """Raise :class:`JobCancelledError` if the job was asked to stop (call it from the work)."""
        if self.stop.is_set():
            raise JobCancelledError(self.stopped_by[2] if self.stopped_by else "stopped")


@dataclass(frozen=True)
class Outcome:
    """How a job ended. ``by``: the job that preempted it; ``reason``: the text given to
    cancel/close; ``started``: whether its work had begun."""

    status: Status
    started: bool
    result: Any = None
    error: BaseException | None = None
    by: int | None = None
    reason: str = ""


@dataclass(frozen=True)
class Submitted:
    """The answer to :meth:`JobQueue.submit`: the new job and the jobs it preempts (running
    first, then queued)."""

    job: Job
    preempts: list[int]


def _print_error(job: Job, err: BaseException) -> None:
    """The default ``on_error``: the traceback on stderr, as an uncaught thread exception."""
    import traceback

    traceback.print_exception(err)


class JobQueue(Generic[R]):
    """See the module docstring. ``work(job)`` returns the result; ``on_outcome(job, outcome)``
    is called once per job; ``name`` names the worker thread."""

    def __init__(self, work: Callable[[Job[R]], Any],
                 on_outcome: Callable[[Job[R], Outcome], None], *, name: str = "jobs",
                 on_error: Callable[[Job[R], BaseException], None] = _print_error) -> None:
        self._work = work
        self._on_outcome = on_outcome
        self._on_error = on_error
        self._cond = threading.Condition()
        self._queued: deque[Job[R]] = deque()
        self._running: Job[R] | None = None
        self._count = 0
        self._closed = False
        self._worker = threading.Thread(target=self._loop, daemon=True, name=name)
        self._worker.start()

    # -- what the nodes call ---------------------------------------------------------------
    def submit(self, request: R, *, preempting: bool = True,
               announce: Callable[[Submitted], None] | None = None) -> Submitted | None:
        """Queue ``request``; a preempting one preempts the queued and the running preempting
        jobs (see the module docstring). None once the queue is closed (nothing queued).
        ``announce(submitted)`` runs before the job can start and before the outcomes of the
        jobs it preempts (with the queue's lock held: keep it short, e.g. a log line)."""
        with self._cond:
            if self._closed:
                return None
            self._count += 1
            job = Job(self._count, request, preempting)
            dropped: list[Job[R]] = []
            running = None
            if preempting:
                dropped = [j for j in self._queued if j.preempting]
                self._queued = deque(j for j in self._queued if not j.preempting)
                running = self._running
                if running is not None and (not running.preempting or running.stop.is_set()):
                    running = None
                if running is not None:
                    self._ask_to_stop(running, ("preempted", job.number, ""))
            submitted = Submitted(job, [j.number for j in ([running] if running else []) + dropped])
            if announce is not None:
                announce(submitted)
            self._queued.append(job)
            self._cond.notify_all()
        for old in dropped:
            self._report(old, Outcome("preempted", False, by=job.number))
        return submitted

    def cancel(self, reason: str = "cancelled") -> list[int]:
        """Stop the running job and drop the queued ones (``cancelled`` with ``reason``).
        Returns their numbers (running first); jobs already asked to stop are not counted."""
        with self._cond:
            dropped, self._queued = list(self._queued), deque()
            running = self._running
            if running is not None and running.stop.is_set():
                running = None
            if running is not None:
                self._ask_to_stop(running, ("cancelled", None, reason))
        for old in dropped:
            self._report(old, Outcome("cancelled", False, reason=reason))
        return [j.number for j in ([running] if running else []) + dropped]

    def close(self, reason: str = "shutdown", timeout: float = 10.0) -> None:
        """Refuse new jobs, cancel the others with ``reason``, and wait up to ``timeout`` s for
        the worker (work that never checks its job may outlast it; its outcome comes later)."""
        with self._cond:
            self._closed = True
        self.cancel(reason)
        with self._cond:
            self._cond.notify_all()
        if threading.current_thread() is not self._worker:
            self._worker.join(timeout=timeout)

    @property
    def closed(self) -> bool:
        """True once :meth:`close` was called (late outcomes then need no publishing)."""
        return self._closed

    @property
    def running(self) -> Job[R] | None:
        """The job whose work runs now, or None."""
        return self._running

    @property
    def queued(self) -> list[Job[R]]:
        """The jobs waiting for the worker, oldest first."""
        with self._cond:
            return list(self._queued)

    @property
    def submitted(self) -> int:
        """How many jobs were accepted so far (the number of the latest)."""
        return self._count

    # -- the worker ------------------------------------------------------------------------
    @staticmethod
    def _ask_to_stop(job: Job[R], why: tuple[Status, int | None, str]) -> None:
        """Record why ``job`` must stop and set its token (call with the lock held)."""
        job.stopped_by = why
        job.stop.set()

    def _loop(self) -> None:
        """Run queued jobs one at a time until the queue closes."""
        while True:
            with self._cond:
                while not self._queued and not self._closed:
                    self._cond.wait()
                if not self._queued:
                    return
                job = self._queued.popleft()
                job.started = True
                self._running = job
            try:
                self._report(job, self._run(job))
            finally:
                with self._cond:
                    self._running = None

    def _run(self, job: Job[R]) -> Outcome:
        """The work of one job, and so its outcome."""
        try:
            with cancellable(job.check):  # the core's long loops check it (flexarm_ros.cancel)
                result = self._work(job)
        except JobCancelledError:
            return self._stopped(job)
        except Exception as err:  # a failed job must not end the worker
            return Outcome("failed", True, error=err)
        with self._cond:  # decided with cancel() and submit() excluded: either they stop it
            if job.stop.is_set():  # asked to stop after its last check: result not wanted
                return self._stopped(job)
            self._running = None  # done: a cancel from now on has nothing to stop
        return Outcome("done", True, result=result)

    @staticmethod
    def _stopped(job: Job[R]) -> Outcome:
        """The outcome of a started job that was asked to stop."""
        status, by, reason = job.stopped_by or ("cancelled", None, "stopped")
        return Outcome(status, True, by=by, reason=reason)

    def _report(self, job: Job[R], outcome: Outcome) -> None:
        """Hand ``outcome`` to ``on_outcome``; its errors go to ``on_error``."""
        try:
            self._on_outcome(job, outcome)
        except Exception as err:
            self._on_error(job, err)
