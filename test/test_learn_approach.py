"""The approach before a learned trajectory (:func:`flexarm_ros.planner.ilc_plan.approached`),
without ROS: from where the arm rests to the learned motion's start, then the learned motion
unchanged. Judged by finite differences of the published positions (not the quintic's formula)
and joint_trajectory_controller's rules (the oracle of test_jtc_rules.py)."""

from __future__ import annotations

import numpy as np
from test_jtc_rules import controller_message, execution_from_rest, validate_trajectory_msg

from flexarm_ros.description.spec import paper_config
from flexarm_ros.model.builder import build_model
from flexarm_ros.nodes.arm_state import LIMIT_SHARE, approach_time
from flexarm_ros.planner.ilc_plan import LearnedPlan, approached
from flexarm_ros.planner.settings import PlanSettings
from flexarm_ros.trajectory import JointTrajectory, Limits


def test_the_approach_starts_at_the_arm_and_ends_with_the_learned_motion_unchanged():
    model = build_model(paper_config().with_flexible(n=1))
    drives = tuple(model.drive_names)
    t = np.arange(51) * 0.02  # 1 s at 50 Hz; theta1 moving on a cosine, at rest at both ends
    q = np.zeros((len(t), len(drives)))
    q[:, 0] = 0.2 * (1 - np.cos(np.pi * t))
    qd = np.zeros_like(q)
    qd[:, 0] = 0.2 * np.pi * np.sin(np.pi * t)
    qd[[0, -1]] = 0.0
    learned = JointTrajectory(t, q, qd, np.zeros_like(q), np.zeros_like(q), drives)
    plan = LearnedPlan(PlanSettings(), learned, learned, 1.0, 0.5, 0, 0.0, {}, {},
                       np.zeros(1), None, learned)
    pose = np.zeros(len(drives))
    pose[0], pose[1] = 1.5, -0.4  # where a run left the arm
    limits = Limits.uniform(velocity=2.0, acceleration=3.0)
    ta = approach_time(pose - q[0], limits, drives, 0.5)
    out = approached(plan, model, pose, ta)
    traj = out.trajectory
    assert np.allclose(traj.positions[0], pose) and np.allclose(traj.velocities[0], 0.0)
    assert abs(traj.duration - (ta + learned.duration)) < 1e-9
    tail = traj.t >= ta - 1e-9
    assert np.allclose(traj.t[tail] - ta, learned.t)
    assert np.array_equal(traj.positions[tail], learned.positions)
    assert out.learned is learned  # the line follows the learned motion alone
    assert out.nominal_trajectory.duration == traj.duration
    head = ~tail | (traj.t == traj.t[tail][0])
    rate = np.abs(np.diff(traj.positions[head], axis=0) / np.diff(traj.t[head])[:, None])
    assert rate.max() <= LIMIT_SHARE * 2.0 * 1.001  # the plans' share of the limits
    # the approach carries the model's drive moments (gravity at least), the motion its own
    assert np.isfinite(traj.efforts).all() and np.abs(traj.efforts[~tail]).max() > 0
    for interfaces in (["position"], ["position", "velocity"], ["position", "effort"]):
        msg = controller_message(traj, interfaces)
        assert validate_trajectory_msg(msg, list(drives), interfaces) is None
        assert execution_from_rest(msg) is None
