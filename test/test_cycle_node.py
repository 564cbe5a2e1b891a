"""The cycle-time search (issue 22) reached from the planner node (``minimise_time``,
``residual_bound``) and from a task (its ``minimise_time`` option): the node publishes a
trajectory no shorter than the bang-bang T* computed here, which JTC's rules accept and the
limits check passes; the task option parses and refuses what it cannot plan in one line."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger
from test_cycle_time import bang_bang_time
from trajectory_msgs.msg import JointTrajectory

from flexarm_ros.errors import ConfigError
from flexarm_ros.planner.tasks import parse_task

pytest.register_assert_rewrite("ros_helpers")
from ros_helpers import Inbox, executor_for, overrides, spin_until

pytest_plugins = ["ros_helpers"]  # the ros_context fixture

LATCHED = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
PTP = {"start": {"joints_deg": {"theta1": 0.0, "theta2": 45.0, "theta4y": 135.0}},
       "motions": [{"type": "PTP", "goal": {"joints_deg": {"theta1": 20.0, "theta2": 45.0,
                                                           "theta4y": 135.0}}}]}


def test_the_task_option_minimise_time_parses_and_refuses_what_it_cannot_plan():
    assert parse_task(PTP).minimise_time is None
    assert parse_task({**PTP, "minimise_time": True}).minimise_time == 1e-4
    assert parse_task({**PTP, "minimise_time": {"residual_bound": 1e-3}}).minimise_time == 1e-3
    two = {**PTP, "minimise_time": True, "motions": PTP["motions"] * 2}
    for task, field in ((two, "task.minimise_time"),
                        ({**PTP, "minimise_time": {"residual_bound": -1.0}},
                         "task.minimise_time.residual_bound"),
                        ({**PTP, "minimise_time": {"bound": 1e-3}}, "task.minimise_time")):
        with pytest.raises(ConfigError) as err:
            parse_task(task)
        line = str(err.value)
        assert "\n" not in line and line.startswith(field), line


def test_the_node_parameter_minimise_time_publishes_the_shortest_motion(ros_context, tmp_path):
    """A 20-degree turn of the column (n = 1, 2 rad/s, 3 rad/s^2, a loose 20 mm bound: the
    chain alone keeps it, so no compensation runs): the published trajectory lasts at least
    T* (bang-bang, computed here) and is JTC-valid; the summary says the duration found."""
    from test_jtc_rules import controller_message, validate_trajectory_msg

    from flexarm_ros.description.motion import DRIVES
    from flexarm_ros.execution.validation import check_limits, msg_to_trajectory, plan_limits
    from flexarm_ros.model import build_model
    from flexarm_ros.nodes.planner_node import PlannerNode
    from flexarm_ros.trajectory import Limits

    params = {"n": 1, "preset": "full", "plan_on_start": False, "bag_dir": "",
              "theta1_end_deg": 20.0, "theta2_end_deg": 45.0, "max_velocity": 2.0,
              "max_acceleration": 3.0, "minimise_time": True, "residual_bound": 0.02}
    planner = PlannerNode(context=ros_context, parameter_overrides=overrides(**params))
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, planner, probe)
    plans = Inbox(probe, String, "/planner/plan_summary", LATCHED)
    trajectories = Inbox(probe, JointTrajectory, "/flexarm/trajectory", LATCHED)
    replan = probe.create_client(Trigger, "/planner/replan")
    try:
        spin_until(executor, replan.service_is_ready, 10, "the replan service")
        replan.call_async(Trigger.Request())
        spin_until(executor, lambda: len(plans) >= 1 and len(trajectories) >= 1, 120,
                   "the minimum-time plan")
        summary = json.loads(plans.messages[0].data)
        assert summary["status"] == "done", summary
        traj = msg_to_trajectory(trajectories.last)
        T_star = bang_bang_time(math.radians(20.0), 2.0, 3.0)
        assert traj.duration >= T_star
        assert math.isclose(summary["minimise_time"]["duration_s"], traj.duration, abs_tol=1e-8)
        assert summary["minimise_time"]["peak_residual_P_vibration_m"] <= 0.02
        model = build_model(planner._models.get(planner._values()).config)
        check_limits(traj, plan_limits(model.limits, Limits.uniform(2.0, 3.0)))
        msg = controller_message(traj, ["position", "velocity", "acceleration"])
        assert validate_trajectory_msg(msg, list(DRIVES),
                                       ["position", "velocity", "acceleration"]) is None
        assert np.allclose(traj.positions[-1][0], math.radians(20.0), atol=1e-9)
        # the task option, on a node without the parameter: the same move as one PTP
        planner.set_parameters([rclpy.parameter.Parameter("minimise_time", value=False)])
        task = probe.create_publisher(String, "/planner/task", 10)
        spin_until(executor, lambda: task.get_subscription_count() > 0, 10, "the task topic")
        task.publish(String(data=json.dumps({
            **PTP, "minimise_time": {"residual_bound": 0.02},
            "drive_limits": {"max_velocity": 2.0, "max_acceleration": 3.0}})))
        spin_until(executor, lambda: len(plans) >= 2 and len(trajectories) >= 2, 120,
                   "the task's minimum-time plan")
        summary = json.loads(plans.messages[1].data)
        assert summary["status"] == "done", summary
        by_task = msg_to_trajectory(trajectories.last)
        assert by_task.duration >= T_star
        assert math.isclose(summary["path_metrics"]["minimise_time"]["duration_s"],
                            by_task.duration, abs_tol=1e-8)  # the message's ns
        check_limits(by_task, plan_limits(model.limits, Limits.uniform(2.0, 3.0)))
        # a LIN with loose bounds (planner/cycle_path.py): the time law's own duration keeps them
        task.publish(String(data=json.dumps({
            "start": {"position": [2.6, -0.3, 1.8]}, "hold": 1.0,
            "motions": [{"type": "LIN", "goal": {"position": [2.6, 0.3, 1.8]}}],
            "cartesian_limits": {"max_trans_vel": 0.5, "max_trans_acc": 0.8},
            "minimise_time": {"residual_bound": 0.02, "path_error_bound": 0.1}})))
        spin_until(executor, lambda: len(plans) >= 3, 120, "the LIN's minimum-time plan")
        summary = json.loads(plans.messages[2].data)
        assert summary["status"] == "done", summary
        search = summary["path_metrics"]["minimise_time"]
        assert search["plans"][0]["feasible"] and len(search["plans"]) == 1, search
        assert summary["path_metrics"]["full"]["max_3d_error_m"] <= 0.1
    finally:
        planner.destroy_node()
        probe.destroy_node()
