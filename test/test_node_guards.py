"""No callback of a running node can kill it (issue 24): bad input is one refusal naming the field.

* ``learned_model`` set at run time, through the parameter service, to each bad model file of
  :func:`test_hostile_files.bad_files` (empty, truncated, meta a list or without settings, wrong
  shapes, NaN coefficients, negative exponents, a FIFO, a zip bomb, ...): refused at set time in
  one line that names ``learned_model``, the file and the field; the node keeps its previous
  model (a ``~/replan`` plans with it) and spins on.
* a handler whose core raises what it never should (an ``OverflowError``, a ``TypeError``, a
  ``RecursionError``: the kinds that killed the planner) answers with one line naming the
  topic, service or parameter, and the node still plans / simulates afterwards.

The truth: the refusal texts are the bad files' known defects (the word each must name), the
node's liveness is a later good request answered.
"""

from __future__ import annotations

import json

import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from flexarm_ros.description.spec import paper_config
from flexarm_ros.nodes.planner_node import PlannerNode

pytest.register_assert_rewrite("ros_helpers")
from ros_helpers import Inbox, executor_for, overrides, spin_until
from test_hostile_files import N, bad_files

pytest_plugins = ["ros_helpers"]  # the ros_context fixture

SUMMARIES = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
GOAL = json.dumps({"description": "short turn", "duration": 2.0,
                   "drives": {"theta1": {"law": "cycloidal", "start": 0.0, "end": 20.0},
                              "theta2": 45.0, "theta4y": 135.0}})


@pytest.fixture(scope="module")
def model_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("node_models")
    return d / "good.npz", bad_files(d, paper_config().with_flexible(n=N))


def _set(executor, client: AsyncParameterClient, name: str, value) -> tuple[bool, str]:
    future = client.set_parameters([Parameter(name, value=value)])
    spin_until(executor, future.done, 10, f"the answer to setting {name}")
    (result,) = future.result().results
    return result.successful, result.reason


def _call(executor, client) -> Trigger.Response:
    future = client.call_async(Trigger.Request())
    spin_until(executor, future.done, 10, f"the answer of {client.srv_name}")
    return future.result()


def test_a_bad_learned_model_set_at_run_time_is_refused_and_the_node_keeps_its_model(
        ros_context, model_files):
    good, files = model_files
    planner = PlannerNode(context=ros_context, parameter_overrides=overrides(
        n=N, preset="paper", method="learned", learned_model=str(good), duration=3.5,
        plan_on_start=False, bag_dir=""))
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, probe)
    params = AsyncParameterClient(probe, "planner")
    replan = probe.create_client(Trigger, "/planner/replan")
    plans = Inbox(probe, String, "/planner/plan_summary", SUMMARIES)
    try:
        spin_until(executor, lambda: params.services_are_ready() and replan.service_is_ready(),
                   10, "the parameter and replan services")
        assert len(files) >= 22
        for name, (path, word) in files.items():
            ok, reason = _set(executor, params, "learned_model", str(path))
            assert not ok, name
            assert reason.startswith(f"learned_model {path}") and word in reason, (name, reason)
            assert "\n" not in reason and len(reason) < 600, name
        assert planner.get_parameter("learned_model").value == str(good)
        assert _call(executor, replan).success  # the model read at start answers
        spin_until(executor, lambda: len(plans) >= 1, 20, "the learned plan")
        summary = json.loads(plans.last.data)
        assert (summary["status"], summary["preset"]) == ("done", "paper"), summary
        # the same file set again is read again (a retrained file in place), and accepted
        assert _set(executor, params, "learned_model", str(good)) == (True, "")
    finally:
        planner.destroy_node()
        probe.destroy_node()


def _raise(kind: type[BaseException]):
    def fail(*_args, **_kwargs):
        raise kind("unexpected")
    return fail


def test_planner_handlers_turn_any_exception_into_one_refusal(ros_context, monkeypatch):
    import flexarm_ros.nodes.planner_node as planner_module

    planner = PlannerNode(context=ros_context, parameter_overrides=overrides(
        n=3, preset="paper", max_evaluations=20, plan_on_start=False, bag_dir=""))
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, probe)
    rejections = Inbox(probe, String, "/planner/rejections")
    plans = Inbox(probe, String, "/planner/plan_summary", SUMMARIES)
    pubs = {t: probe.create_publisher(String, f"/planner/{t}", QoSProfile(depth=10))
            for t in ("goal", "task")}
    rigid = probe.create_publisher(JointTrajectory, "/planner/rigid_trajectory", QoSProfile(depth=10))
    replan = probe.create_client(Trigger, "/planner/replan")
    params = AsyncParameterClient(probe, "planner")
    try:
        spin_until(executor, lambda: all(p.get_subscription_count() == 1 for p in pubs.values())
                   and rigid.get_subscription_count() == 1 and replan.service_is_ready()
                   and params.services_are_ready()
                   and rejections.subscription.get_publisher_count() == 1, 10, "matching")
        with monkeypatch.context() as m:
            m.setattr(planner_module, "motion_from_text", _raise(OverflowError))
            m.setattr(planner_module, "parse_task", _raise(TypeError))
            m.setattr(planner_module, "msg_to_trajectory", _raise(RecursionError))
            m.setattr(planner_module, "motion_from", _raise(ZeroDivisionError))
            for k, (send, field, kind) in enumerate([
                    (lambda: pubs["goal"].publish(String(data=GOAL)), "goal", "OverflowError"),
                    (lambda: pubs["task"].publish(String(data="motions: []")), "task", "TypeError"),
                    (lambda: rigid.publish(JointTrajectory(points=[JointTrajectoryPoint()])),
                     "rigid_trajectory", "RecursionError")]):
                send()
                spin_until(executor, lambda k=k: len(rejections) > k, 10, f"the refusal of {field}")
                refusal = json.loads(rejections.messages[k].data)
                assert refusal["source"] == field
                assert refusal["reason"] == f"{field}: {kind}: unexpected", refusal
            answer = _call(executor, replan)
            assert not answer.success and answer.message == "replan: ZeroDivisionError: unexpected"
            ok, reason = _set(executor, params, "theta1_end_deg", 30.0)
            assert not ok and reason == "theta1_end_deg: ZeroDivisionError: unexpected"
        assert planner.get_parameter("theta1_end_deg").value == 90.0  # the set was refused
        pubs["goal"].publish(String(data=GOAL))  # alive, and planning good goals
        spin_until(executor, lambda: any(json.loads(p.data)["status"] == "done"
                                         for p in plans.messages), 60, "the good goal's plan")
    finally:
        planner.destroy_node()
        probe.destroy_node()


def test_simulator_handlers_turn_any_exception_into_one_refusal(ros_context, monkeypatch):
    import flexarm_ros.nodes.simulator_node as simulator_module
    from flexarm_ros.nodes.simulator_node import SimulatorNode

    simulator = SimulatorNode(context=ros_context, parameter_overrides=overrides(
        n=3, real_time_factor=0.0, hold_time=0.1, bag_dir=""))
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, simulator, probe)
    rejections = Inbox(probe, String, "/simulator/rejections")
    pub = probe.create_publisher(JointTrajectory, "/flexarm/trajectory", QoSProfile(depth=10))
    params = AsyncParameterClient(probe, "simulator")
    try:
        spin_until(executor, lambda: pub.get_subscription_count() >= 1
                   and params.services_are_ready()
                   and rejections.subscription.get_publisher_count() == 1, 10, "matching")
        with monkeypatch.context() as m:
            m.setattr(simulator_module, "msg_to_trajectory", _raise(MemoryError))
            pub.publish(JointTrajectory(points=[JointTrajectoryPoint()] * 3))
            spin_until(executor, lambda: len(rejections) >= 1, 10, "the refusal")
            refusal = json.loads(rejections.last.data)
            assert refusal["reason"] == "trajectory: MemoryError: unexpected", refusal
            assert refusal["points"] == 3
        with monkeypatch.context() as m:
            m.setattr(simulator_module, "position_limits", _raise(TypeError))
            ok, reason = _set(executor, params, "position_min_deg", [-10.0])
            assert not ok and reason == "position_min_deg: TypeError: unexpected"
        assert _set(executor, params, "position_min_deg", [-20.0]) == (True, "")  # alive
    finally:
        simulator.destroy_node()
        probe.destroy_node()


def test_one_line_folds_and_cuts_and_keeps_project_errors_as_they_are():
    from flexarm_ros.errors import ConfigError
    from flexarm_ros.nodes.guards import one_line

    assert one_line(ConfigError("goal.duration: too long"), "goal") == "goal.duration: too long"
    assert one_line(ValueError("a\nb  c"), "task") == "task: ValueError: a b c"
    assert one_line(KeyError(), "path") == "path: KeyError"
    assert len(one_line(ValueError("x" * 10_000), "goal")) == 503
