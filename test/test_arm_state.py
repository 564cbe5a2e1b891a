"""Planning from where the arm rests (:mod:`flexarm_ros.nodes.arm_state`, ``approach_from``).

Independent truths:

* the approach is rest to rest from the given pose: the published trajectory's first point is
  the pose, its rate and acceleration there zero, and the simulator's own validation
  (``msg_to_trajectory`` with the pose as the commanded start, the rule that stops a drive
  jump) accepts it, while it refuses the plan of the file (which starts elsewhere);
* the quintic approach's peak rate and acceleration, differentiated numerically from the
  sampled offset, are those of the closed forms 15/8 D/T and 10/sqrt(3) D/T^2 the approach
  time is sized with; the sized approach stays within the drive limits;
* a re-anchored goal starts at the pose and ends where the goal said (the motion's own
  drive functions evaluated, not the spec fields);
* the arm counts as moving from its joint state's rates; a state of another robot is refused.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from flexarm_ros.description.motion import DriveSpec, paper_motion
from flexarm_ros.description.spec import paper_config
from flexarm_ros.errors import ConfigError
from flexarm_ros.execution.validation import StartState, TrajectoryRejectedError, msg_to_trajectory
from flexarm_ros.model import build_model
from flexarm_ros.model.drives import drive_arrays
from flexarm_ros.nodes.arm_state import (
    QUINTIC_PEAK_ACCELERATION,
    QUINTIC_PEAK_RATE,
    ArmFollower,
    ArmMovingError,
    ArmPose,
    approach_settings,
    approach_time,
    reanchor,
    resting_pose,
    start_of,
    start_reason,
)
from flexarm_ros.nodes.messages import trajectory_to_msg
from flexarm_ros.planner import plan
from flexarm_ros.planner.problem import approach_offset
from flexarm_ros.planner.settings import PRESETS
from flexarm_ros.trajectory import Limits

DRIVES = ("theta1", "theta2", "theta3", "theta4x", "theta4y", "theta4z")
ELSEWHERE = np.radians([90.0, 45.0, 0.0, 0.0, 135.0, 0.0])  # where the paper motion ends


def test_the_quintic_approach_has_the_peaks_the_approach_time_is_sized_with():
    delta, ta = np.array([1.2, -0.4]), 2.0
    t = np.linspace(-0.5, ta + 0.5, 30001)
    off, rate, acc = approach_offset(delta, t, ta)
    assert np.allclose(off[0], delta) and np.allclose(off[-1], 0.0)
    num_rate = np.gradient(off, t, axis=0)
    num_acc = np.gradient(num_rate, t, axis=0)
    assert np.allclose(rate, num_rate, atol=1e-3)
    assert np.allclose(np.abs(num_rate).max(0), QUINTIC_PEAK_RATE * np.abs(delta) / ta, rtol=1e-3)
    assert np.allclose(np.abs(num_acc).max(0), QUINTIC_PEAK_ACCELERATION * np.abs(delta) / ta**2,
                       rtol=2e-3)
    # sized for 2 rad/s and 3 rad/s^2: the nominal approach uses at most 80 % of them
    lim = Limits.uniform(2.0, 3.0)
    T = approach_time(np.array([math.pi, 0.1]), lim, ("a", "b"), base=2.0)
    _, r, a = approach_offset(np.array([math.pi, 0.1]), np.linspace(0, T, 5001), T)
    assert np.abs(r).max() <= 0.8 * 2.0 + 1e-9 and np.abs(a).max() <= 0.8 * 3.0 + 1e-9
    assert T > 2.0  # pi rad would need more than the preset's 2 s
    assert approach_time(np.array([0.1, 0.0]), lim, ("a", "b"), base=2.0) == 2.0


def test_a_plan_from_another_pose_starts_there_at_rest_and_the_simulator_accepts_it():
    model = build_model(paper_config().with_flexible(n=2).with_integrator(step=0.01))
    motion = paper_motion()
    base = replace(PRESETS["full"], knots=2, max_evaluations=14)
    start = start_of(motion, model.drive_names)
    assert approach_settings(base, start, start + 1e-5, DRIVES) is base  # at the start: unchanged
    settings = approach_settings(base, start, ELSEWHERE, DRIVES)
    assert settings.approach_from == tuple(ELSEWHERE) and settings.approach_time >= 2.0
    result = plan(model, motion, settings)
    traj = result.trajectory
    assert np.allclose(traj.positions[0], ELSEWHERE, atol=1e-12)
    assert np.allclose(traj.velocities[0], 0.0, atol=1e-9)
    assert np.allclose(traj.accelerations[0], 0.0, atol=1e-9)
    assert np.allclose(result.nominal_trajectory.positions[0], ELSEWHERE, atol=1e-12)
    # the nominal after the approach is the motion itself
    ta = settings.approach_time
    k = np.searchsorted(result.nominal_trajectory.t, ta + 2.5)
    expected = drive_arrays(motion, np.array([result.nominal_trajectory.t[k] - ta]), DRIVES)[0][0]
    assert np.allclose(result.nominal_trajectory.positions[k], expected, atol=1e-9)
    rest = StartState(ELSEWHERE, np.zeros(6), np.zeros(6))
    msg_to_trajectory(trajectory_to_msg(traj), joint_names=DRIVES, start=rest,
                      start_tolerance=math.radians(0.5))  # the simulator's rule: accepted
    plain = plan(model, motion, base)
    with pytest.raises(TrajectoryRejectedError, match="theta1"):
        msg_to_trajectory(trajectory_to_msg(plain.trajectory), joint_names=DRIVES, start=rest,
                          start_tolerance=math.radians(0.5))


def test_the_paper_formulation_refuses_an_approach_with_the_fix():
    start = start_of(paper_motion(), DRIVES)
    with pytest.raises(ConfigError, match="theta1 90 deg from the motion's start.*preset 'full'"):
        approach_settings(PRESETS["paper"], start, ELSEWHERE, DRIVES)
    with pytest.raises(ConfigError, match="approach_from"):
        replace(PRESETS["full"], approach_time=0.0, approach_from=tuple(ELSEWHERE))


def test_a_goal_is_re_anchored_at_the_pose_and_keeps_its_ends():
    motion = paper_motion()  # theta1 0 -> 90, theta2 45 -> 50, theta3 0, theta4y 135
    goal = replace(motion, drives={**motion.drives, "theta3": DriveSpec(start=math.radians(10))})
    pose = np.radians([30.0, 40.0, 0.0, 0.0, 135.0, 0.0])
    anchored, label = reanchor(goal, pose, DRIVES, "the goal")
    assert label == "from the arm's pose: theta1 30->90 deg, theta2 40->50 deg, theta3 0->10 deg in 5 s"
    t = np.array([0.0, goal.duration])
    q = drive_arrays(anchored, t, DRIVES)[0]
    ends = np.radians([90.0, 50.0, 10.0, 0.0, 135.0, 0.0])
    assert np.allclose(q[0], pose) and np.allclose(q[1], ends)
    assert anchored.drives["theta3"].law == "cycloidal"  # a held drive moves with the goal's law
    with pytest.raises(ConfigError, match="already there"):
        reanchor(goal, ends, DRIVES)
    table = replace(goal, drives={**goal.drives, "theta2": DriveSpec(
        law="table", samples=((0.0, 0.7), (1.0, 0.8)))})
    with pytest.raises(ConfigError, match="theta2: a table"):
        reanchor(table, pose, DRIVES)
    assert reanchor(goal, None, DRIVES, "g") == (goal, "g")  # no joint state yet: as written
    start = drive_arrays(goal, np.zeros(1), DRIVES)[0][0]
    start[2] = math.radians(10)  # where the held theta3 is
    assert reanchor(goal, start, DRIVES, "g")[0].drives["theta1"] == goal.drives["theta1"]


def test_the_follower_knows_rest_motion_and_a_foreign_robot():
    arm = ArmFollower()
    assert resting_pose(arm, DRIVES, 1e-3) is None  # no joint state yet
    names = [*DRIVES, "phi_1"]
    assert arm.update(names, [*ELSEWHERE, 0.01], [0.0] * 7) is None
    assert np.allclose(resting_pose(arm, DRIVES, 1e-3), ELSEWHERE)
    arm.update(names, [*ELSEWHERE, 0.01], [0.0, 0.3, 0, 0, 0, 0, 5.0])  # a flexible rate: ignored
    with pytest.raises(ArmMovingError, match="theta2 at 0.3"):
        resting_pose(arm, DRIVES, 1e-3)
    assert "said once" in arm.update(names, [1.0], [])
    assert arm.update(names, [math.nan] * 7, []) is None  # skipped, not said again
    with pytest.raises(ConfigError, match=r"lack the drive\(s\) \['q7'\]"):
        arm.pose([*DRIVES, "q7"])
    still = ArmPose(ELSEWHERE, np.zeros(6))
    model = build_model(paper_config().with_flexible(n=1))
    traj = plan(model, paper_motion(), replace(PRESETS["paper"], max_evaluations=3)).trajectory
    assert "theta1 90 deg from the plan's start" in start_reason(still, traj, DRIVES, (), 0.5, 1e-3)
    at_start = ArmPose(traj.positions[0] + math.radians(0.4), np.zeros(6))
    assert start_reason(at_start, traj, DRIVES, (), 0.5, 1e-3) is None
    assert start_reason(None, traj, DRIVES, (), 0.5, 1e-3) is None
