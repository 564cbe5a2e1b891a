"""The nodes' job queue alone (no ROS): order, preemption, cancellation, one outcome per job.

Concurrency is driven by events (the work waits for the test to let it go), never by sleeps.
"""

from __future__ import annotations

import sys
import threading

import pytest

from flexarm_ros.execution.jobs import JobCancelledError, JobQueue, Outcome

WAIT_S = 10.0  # only a deadline against a hang: no assertion depends on it


class Harness:
    """A queue whose work blocks until released, recording every outcome."""

    def __init__(self, check: bool = True) -> None:
        self.started: dict[int, threading.Event] = {}
        self.release: dict[int, threading.Event] = {}
        self.outcomes: list[tuple[int, Outcome]] = []
        self.done = threading.Condition()
        self.check = check
        self.queue = JobQueue(self.work, self.on_outcome, name="test-jobs")

    def events(self, number: int) -> tuple[threading.Event, threading.Event]:
        with self.done:
            return (self.started.setdefault(number, threading.Event()),
                    self.release.setdefault(number, threading.Event()))

    def work(self, job):
        started, release = self.events(job.number)
        started.set()
        while not release.wait(0.01):  # a solver: report progress, look at the token
            if self.check:
                job.check()
        if job.request == "fail":
            raise RuntimeError("no solution")
        return f"result of {job.request}"

    def on_outcome(self, job, outcome: Outcome) -> None:
        with self.done:
            self.outcomes.append((job.number, outcome))
            self.done.notify_all()

    def wait_outcomes(self, count: int) -> dict[int, Outcome]:
        with self.done:
            assert self.done.wait_for(lambda: len(self.outcomes) >= count, WAIT_S)
            return dict(self.outcomes)

    def wait_started(self, number: int) -> None:
        assert self.events(number)[0].wait(WAIT_S)


@pytest.fixture
def harness():
    h = Harness()
    yield h
    for ev in list(h.release.values()):
        ev.set()
    h.queue.close()


def test_a_job_runs_and_is_done(harness):
    sub = harness.queue.submit("a")
    assert sub.job.number == 1 and sub.preempts == []
    harness.wait_started(1)
    assert harness.queue.running is sub.job
    harness.events(1)[1].set()
    outcome = harness.wait_outcomes(1)[1]
    assert (outcome.status, outcome.started, outcome.result) == ("done", True, "result of a")


def test_a_failing_job_fails_and_the_worker_carries_on(harness):
    harness.queue.submit("fail")
    harness.events(1)[1].set()
    outcome = harness.wait_outcomes(1)[1]
    assert outcome.status == "failed" and str(outcome.error) == "no solution"
    harness.queue.submit("b")
    harness.events(2)[1].set()
    assert harness.wait_outcomes(2)[2].status == "done"


def test_a_new_job_preempts_the_running_and_the_queued_one(harness):
    harness.queue.submit("a")
    harness.wait_started(1)
    second = harness.queue.submit("b")  # queued behind the running 1
    assert second.preempts == [1]
    third = harness.queue.submit("c")  # 1 is already stopping: only 2 is preempted now
    assert third.preempts == [2]
    harness.events(3)[1].set()
    outcomes = harness.wait_outcomes(3)
    assert (outcomes[1].status, outcomes[1].started, outcomes[1].by) == ("preempted", True, 2)
    assert (outcomes[2].status, outcomes[2].started, outcomes[2].by) == ("preempted", False, 3)
    assert outcomes[3].status == "done"
    assert not harness.events(2)[0].is_set()  # 2 never ran


def test_cancel_stops_the_running_job_and_drops_the_queued_one(harness):
    assert harness.queue.cancel("by test") == []  # nothing to cancel
    harness.queue.submit("a")
    harness.wait_started(1)
    harness.queue.submit("b", preempting=False)  # does not preempt 1
    assert harness.queue.cancel("by test") == [1, 2]
    outcomes = harness.wait_outcomes(2)
    assert {n: (o.status, o.started, o.reason) for n, o in outcomes.items()} == {
        1: ("cancelled", True, "by test"), 2: ("cancelled", False, "by test")}
    assert harness.queue.cancel("again") == []  # each job stopped once


def test_work_that_does_not_check_runs_to_its_end_and_its_result_is_dropped():
    h = Harness(check=False)  # an integration: it cannot stop early
    try:
        h.queue.submit("a")
        h.wait_started(1)
        h.queue.submit("b")
        h.events(1)[1].set()
        h.events(2)[1].set()
        outcomes = h.wait_outcomes(2)
        assert (outcomes[1].status, outcomes[1].result) == ("preempted", None)
        assert outcomes[2].status == "done"
    finally:
        h.queue.close()


def test_non_preempting_jobs_run_in_order_and_are_not_preempted(harness):
    harness.queue.submit("a", preempting=False)
    harness.wait_started(1)
    harness.queue.submit("b", preempting=False)
    assert harness.queue.submit("c").preempts == []  # neither 1 nor 2
    order = []
    for n in (1, 2, 3):
        harness.wait_started(n)
        order.append(harness.queue.running.number)
        harness.events(n)[1].set()
    outcomes = harness.wait_outcomes(3)
    assert order == [1, 2, 3] and all(o.status == "done" for o in outcomes.values())


def test_every_job_of_a_burst_gets_exactly_one_outcome():
    h = Harness()
    h.release = {n: threading.Event() for n in range(1, 201)}
    for ev in h.release.values():
        ev.set()  # every job finishes at once unless preempted
    try:
        threads = [threading.Thread(target=lambda: [h.queue.submit(i) for i in range(50)])
                   for _ in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        outcomes = h.wait_outcomes(200)
        assert len(h.outcomes) == 200 and sorted(outcomes) == list(range(1, 201))
        assert outcomes[200].status == "done"
        assert {o.status for o in outcomes.values()} <= {"done", "preempted"}
    finally:
        h.queue.close()


def test_close_cancels_everything_and_refuses_new_jobs(harness):
    harness.queue.submit("a")
    harness.wait_started(1)
    harness.queue.submit("b", preempting=False)
    harness.queue.close("shutdown")
    outcomes = harness.wait_outcomes(2)
    assert [(o.status, o.reason) for o in outcomes.values()] == [("cancelled", "shutdown")] * 2
    assert harness.queue.closed and harness.queue.submit("c") is None
    assert harness.queue.running is None


def test_an_outcome_handler_that_raises_does_not_end_the_worker():
    errors = []
    seen = []
    both = threading.Event()

    def on_outcome(job, outcome):
        seen.append(job.number)
        if len(seen) == 2:
            both.set()
        if job.number == 1:
            raise RuntimeError("publisher gone")

    queue = JobQueue(lambda job: job.request, on_outcome,
                     on_error=lambda job, err: errors.append((job.number, str(err))))
    try:
        queue.submit("a", preempting=False)
        queue.submit("b", preempting=False)
        assert both.wait(WAIT_S)
        assert seen == [1, 2] and errors == [(1, "publisher gone")]
    finally:
        queue.close()


def test_check_raises_once_the_job_is_asked_to_stop(harness):
    harness.queue.submit("a")
    harness.wait_started(1)
    job = harness.queue.running
    job.check()  # not stopped: nothing happens
    harness.queue.cancel("now")
    with pytest.raises(JobCancelledError, match="now"):
        job.check()


def test_the_queue_imports_no_ros():
    import subprocess

    code = ("import sys, flexarm_ros.execution.jobs; "
            "sys.exit(any(m.split('.')[0] in ('rclpy', 'rcl_interfaces') for m in sys.modules))")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_announce_runs_before_the_job_starts_and_before_the_preempted_outcomes():
    events = []
    go = threading.Event()
    first = threading.Event()
    finished = threading.Event()

    def work(job):
        events.append(("started", job.number))
        first.set()
        assert go.wait(WAIT_S)

    def on_outcome(job, outcome):
        events.append((outcome.status, job.number))
        if job.number == 3:
            finished.set()

    queue = JobQueue(work, on_outcome)
    try:
        queue.submit("a", announce=lambda s: events.append(("queued", s.job.number)))
        assert first.wait(WAIT_S)
        queue.submit("b", announce=lambda s: events.append(("queued", s.job.number)))
        queue.submit("c", announce=lambda s: events.append(("queued", s.job.number)))
        go.set()
        assert finished.wait(WAIT_S)
        assert events.index(("queued", 1)) < events.index(("started", 1))
        assert events.index(("queued", 3)) < events.index(("preempted", 2))
        assert events[-1] == ("done", 3)
    finally:
        queue.close()
