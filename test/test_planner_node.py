"""The planner node under hostile input and load, and its delivery to a trajectory controller.

* goals that would crash or stall a naive YAML/JSON reader (``[`` x 20000, an alias bomb, 100 kB
  of text, invalid UTF-8, a duration beyond the parameter's 10^4 s) are refused within
  deadlines with a short reason, and the node still plans a good goal afterwards;
* 50 concurrent ``~/replan`` calls from 10 clients get 50 answers, and every plan gets exactly
  one outcome (the bag is the record: 49 preempted, 1 done);
* ``~/cancel`` stops a running plan; a new goal preempts the running plan;
* with ``controller_name`` a subscriber with joint_trajectory_controller's QoS (system default:
  reliable, volatile) that starts *after* the plan receives it once matched, without effort
  (``joint_trajectory_controller.cpp``, ``validate_trajectory_msg``: "Trajectories with effort
  fields are only supported for controllers using the effort command interface"), and again
  on ``~/execute``; the moments arrive on the feedforward topic at the same times.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import rclpy
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path as PathMsg
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_system_default
from rclpy.serialization import serialize_message
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from flexarm_ros.description.motion import DRIVES
from flexarm_ros.nodes.planner_node import PlannerNode

pytest.register_assert_rewrite("ros_helpers")
from ros_helpers import Inbox, big_trajectory_cdr, executor_for, only_bag, overrides, read_bag, spin_until

pytest_plugins = ["ros_helpers"]  # the ros_context fixture

N = 3
SUMMARIES = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
GOAL = json.dumps({"description": "short turn", "duration": 2.0,
                   "drives": {"theta1": {"law": "cycloidal", "start": 0.0, "end": 20.0},
                              "theta2": 45.0, "theta4y": 135.0}})
ALIAS_BOMB = "\n".join(
    ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    + [f"{c}: &{c} [{', '.join(['*' + p] * 9)}]" for p, c in zip("abcdefgh", "bcdefghi")])


def _planner(context, bags: Path, **values) -> PlannerNode:
    params = {"n": N, "preset": "paper", "max_evaluations": 20, "plan_on_start": False,
              "bag_dir": str(bags), **values}
    return PlannerNode(context=context, parameter_overrides=overrides(**params))


def _json(inbox: Inbox) -> list[dict]:
    return [json.loads(m.data) for m in inbox.messages]


def _outcomes(bags: Path) -> list[dict]:
    return [json.loads(m.data) for m in read_bag(only_bag(bags, "planner"))["/planner/plan_summary"]]


def test_hostile_goals_are_refused_quickly_with_a_short_reason(ros_context, tmp_path):
    bags = tmp_path / "bags"
    planner = _planner(ros_context, bags)
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, probe)
    rejections = Inbox(probe, String, "/planner/rejections")
    plans = Inbox(probe, String, "/planner/plan_summary", SUMMARIES)
    goal_pub = probe.create_publisher(String, "/planner/goal", QoSProfile(depth=100))
    raw = bytearray(serialize_message(String(data="duration: 2.0 #abc")))
    raw[-4:-1] = b"\xff\xfe\xc3"  # the comment's last three bytes: not UTF-8
    goals = {
        "nested": ("[" * 20000, "nested deeper"),
        "alias bomb": (ALIAS_BOMB, "aliases"),
        "huge": ("x" * 100_000, "exceeds the limit"),
        "utf-8": (bytes(raw), "UTF-8"),
        "long duration": (json.dumps({"duration": 1e5, "drives": {}}), "10000 s"),
    }
    try:
        spin_until(executor, lambda: goal_pub.get_subscription_count() == 1
                   and rejections.subscription.get_publisher_count() == 1, 10, "goal matching")
        start = time.monotonic()
        for data, _ in goals.values():
            goal_pub.publish(data if isinstance(data, bytes) else String(data=data))
        spin_until(executor, lambda: len(rejections) >= len(goals), 5, "five refusals")
        assert time.monotonic() - start < 5
        for (name, (_, expected)), refusal in zip(goals.items(), _json(rejections)):
            assert expected in refusal["reason"], name
            assert len(refusal["reason"]) < 300 and len(refusal["data"]) < 300, name
        goal_pub.publish(String(data=GOAL))  # alive, and still planning good goals
        spin_until(executor, lambda: any(p["status"] == "done" for p in _json(plans)), 30,
                   "the good goal's plan")
        assert _json(plans)[-1]["motion"] == "short turn"
    finally:
        planner.destroy_node()
        probe.destroy_node()


BIG_INT = "1" + "0" * 400  # a YAML integer beyond the float range
NUMBER_TRAPS = {  # topic, text, the field the refusal must name
    "goal duration": ("goal", f"duration: {BIG_INT}\ndrives: {{theta1: 5}}", "goal.duration"),
    "goal end": ("goal", f"duration: 2\ndrives: {{theta1: {{start: 0, end: {BIG_INT}}}}}",
                 "goal.drives.theta1.end"),
    "goal keys": ("goal", "1: a\nfoo: b", "key 1"),
    "goal drive keys": ("goal", "duration: 2\ndrives: {1: 0, theta1: 5}", "goal.drives"),
    "goal inertia": ("goal", f"duration: 2\ndrives: {{theta1: 5}}\npayload: {{frame: link3, "
                     f"mass: 1, inertia: [{BIG_INT}, 0, 0, 0, 0, 0]}}", "goal.payload.inertia"),
    "task hold": ("task", f"start: {{joints_deg: {{theta2: 45}}}}\nhold: {BIG_INT}\n"
                  "motions: [{type: PTP, goal: {joints_deg: {theta1: 30}}}]", "task.hold"),
    "task keys": ("task", "1: a\nfoo: b", "key 1"),
    "task position": ("task", f"start: {{position: [{BIG_INT}, 0, 1]}}\n"
                      "motions: [{type: PTP, goal: {joints_deg: {theta1: 30}}}]",
                      "task.start.position.0"),
}


def test_numbers_beyond_a_float_and_keys_of_mixed_types_are_refused(ros_context, tmp_path):
    """A YAML integer too big for a float or a mapping whose keys mix types once killed the
    planner (OverflowError, TypeError): each is one refusal naming the field; the node plans on."""
    planner = _planner(ros_context, tmp_path / "bags")
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, probe)
    rejections = Inbox(probe, String, "/planner/rejections")
    plans = Inbox(probe, String, "/planner/plan_summary", SUMMARIES)
    pubs = {t: probe.create_publisher(String, f"/planner/{t}", QoSProfile(depth=100))
            for t in ("goal", "task")}
    try:
        spin_until(executor, lambda: all(p.get_subscription_count() == 1 for p in pubs.values())
                   and rejections.subscription.get_publisher_count() == 1, 10, "matching")
        for k, (name, (topic, text, field)) in enumerate(NUMBER_TRAPS.items()):
            pubs[topic].publish(String(data=text))  # one at a time: two topics keep no order
            spin_until(executor, lambda k=k: len(rejections) > k, 10, f"the refusal of {name}")
            refusal = _json(rejections)[k]
            assert field in refusal["reason"], (name, refusal["reason"])
            assert "\n" not in refusal["reason"] and len(refusal["reason"]) < 300, name
        pubs["goal"].publish(String(data=GOAL))  # alive, and still planning good goals
        spin_until(executor, lambda: any(p["status"] == "done" for p in _json(plans)), 30,
                   "the good goal's plan")
    finally:
        planner.destroy_node()
        probe.destroy_node()


def test_fifty_concurrent_replans_get_fifty_answers_and_one_outcome_each(ros_context, tmp_path):
    bags = tmp_path / "bags"
    planner = _planner(ros_context, bags)
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, probe)
    plans = Inbox(probe, String, "/planner/plan_summary", SUMMARIES)
    clients = [probe.create_client(Trigger, "/planner/replan") for _ in range(10)]
    try:
        spin_until(executor, lambda: all(c.service_is_ready() for c in clients), 10,
                   "the replan service")
        futures = [c.call_async(Trigger.Request()) for c in clients for _ in range(5)]
        spin_until(executor, lambda: all(f.done() for f in futures), 10, "50 answers")
        answers = [f.result() for f in futures]
        assert all(a.success and "queued" in a.message for a in answers)
        assert sorted(int(a.message.split()[1]) for a in answers) == list(range(1, 51))
        spin_until(executor, lambda: any(p["status"] == "done" for p in _json(plans)), 30,
                   "the last plan")
    finally:
        planner.destroy_node()
        probe.destroy_node()
    outcomes = _outcomes(bags)
    assert sorted(o["plan"] for o in outcomes) == list(range(1, 51))  # exactly one each
    assert [o["plan"] for o in outcomes if o["status"] == "done"] == [50]
    assert all(o["status"] == "preempted" for o in outcomes if o["plan"] != 50)


def test_cancel_stops_a_running_plan_and_a_goal_preempts_one(ros_context, tmp_path):
    bags = tmp_path / "bags"
    planner = _planner(ros_context, bags, max_evaluations=1_000_000)  # minutes if not stopped
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, probe)
    plans = Inbox(probe, String, "/planner/plan_summary", SUMMARIES)
    replan = probe.create_client(Trigger, "/planner/replan")
    cancel = probe.create_client(Trigger, "/planner/cancel")
    goal_pub = probe.create_publisher(String, "/planner/goal", QoSProfile(depth=10))

    def call(client) -> Trigger.Response:
        future = client.call_async(Trigger.Request())
        spin_until(executor, future.done, 10, f"the answer of {client.srv_name}")
        return future.result()

    def running(number: int) -> bool:
        job = planner.jobs.running
        return job is not None and job.number == number

    try:
        spin_until(executor, lambda: replan.service_is_ready() and cancel.service_is_ready()
                   and goal_pub.get_subscription_count() == 1, 10, "the services")
        nothing = call(cancel)
        assert not nothing.success and "nothing to cancel" in nothing.message
        assert call(replan).success
        spin_until(executor, lambda: running(1), 10, "plan 1 running")
        start = time.monotonic()
        answer = call(cancel)
        assert answer.success and "[1]" in answer.message
        spin_until(executor, lambda: len(plans) >= 1, 5, "the cancelled outcome")
        assert time.monotonic() - start < 5
        assert (_json(plans)[0]["plan"], _json(plans)[0]["status"]) == (1, "cancelled")

        assert call(replan).success  # plan 2: long again
        spin_until(executor, lambda: running(2), 10, "plan 2 running")
        planner.set_parameters([rclpy.parameter.Parameter("max_evaluations", value=20)])
        goal_pub.publish(String(data=GOAL))  # plan 3 preempts plan 2
        spin_until(executor, lambda: len(plans) >= 3, 30, "the preempted and the goal's outcomes")
        assert [(p["plan"], p["status"]) for p in _json(plans)] == [
            (1, "cancelled"), (2, "preempted"), (3, "done")]
        assert "preempted by plan 3" in _json(plans)[1]["reason"]
    finally:
        planner.destroy_node()
        probe.destroy_node()


@pytest.mark.parametrize("include_effort", [False, True])
def test_controller_delivery_when_matched_and_on_execute(ros_context, tmp_path, include_effort):
    bags = tmp_path / "bags"
    planner = _planner(ros_context, bags, controller_name="arm_controller",
                       include_effort=include_effort)
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, probe)
    plans = Inbox(probe, String, "/planner/plan_summary", SUMMARIES)
    replan = probe.create_client(Trigger, "/planner/replan")
    execute = probe.create_client(Trigger, "/planner/execute")
    try:
        spin_until(executor, lambda: replan.service_is_ready() and execute.service_is_ready(), 10,
                   "the services")
        future = replan.call_async(Trigger.Request())
        spin_until(executor, lambda: len(plans) >= 1, 30, "the plan")
        assert future.result().success and _json(plans)[0]["status"] == "done"
        assert _json(plans)[0]["controller_topic"] == "/arm_controller/joint_trajectory"
        # the controller starts after the plan, subscribing as joint_trajectory_controller does
        controller = Inbox(probe, JointTrajectory, "/arm_controller/joint_trajectory",
                           qos_profile_system_default)
        feedforward = Inbox(probe, JointTrajectory, "/flexarm/feedforward",
                            qos_profile_system_default)
        spin_until(executor, lambda: len(controller) >= 1 and len(feedforward) >= 1, 10,
                   "delivery once the controller is matched")
        msg, moments = controller.last, feedforward.last
        assert len(msg.points) == _json(plans)[0]["points"] > 10
        for p, m in zip(msg.points, moments.points):
            assert len(p.positions) == len(p.velocities) == len(p.accelerations) == 6
            # JTC with position/velocity interfaces refuses effort; the effort interface takes it
            assert list(p.effort) == (list(m.effort) if include_effort else [])
            assert len(m.effort) == 6 and not m.positions and not m.velocities
            assert p.time_from_start == m.time_from_start
        assert max(abs(m.effort[1]) for m in moments.points) > 10  # the feedforward moments
        answer = execute.call_async(Trigger.Request())
        spin_until(executor, lambda: answer.done() and len(controller) >= 2, 10, "~/execute")
        assert answer.result().success and "1 subscriber" in answer.result().message
        assert len(controller.messages[1].points) == len(msg.points)
        assert len(controller) == 2 and len(feedforward) == 2  # once matched, once on execute
    finally:
        planner.destroy_node()
        probe.destroy_node()


def test_oversized_rigid_trajectories_and_paths_are_refused(ros_context, tmp_path):
    planner = _planner(ros_context, tmp_path / "bags", max_points=50)
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, probe)
    rejections = Inbox(probe, String, "/planner/rejections")
    rigid = probe.create_publisher(JointTrajectory, "/planner/rigid_trajectory", 10)
    path = probe.create_publisher(PathMsg, "/planner/path", 10)
    long = JointTrajectory(joint_names=list(DRIVES), points=[
        JointTrajectoryPoint(positions=[0.0] * 6, time_from_start=Duration(sec=k + 1))
        for k in range(51)])
    poses = PathMsg(poses=[PoseStamped() for _ in range(51)])
    try:
        spin_until(executor, lambda: rigid.get_subscription_count() == 1
                   and path.get_subscription_count() == 1
                   and rejections.subscription.get_publisher_count() == 1, 10, "matching")
        start = time.monotonic()
        rigid.publish(big_trajectory_cdr(list(DRIVES), 1_000_000))  # 24 MB: refused unread
        rigid.publish(long)
        path.publish(poses)
        spin_until(executor, lambda: len(rejections) >= 3, 20, "three refusals")
        assert time.monotonic() - start < 20
        reasons = sorted(r["reason"] for r in _json(rejections))
        assert "path: 51 poses exceed max_points (50)" in reasons
        assert "points: 51 points exceed max_points (50)" in " ".join(reasons)
        assert any("bytes exceed max_message_bytes" in r for r in reasons)
        assert planner.jobs.submitted == 0  # nothing was queued
    finally:
        planner.destroy_node()
        probe.destroy_node()


def test_method_learned_publishes_the_prediction_and_refuses_another_robot(ros_context, tmp_path):
    """``method: learned`` publishes the learned planner's trajectory of the parameters' motion
    (the same as the planner computes it offline) and a summary; a model file of another
    robot is refused when the parameters are set, with the reason."""
    import math

    import numpy as np
    import yaml

    from flexarm_ros.description.spec import paper_config
    from flexarm_ros.model import build_model
    from flexarm_ros.planner.batch import run_serial
    from flexarm_ros.planner.family import MotionParameters
    from flexarm_ros.planner.learned import answer
    from flexarm_ros.planner.learned_train import train
    from flexarm_ros.planner.library import load_grid

    (tmp_path / "grid.yaml").write_text(yaml.safe_dump({
        "n": N, "presets": ["paper"], "overrides": {"method": "least-squares", "step": 0.01},
        "sample": {"count": 8, "seed": 5, "drives": {
            "theta1": {"start": [0.0, 0.0], "travel": [60.0, 120.0]},
            "theta2": {"start": [40.0, 50.0], "end": [45.0, 55.0]}},
            "duration": [4.0, 6.0], "payload": [0.0, 0.0]}}))
    run_serial(load_grid(tmp_path / "grid.yaml"), tmp_path / "lib", write=lambda line: None)
    model = build_model(paper_config().with_flexible(n=N))
    learned, _ = train(tmp_path / "lib", model, held_out=0.0, evaluate=0)
    path = learned.save(tmp_path / "model.npz")
    expected = answer(learned, model, learned.family.motion(MotionParameters(
        ("theta1", "theta2"), (0.0, math.radians(45.0)), (math.radians(90.0), math.radians(50.0)),
        5.0)))

    bags = tmp_path / "bags"
    planner = _planner(ros_context, bags, method="learned", learned_model=str(path))
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, probe)
    plans = Inbox(probe, String, "/planner/plan_summary", SUMMARIES)
    trajectories = Inbox(probe, JointTrajectory, "/flexarm/trajectory", SUMMARIES)
    replan = probe.create_client(Trigger, "/planner/replan")
    try:
        spin_until(executor, replan.service_is_ready, 10, "the replan service")
        future = replan.call_async(Trigger.Request())
        spin_until(executor, lambda: future.done() and len(plans) >= 1 and len(trajectories) >= 1,
                   20, "the learned plan")
        summary = _json(plans)[0]
        assert (summary["status"], summary["method"], summary["preset"]) == ("done", "learned",
                                                                             "paper")
        msg = trajectories.last
        got = np.array([list(p.positions) for p in msg.points])
        np.testing.assert_allclose(got, expected.trajectory.positions, rtol=0, atol=1e-12)
        refused = planner.set_parameters([rclpy.parameter.Parameter("n", value=N + 1)])[0]
        assert not refused.successful and "trained for robot" in refused.reason
    finally:
        planner.destroy_node()
        probe.destroy_node()
