"""The planner in a running ROS system, as processes: twenty requests in a row on one simulator,
and Ctrl-C while planning.

Independent truth: the simulator is the consumer. It rejects a trajectory whose first point is
more than ``start_tolerance_deg`` from where its drives are (the drive would jump), so a
``completed`` tracking summary for every request shows that each plan started where the arm
rested after the one before: goals alternating between two poses (re-anchored at the arm's
pose), a task, a filter-mode trajectory, ``~/replan`` and ``~/execute`` (the arm elsewhere: the
same request planned again from there). The planner's ``/diagnostics`` says when its view of
the arm came to rest (the stamp of that joint state), so each request is sent once the planner
has seen the arm resting after the previous run (an event, not a sleep).
"""

from __future__ import annotations

import json
import math
import signal

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.qos import QoSProfile
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory as JointTrajectoryMsg

from flexarm_ros.nodes.messages import trajectory_to_msg
from flexarm_ros.nodes.recording import LATCHED
from flexarm_ros.trajectory import JointTrajectory

pytest.register_assert_rewrite("ros_helpers")
from ros_helpers import Inbox, executor_for, only_bag, read_bag, spin_until
from test_nodes_processes import STARTUP_TIMEOUT, Process, pytestmark  # noqa: F401

pytest_plugins = ["ros_helpers"]  # the ros_context fixture

DRIVES = ("theta1", "theta2", "theta3", "theta4x", "theta4y", "theta4z")
FAST = {"n": "1", "bag_dir": ""}
# the motion (theta1 0 -> 90 deg) at 2.5 s peaks at 1.26 rad/s, within the full preset's 2 rad/s
PLANNER = {**FAST, "knots": "2", "max_evaluations": "10", "sample_rate": "50.0",
           "duration": "2.5", "plan_on_start": "false", "filter_hold": "0.5",
           "filter_approach_time": "1.0"}
SIMULATOR = {**FAST, "real_time_factor": "0.0", "hold_time": "0.2", "publish_rate": "20.0"}


def _goal(theta1: float, theta2: float) -> str:
    """A goal's ends (its starts are replaced by where the arm rests)."""
    return json.dumps({"duration": 2.0, "drives": {
        "theta1": {"law": "cycloidal", "start": 0.0, "end": theta1},
        "theta2": {"law": "cycloidal", "start": 45.0, "end": theta2},
        "theta3": 0.0, "theta4x": 0.0, "theta4y": 135.0, "theta4z": 0.0}})


TASK = """
description: a short LIN
start: {position: [2.6, -0.2, 1.8]}
motions:
  - type: LIN
    goal: {position: [2.6, 0.2, 1.8]}
    duration: 1.5
    profile: cycloidal
hold: 0.5
"""

def _rigid(theta1_from: float, theta1_to: float, duration: float = 1.5) -> JointTrajectoryMsg:
    """An upstream planner's rigid trajectory: theta1 a minimum-jerk quintic, at rest at both
    ends, 21 samples, the other drives at theta2 40, theta3 20 deg (at theta3 0 the static
    compensation finds no exact solution on main: "P of the sagging arm stays 0.00293 m from
    the target")."""
    t = np.linspace(0.0, duration, 21)
    u = t / duration
    d = math.radians(theta1_to - theta1_from)
    pos = np.tile(np.radians([0.0, 40.0, 20.0, 0.0, 135.0, 0.0]), (len(t), 1))
    vel, acc = np.zeros_like(pos), np.zeros_like(pos)
    pos[:, 0] = math.radians(theta1_from) + d * u**3 * (10 - 15 * u + 6 * u**2)
    vel[:, 0] = d * 30 * u**2 * (1 - u) ** 2 / duration
    acc[:, 0] = d * 60 * u * (1 - u) * (1 - 2 * u) / duration**2
    return trajectory_to_msg(JointTrajectory(t, pos, vel, acc, np.zeros_like(pos), DRIVES),
                             effort=False)


def _status(inbox: Inbox, name: str) -> dict[str, str] | None:
    """The key-values of the latest DiagnosticStatus called ``name``."""
    for msg in reversed(inbox.messages):
        for s in msg.status:
            if s.name == name:
                return {"level": s.level, "message": s.message, **{v.key: v.value for v in s.values}}
    return None


def _planner_saw_rest_after(diagnostics: Inbox, stamp: float) -> bool:
    s = _status(diagnostics, "planner: planner")
    return s is not None and s.get("arm") == "resting" and float(s["arm_since_s"]) > stamp


def test_twenty_requests_in_a_row_on_one_running_simulator(ros_context, tmp_path):
    simulator = Process("simulator", tmp_path, SIMULATOR)
    planner = Process("planner", tmp_path, PLANNER)
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, probe)
    plans = Inbox(probe, String, "/planner/plan_summary", LATCHED)
    tracking = Inbox(probe, String, "/simulator/tracking_summary", LATCHED)
    rejections = Inbox(probe, String, "/simulator/rejections")
    refusals = Inbox(probe, String, "/planner/rejections")
    diagnostics = Inbox(probe, DiagnosticArray, "/diagnostics", QoSProfile(depth=100))
    goal = probe.create_publisher(String, "/planner/goal", 10)
    task = probe.create_publisher(String, "/planner/task", 10)
    rigid = probe.create_publisher(JointTrajectoryMsg, "/planner/rigid_trajectory", 10)
    replan = probe.create_client(Trigger, "/planner/replan")
    execute = probe.create_client(Trigger, "/planner/execute")
    requests = ["goal A", "goal B", "task", "goal A", "rigid", "goal B", "replan", "execute",
                "goal A", "goal B"] * 2
    try:
        spin_until(executor, lambda: (replan.service_is_ready() and execute.service_is_ready()
                                      and _planner_saw_rest_after(diagnostics, -1.0))
                   or not (planner.alive() and simulator.alive()), STARTUP_TIMEOUT,
                   "the planner's services and its view of the resting arm")
        for proc in (planner, simulator):
            assert proc.alive(), f"{proc.name} exited:\n{proc.output()[-3000:]}"
        completed: list[dict] = []
        for k, kind in enumerate(requests, start=1):
            if kind.startswith("goal"):
                goal.publish(String(data=_goal(10.0, 45.0) if kind == "goal A" else _goal(30.0, 50.0)))
            elif kind == "task":
                task.publish(String(data=TASK))
            elif kind == "rigid":
                rigid.publish(_rigid(0.0, 15.0))
            else:
                future = (replan if kind == "replan" else execute).call_async(Trigger.Request())
                spin_until(executor, future.done, 10, f"the answer to {kind}")
                assert future.result().success, future.result().message
            spin_until(executor, lambda k=k: len(plans) >= k or len(refusals),
                       STARTUP_TIMEOUT if k == 1 else 60,  # the first compiles the kernels
                       f"request {k} ({kind}): its plan")
            assert not refusals.messages, [m.data for m in refusals.messages]
            summary = json.loads(plans.messages[k - 1].data)
            assert summary["status"] == "done", (kind, summary.get("error"), summary)

            def executed(k: int = k) -> bool:
                done = [json.loads(m.data) for m in tracking.messages]
                return (len(rejections) > 0
                        or any(d["trajectory"] == k and d["status"] == "completed" for d in done))
            spin_until(executor, executed, 60, f"request {k} ({kind}): its execution")
            assert not rejections.messages, (kind, [m.data for m in rejections.messages])
            run = [d for d in map(json.loads, (m.data for m in tracking.messages))
                   if d["trajectory"] == k and d["status"] == "completed"][-1]
            assert run["duration_s"] == pytest.approx(summary["duration_s"], abs=1e-6)
            completed.append(run)
            spin_until(executor, lambda s=run["start_stamp_s"]: _planner_saw_rest_after(diagnostics, s),
                       30, f"the planner seeing the arm at rest after request {k}")
        sources = [json.loads(m.data)["source"] for m in plans.messages]
        assert sources == [r.split()[0].replace("rigid", "rigid_trajectory") for r in requests]
        assert len(completed) == 20
        spin_until(executor, lambda: (_status(diagnostics, "simulator: execution") or {}).get(
            "state") == "idle", 5, "the simulator's diagnostics: idle")
        sim = _status(diagnostics, "simulator: execution")
        assert sim["trajectory"] == "20" and sim["outcome"] == "completed"
        assert sim.get("rejections") is None and sim["level"] == DiagnosticStatus.OK
    finally:
        codes = {"planner": planner.stop(signal.SIGINT), "simulator": simulator.stop(signal.SIGTERM)}
        probe.destroy_node()
    for proc in (planner, simulator):
        assert codes[proc.name] == 0, f"{proc.name} exited {codes[proc.name]}:\n{proc.output()[-3000:]}"
        assert "Traceback" not in proc.output(), proc.output()[-3000:]


def test_ctrl_c_while_planning_leaves_an_interrupted_outcome(ros_context, tmp_path):
    bags = tmp_path / "bags"
    # Nelder-Mead over 3 x 20 decisive values runs to max_evaluations: minutes, not seconds
    planner = Process("planner", tmp_path, {"n": "2", "method": "nelder-mead", "knots": "20",
                                             "max_evaluations": "1000000", "bag_dir": str(bags)})
    probe = rclpy.create_node("probe", context=ros_context)
    executor = executor_for(ros_context, probe)
    plans = Inbox(probe, String, "/planner/plan_summary", LATCHED)
    diagnostics = Inbox(probe, DiagnosticArray, "/diagnostics", QoSProfile(depth=100))
    try:
        spin_until(executor, lambda: (_status(diagnostics, "planner: planner") or {}).get(
            "state") == "planning" or not planner.alive(), STARTUP_TIMEOUT, "the plan running")
        assert planner.alive(), planner.output()[-3000:]
        assert not plans.messages
        code = planner.stop(signal.SIGINT)
        spin_until(executor, lambda: len(plans) >= 1, 5, "the outcome on ~/plan_summary")
    finally:
        planner.stop(signal.SIGINT)
        probe.destroy_node()
    assert code == 0, planner.output()[-3000:]
    outcome = json.loads(plans.last.data)
    assert outcome["status"] == "interrupted" and outcome["plan"] == 1 and not outcome["ok"]
    assert "while planning" in outcome["reason"]
    recorded = read_bag(only_bag(bags, "planner"))["/planner/plan_summary"]
    assert [json.loads(m.data)["status"] for m in recorded] == ["interrupted"]
