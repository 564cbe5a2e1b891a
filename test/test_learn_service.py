"""The planner's ``~/learn`` on the ROS graph: planner and simulator nodes in one process, the
simulator playing a plant that differs from the planner's model (link 3's EI -10 % and damping
x3, 3.37 kg more at P, issue 21's sensor noise; the ``plant`` parameter as YAML text; n = 3).

plan -> the simulator runs it -> ``~/learn`` -> the learned trajectory is published (as a plan
is: ``~/plan_summary``, latched trajectory topic), starting where the arm rests (the motion's
end) with an approach to the learned motion's start, and the simulator runs it -> ``~/learn``
again -> the simulator runs that: the loop repeats with nothing sent but the service calls.

Independent truth: the plan and the learned trajectory as the simulator received them,
re-simulated on the plant noise-free at a finer step and judged against the motion's desired
path (not the planner's figures; with their approaches): each learned one must halve the RMS
error of P over the motion, the distance of the plant's rest from the path's end and the
residual vibration; every trajectory must start within start_tolerance_deg of where the arm
rested (and the simulator completes it: it refuses one that starts elsewhere) and pass
joint_trajectory_controller's rules (the oracle of test_jtc_rules.py). And the refusal before
any run.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger
from test_jtc_rules import controller_message, execution_from_rest, validate_trajectory_msg
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg

from flexarm_ros.description.motion import paper_motion
from flexarm_ros.description.spec import paper_config
from flexarm_ros.execution.plant import load_plant, plant_model, run_on_plant
from flexarm_ros.execution.validation import msg_to_trajectory
from flexarm_ros.nodes.planner_node import PlannerNode
from flexarm_ros.nodes.simulator_node import SimulatorNode
from flexarm_ros.planner.ilc import plant_metrics
from flexarm_ros.trajectory import JointTrajectory

pytest.register_assert_rewrite("ros_helpers")
from ros_helpers import Inbox, executor_for, overrides, spin_until

pytest_plugins = ["ros_helpers"]  # the ros_context fixture

LATCHED = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
PLANT = ("{flexible_links: {link3: {EI: 0.9, damping: 3.0}}, payload: {frame: P, mass: 3.37}, "
         "noise: {joint_position: 1.0e-4, joint_effort: 0.5, end_point: 1.0e-4, seed: 5}}")
N = 3
# theta1 0 -> 90 deg in 5 s after the full preset's 2 s approach, corrected by the drives of
# docs/closed_loop.md (theta4y too) with 8 knots; the 2 s residual window
PLANNER = {"n": N, "preset": "full", "knots": 8, "drives": "theta1,theta2,theta3,theta4y",
           "max_evaluations": 30, "sample_rate": 50.0, "theta2_end_deg": 45.0, "duration": 5.0,
           "plan_on_start": False, "bag_dir": "", "learn_noise": 1e-4}
SIMULATOR = {"n": N, "plant": PLANT, "real_time_factor": 0.0, "hold_time": 2.5,
             "publish_rate": 50.0, "bag_dir": ""}


def _call(executor, client) -> Trigger.Response:
    future = client.call_async(Trigger.Request())
    spin_until(executor, future.done, 10, f"the answer of {client.srv_name}")
    return future.result()


def _judged(traj: JointTrajectory) -> dict[str, float]:
    """``traj`` re-simulated on the plant, noise-free at h = 2.5 ms (the simulator: 10 ms),
    judged against the motion's desired path (:func:`plant_metrics`: RMS 3D error of P over the
    motion, where the plant comes to rest against the path's end)."""
    plant = load_plant(PLANT)
    model = plant_model(paper_config().with_flexible(n=N), plant)
    motion = replace(paper_motion(90.0), duration=PLANNER["duration"])
    motion = replace(motion, drives={**motion.drives, "theta2": replace(
        motion.drives["theta2"], end=math.radians(PLANNER["theta2_end_deg"]))})
    sim = run_on_plant(model, plant, traj, SIMULATOR["hold_time"], step=0.0025).truth
    return plant_metrics(model, motion, traj, sim)


def test_learn_before_any_run_is_refused_in_one_line(ros_context):
    planner = PlannerNode(context=ros_context, parameter_overrides=overrides(**PLANNER))
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, probe)
    plans = Inbox(probe, String, "/planner/plan_summary", LATCHED)
    try:
        learn = probe.create_client(Trigger, "/planner/learn")
        replan = probe.create_client(Trigger, "/planner/replan")
        spin_until(executor, learn.service_is_ready, 10, "the learn service")
        answer = _call(executor, learn)
        assert not answer.success and "no plan to learn from yet" in answer.message
        assert _call(executor, replan).success
        spin_until(executor, lambda: len(plans) >= 1, 60, "the plan")
        assert json.loads(plans.last.data)["status"] == "done"
        answer = _call(executor, learn)  # planned, never executed: no joint states at all
        assert not answer.success and "\n" not in answer.message
        assert "no run of plan 1 measured" in answer.message, answer.message
        assert len(plans) == 1  # a refusal queues nothing
    finally:
        executor.shutdown()
        planner.destroy_node()
        probe.destroy_node()


def test_learning_from_the_runs_lowers_the_error_of_P_on_the_plant(ros_context):
    """plan -> run -> learn -> run -> learn -> run, nothing sent but the service calls: each
    learned trajectory starts where the arm rests (the motion's end) with an approach."""
    planner = PlannerNode(context=ros_context, parameter_overrides=overrides(**PLANNER))
    simulator = SimulatorNode(context=ros_context, parameter_overrides=overrides(**SIMULATOR))
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, simulator, probe)
    plans = Inbox(probe, String, "/planner/plan_summary", LATCHED)
    runs = Inbox(probe, String, "/simulator/tracking_summary", LATCHED)
    trajectories = Inbox(probe, JointTrajectoryMsg, "/flexarm/trajectory", LATCHED)
    learn = probe.create_client(Trigger, "/planner/learn")
    replan = probe.create_client(Trigger, "/planner/replan")
    drives = tuple(plant_model(paper_config().with_flexible(n=N), load_plant(PLANT)).drive_names)

    def completed(number: int) -> dict | None:
        done = [json.loads(m.data) for m in runs.messages]
        done = [s for s in done if s["trajectory"] == number and s["status"] == "completed"]
        return done[-1] if done else None

    def completed_with_nominal(number: int) -> bool:
        s = completed(number)
        return s is not None and s.get("vs_nominal_path") is not None

    rests, summaries = [], []
    try:
        spin_until(executor, lambda: replan.service_is_ready() and learn.service_is_ready()
                   and simulator.count_subscribers("/flexarm/trajectory") > 0, 10, "the nodes")
        spin_until(executor, lambda: planner.arm.follower.pose(("theta1",)) is not None, 10,
                   "the planner's first joint state")
        rests.append(planner.arm.follower.pose(drives).positions.copy())
        assert _call(executor, replan).success
        spin_until(executor, lambda: len(plans) >= 1, 60, "the plan")
        assert json.loads(plans.last.data)["status"] == "done"
        spin_until(executor, lambda: completed_with_nominal(1), 60, "the plan's run")
        for k in (2, 3):  # the arm rests where the last run left it: no move back is sent
            rests.append(planner.arm.follower.pose(drives).positions.copy())
            answer = _call(executor, learn)
            assert answer.success, answer.message
            spin_until(executor, lambda k=k: len(plans) >= k, 120, f"learned trajectory {k}")
            summaries.append(json.loads(plans.last.data))
            assert summaries[-1]["status"] == "done" and summaries[-1]["source"] == "learn"
            assert summaries[-1]["learning"]["from_plan"] == 1
            spin_until(executor, lambda k=k: completed_with_nominal(k), 60, f"learned run {k}")
        sent = [msg_to_trajectory(m) for m in trajectories.messages]
    finally:
        executor.shutdown()
        planner.destroy_node()
        simulator.destroy_node()
        probe.destroy_node()
    assert len(sent) == 3
    plan = sent[0]
    # every trajectory starts where the arm rested when it was asked for (start_tolerance_deg)
    for traj, rest in zip(sent, rests):
        assert np.abs(traj.reordered(drives).positions[0] - rest).max() < math.radians(0.5)
    # the learned ones after an approach from the motion's end: the learned motion as long as
    # the plan, and the arm far from the plan's start (else the test would not test it)
    for traj, summary, rest in zip(sent[1:], summaries, rests[1:]):
        assert np.abs(rest - rests[0]).max() > 1.0
        ta = summary["learning"]["approach_time_s"]
        assert traj.duration == pytest.approx(plan.duration + ta)
    judged = [_judged(t) for t in sent]
    for after in judged[1:]:
        assert after["rms_3d_error_m"] < 0.5 * judged[0]["rms_3d_error_m"], judged
        assert after["final_P_offset_m"] < 0.5 * judged[0]["final_P_offset_m"], judged
        # re-identified (the default learn_refit): the residual vibration falls too
        assert (after["peak_residual_P_vibration_m"]
                < 0.5 * judged[0]["peak_residual_P_vibration_m"]), judged
    for traj in sent:
        for interfaces in (["position"], ["position", "velocity"], ["position", "effort"]):
            msg = controller_message(traj, interfaces)
            assert validate_trajectory_msg(msg, list(traj.joint_names), interfaces) is None
            assert execution_from_rest(msg) is None


def test_every_learn_parameter_reaches_the_learner():
    """Each ``learn_*`` parameter of ``~/learn`` sets its field of the learner's settings (as
    ``flexarm learn``'s options do), and a misspelt refit name is refused naming the
    parameter."""
    from flexarm_ros.errors import ConfigError
    from flexarm_ros.nodes.learning import LEARN_PARAMETERS, learning_settings

    values = {p.name: p.default for p in LEARN_PARAMETERS if p.name.startswith("learn_")}
    defaults = learning_settings(values)
    given = learning_settings({**values, "learn_noise": 2e-4, "learn_refit": "ei",
                               "learn_trust": 0.5, "learn_smooth": 4, "learn_rms": True})
    assert (given.noise, given.refit, given.trust, given.smooth, given.rms) == (
        2e-4, ("ei",), 0.5, 4, True)
    assert (defaults.trust, defaults.smooth, defaults.rms) == (0.0, 0, False)
    with pytest.raises(ConfigError, match="learn_refit"):
        learning_settings({**values, "learn_refit": "stiffness"})
