"""The planner's ``~/learn`` on the ROS graph: planner and simulator nodes in one process, the
simulator playing a plant that differs from the planner's model (link 3's EI -10 % and damping
x3, 3.37 kg more at P, issue 21's sensor noise; the ``plant`` parameter as YAML text; n = 3).

plan -> the simulator runs it -> the arm is brought back to the start (the run's reverse, sent
to the simulator directly) -> ``~/learn`` -> the learned trajectory is published (as a plan is:
``~/plan_summary``, latched trajectory topic) and the simulator runs it.

Independent truth: the plan and the learned trajectory as the simulator received them,
re-simulated on the plant noise-free at a finer step and judged against the motion's desired
path (not the planner's figures): the learned one must halve the RMS error of P over the
motion and the distance of the plant's rest from the path's end, and pass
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
from flexarm_ros.nodes.messages import trajectory_to_msg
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


def _reverse(traj: JointTrajectory) -> JointTrajectory:
    """``traj`` backwards: from its end (where the arm rests after the run) to its start."""
    return JointTrajectory(traj.t, traj.positions[::-1], -traj.velocities[::-1],
                           traj.accelerations[::-1], np.zeros_like(traj.efforts),
                           traj.joint_names)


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


def test_learning_from_the_run_lowers_the_error_of_P_on_the_plant(ros_context):
    planner = PlannerNode(context=ros_context, parameter_overrides=overrides(**PLANNER))
    simulator = SimulatorNode(context=ros_context, parameter_overrides=overrides(**SIMULATOR))
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, simulator, probe)
    plans = Inbox(probe, String, "/planner/plan_summary", LATCHED)
    runs = Inbox(probe, String, "/simulator/tracking_summary", LATCHED)
    trajectories = Inbox(probe, JointTrajectoryMsg, "/flexarm/trajectory", LATCHED)
    send = probe.create_publisher(JointTrajectoryMsg, "/flexarm/trajectory", QoSProfile(depth=10))
    learn = probe.create_client(Trigger, "/planner/learn")
    replan = probe.create_client(Trigger, "/planner/replan")

    def completed(number: int) -> dict | None:
        done = [json.loads(m.data) for m in runs.messages]
        done = [s for s in done if s["trajectory"] == number and s["status"] == "completed"]
        return done[-1] if done else None

    def completed_with_nominal(number: int) -> bool:
        s = completed(number)
        return s is not None and s.get("vs_nominal_path") is not None

    try:
        spin_until(executor, lambda: replan.service_is_ready() and learn.service_is_ready()
                   and simulator.count_subscribers("/flexarm/trajectory") > 0, 10, "the nodes")
        spin_until(executor, lambda: planner.arm.follower.pose(("theta1",)) is not None, 10,
                   "the planner's first joint state")
        assert _call(executor, replan).success
        spin_until(executor, lambda: len(plans) >= 1, 60, "the plan")
        assert json.loads(plans.last.data)["status"] == "done"
        spin_until(executor, lambda: completed_with_nominal(1), 60, "the plan's run")
        plan = msg_to_trajectory(trajectories.messages[0])
        send.publish(trajectory_to_msg(_reverse(plan)))  # back to the start
        spin_until(executor, lambda: completed(2) is not None, 60, "the way back")

        answer = _call(executor, learn)
        assert answer.success, answer.message
        spin_until(executor, lambda: len(plans) >= 2, 120, "the learned trajectory")
        summary = json.loads(plans.last.data)
        assert summary["status"] == "done" and summary["source"] == "learn", summary
        assert summary["learning"]["from_plan"] == 1
        spin_until(executor, lambda: completed_with_nominal(3), 60, "the learned run")
        learned = msg_to_trajectory(trajectories.last)
    finally:
        executor.shutdown()
        planner.destroy_node()
        simulator.destroy_node()
        probe.destroy_node()
    judged = [_judged(t) for t in (plan, learned)]
    assert judged[1]["rms_3d_error_m"] < 0.5 * judged[0]["rms_3d_error_m"], judged
    assert judged[1]["final_P_offset_m"] < 0.5 * judged[0]["final_P_offset_m"], judged
    # re-identified (the default learn_refit): the residual vibration falls too
    assert judged[1]["peak_residual_P_vibration_m"] < 0.5 * judged[0]["peak_residual_P_vibration_m"]
    assert learned.duration == pytest.approx(plan.duration)
    for interfaces in (["position"], ["position", "velocity"], ["position", "effort"]):
        msg = controller_message(learned, interfaces)
        assert validate_trajectory_msg(msg, list(learned.joint_names), interfaces) is None
        assert execution_from_rest(msg) is None
