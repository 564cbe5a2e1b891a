"""Cancel reaches every long computation, and a cancelled plan is never published (issue 24).

* the integration under a cancel hook runs in chunks of steps with the check between them,
  bit-identical to the one compiled call (every array of the run equal, not close);
* a plan (least squares, exact sensitivities, rest-to-rest: static pre-compensation) calls the
  hook from the integration, the sensitivity pass and the static compensation: a stack frame
  records which function checked;
* a job cancelled while its simulation runs stops at the next chunk (a counter of chunks stops
  growing; the run had many more to go), its outcome is ``cancelled``, and the worker runs the
  next job to ``done``;
* a job decided ``done`` is no longer running: a cancel while its outcome is published claims
  nothing (before, it answered "cancelled plan(s) [N]" and plan N was then published done);
* the planner node, cancelled while a plan's simulation runs: outcome ``cancelled``, nothing on
  the trajectory topic, and the next goal is planned and published.

Concurrency is asserted with events and counters, never with wall-clock ratios.
"""

from __future__ import annotations

import json
import sys
import threading
from collections import Counter

import numpy as np
import pytest
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from flexarm_ros.cancel import cancellable
from flexarm_ros.description.motion import load_motion
from flexarm_ros.description.paths import default_motion_file
from flexarm_ros.description.spec import paper_config
from flexarm_ros.execution.jobs import JobCancelledError, JobQueue
from flexarm_ros.model import build_model, newmark
from flexarm_ros.model.simulate import simulate

pytest.register_assert_rewrite("ros_helpers")
from ros_helpers import Inbox, executor_for, overrides, spin_for, spin_until

pytest_plugins = ["ros_helpers"]  # the ros_context fixture

N = 3
LATCHED = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture(scope="module")
def model():
    return build_model(paper_config().with_flexible(n=N))


@pytest.fixture(scope="module")
def motion(model):
    return load_motion(default_motion_file(None), drives=model.drive_names)


class PausedChunks:
    """Wraps the integrator's chunk (``newmark._advance``): counts the chunks, and the first one
    of a run waits (``started`` set) until ``go`` is set: the simulation is caught running."""

    def __init__(self, monkeypatch) -> None:
        self.real = newmark._advance
        self.count = 0
        self.started, self.go = threading.Event(), threading.Event()
        monkeypatch.setattr(newmark, "_advance", self)

    def __call__(self, *args):
        self.count += 1
        self.last_end = args[6]  # k1: the last row of the chunk
        if not self.started.is_set():
            self.started.set()
            assert self.go.wait(20), "the test never let the chunk go"
        return self.real(*args)


@pytest.mark.parametrize("chunk_s", [newmark.CHUNK_S, 0.0])
def test_the_chunked_integration_is_bit_identical_to_one_call(model, motion, monkeypatch,
                                                              chunk_s):
    """Chunks sized by their wall time (the default) and chunks of one step each (``CHUNK_S``
    0): every array equal to the one compiled call's."""
    monkeypatch.setattr(newmark, "CHUNK_S", chunk_s)
    plain = simulate(model, motion)
    checks = []
    with cancellable(lambda: checks.append(1)):
        chunked = simulate(model, motion)
    steps = len(plain.t) - 1
    assert len(checks) == steps if chunk_s == 0.0 else len(checks) >= 2
    for name in ("phi", "phi_d", "phi_dd", "moments", "iterations", "P", "P_rigid",
                 "tip_deflection"):
        assert np.array_equal(getattr(plain, name), getattr(chunked, name)), name


def test_a_plan_checks_in_the_integration_the_sensitivities_and_the_static_compensation(model):
    from flexarm_ros.planner import PRESETS, plan
    from flexarm_ros.planner.settings import settings_with_overrides

    settings = settings_with_overrides("full", {"knots": 4, "max_evaluations": 10})
    assert (settings.method, settings.jacobian, settings.boundary) == (
        "least-squares", "sensitivities", "rest") and PRESETS["full"].boundary == "rest"
    callers: Counter[str] = Counter()

    def check() -> None:  # who called check_cancel (the frame above it)
        callers[sys._getframe(2).f_code.co_name] += 1

    quarter = load_motion(default_motion_file(None), drives=model.drive_names)
    with cancellable(check):
        plan(model, quarter, settings)
    assert {"integrate_in_chunks", "sensitivities", "residual"} <= set(callers), callers


def test_a_job_cancelled_while_it_integrates_stops_at_the_next_chunk(model, monkeypatch):
    long = load_motion(default_motion_file(None), drives=model.drive_names)
    outcomes = {}
    ended = {1: threading.Event(), 2: threading.Event()}

    def on_outcome(job, outcome):
        outcomes[job.number] = outcome
        ended[job.number].set()

    paused = PausedChunks(monkeypatch)
    queue = JobQueue(lambda job: simulate(model, long, t_end=job.request), on_outcome)
    try:
        queue.submit(60.0)  # 60 s at 5 ms: 12 000 steps
        assert paused.started.wait(60), "the integration did not start"
        assert queue.cancel("test") == [1]
        paused.go.set()
        assert ended[1].wait(60)
        assert paused.count == 1 and paused.last_end < 12_000  # one chunk of the run, no more
        queue.submit(1.0)
        assert ended[2].wait(60)
    finally:
        queue.close()
    assert (outcomes[1].status, outcomes[1].started) == ("cancelled", True)
    assert outcomes[2].status == "done" and paused.last_end == 200  # the worker was free


def test_a_cancel_while_a_done_outcome_is_published_claims_nothing():
    publishing, release = threading.Event(), threading.Event()
    outcomes = []

    def on_outcome(job, outcome):
        outcomes.append(outcome.status)
        publishing.set()
        release.wait(10)

    queue = JobQueue(lambda job: "result", on_outcome)
    try:
        queue.submit("a")
        assert publishing.wait(10)
        assert queue.cancel("test") == []  # nothing running: plan 1 is done, being published
        assert queue.submit("b").preempts == []
        release.set()
    finally:
        queue.close()
    assert outcomes[0] == "done"


def test_job_check_is_the_hook_inside_the_work():
    seen = []

    def work(job):
        from flexarm_ros.cancel import check_cancel

        job.stop.set()  # as a cancel does
        try:
            check_cancel()
        except JobCancelledError:
            seen.append("raised")
            raise

    done = threading.Event()
    queue = JobQueue(work, lambda job, outcome: (seen.append(outcome.status), done.set()))
    try:
        queue.submit("a")
        assert done.wait(10)
    finally:
        queue.close()
    assert seen == ["raised", "cancelled"]


def test_the_planner_cancelled_while_a_simulation_runs_publishes_nothing(ros_context, tmp_path,
                                                                         monkeypatch):
    from flexarm_ros.nodes.planner_node import PlannerNode

    planner = PlannerNode(context=ros_context, parameter_overrides=overrides(
        n=N, preset="paper", max_evaluations=20, plan_on_start=False, bag_dir=""))
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, probe)
    plans = Inbox(probe, String, "/planner/plan_summary", LATCHED)
    trajectories = Inbox(probe, JointTrajectory, "/flexarm/trajectory", LATCHED)
    replan = probe.create_client(Trigger, "/planner/replan")
    cancel = probe.create_client(Trigger, "/planner/cancel")

    def call(client) -> Trigger.Response:
        future = client.call_async(Trigger.Request())
        spin_until(executor, future.done, 10, f"the answer of {client.srv_name}")
        return future.result()

    paused = PausedChunks(monkeypatch)
    try:
        spin_until(executor, lambda: replan.service_is_ready() and cancel.service_is_ready(),
                   10, "the services")
        assert call(replan).success
        spin_until(executor, paused.started.is_set, 60, "plan 1 simulating")
        answer = call(cancel)
        assert answer.success and "[1]" in answer.message
        at_cancel = paused.count
        paused.go.set()
        spin_until(executor, lambda: len(plans) >= 1, 30, "plan 1's outcome")
        assert (json.loads(plans.last.data)["plan"], json.loads(plans.last.data)["status"]) == (
            1, "cancelled")
        assert paused.count == at_cancel  # no chunk after the cancel
        spin_for(executor, 0.5)
        assert len(trajectories) == 0 and len(plans) == 1  # nothing published, ever
        assert call(replan).success  # the worker is free: plan 2 runs to its end
        spin_until(executor, lambda: len(plans) >= 2, 60, "plan 2's outcome")
        assert json.loads(plans.last.data)["status"] == "done"
        spin_until(executor, lambda: len(trajectories) == 1, 10, "plan 2's trajectory")
    finally:
        planner.destroy_node()
        probe.destroy_node()
