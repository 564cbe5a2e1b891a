"""Every preset's published trajectory is accepted and executed by joint_trajectory_controller.

The oracle below re-implements, independently of the package, the rules of ros2_controllers'
joint_trajectory_controller (JTC), Jazzy branch, read from its source:

* ``joint_trajectory_controller/src/joint_trajectory_controller.cpp``,
  ``JointTrajectoryController::validate_trajectory_msg`` (with
  ``validate_trajectory_point_field``): partial goals, joint names, non-empty points, zero
  velocity of the last point within ``std::numeric_limits<float>::epsilon()`` unless
  ``allow_nonzero_velocity_at_trajectory_end``, strictly increasing ``time_from_start``, field
  sizes (positions required unless ``allow_integration_in_goal_trajectories``; velocities and
  accelerations empty or one per joint), and "Trajectories with effort fields are only supported
  for controllers using the 'effort' command interface" (``has_effort_command_interface_``,
  set in ``on_configure`` from ``command_interfaces``).
* ``joint_trajectory_controller/include/joint_trajectory_controller/validate_jtc_parameters.hpp``,
  ``command_interface_type_combinations``: the valid ``command_interfaces``.
* ``joint_trajectory_controller/src/joint_trajectory_controller_parameters.yaml``: the defaults
  (``allow_partial_joints_goal``, ``allow_nonzero_velocity_at_trajectory_end`` and
  ``allow_integration_in_goal_trajectories`` all false).
* ``joint_trajectory_controller/src/trajectory.cpp``: ``Trajectory::set_point_before_trajectory_msg``
  (the state before the message: the current command, velocities and accelerations zero-filled)
  and ``Trajectory::sample`` (with header.stamp 0 the trajectory starts at the first sample; a
  first point at ``time_from_start`` 0 is commanded at once, so its velocity and acceleration
  must be those of the arm at rest or the command jumps; after the last point the controller
  keeps commanding that point, velocities and accelerations included, so they must be zero).

The message is the one the package publishes (``flexarm_ros.nodes.messages.trajectory_to_msg``);
without effort for the position / position+velocity(+acceleration) configurations (what goes to
the controller), with effort for the effort configurations.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from flexarm_ros.description.motion import DRIVES, paper_motion
from flexarm_ros.description.spec import paper_config
from flexarm_ros.model import build_model
from flexarm_ros.nodes.messages import trajectory_to_msg
from flexarm_ros.planner import PRESETS, plan

FLT_EPSILON = float(np.finfo(np.float32).eps)  # std::numeric_limits<float>::epsilon()
NS = 1_000_000_000

CONFIGURATIONS = {
    "position": ["position"],
    "position+velocity": ["position", "velocity"],
    "position+velocity+acceleration": ["position", "velocity", "acceleration"],
    "effort": ["effort"],
    "position+effort": ["position", "effort"],
}


def command_interface_type_combinations(interfaces: list[str]) -> str | None:
    """validate_jtc_parameters.hpp: effort alone or with position; velocity alone or with
    position; acceleration only with position or velocity. None if valid, else the reason."""
    if not interfaces or len(set(interfaces)) != len(interfaces) or not set(interfaces) <= {
            "position", "velocity", "acceleration", "effort"}:
        return "command_interfaces: unique, non-empty subset of position/velocity/acceleration/effort"
    if "velocity" in interfaces and len(interfaces) > 1 and "position" not in interfaces:
        return "'velocity' command interface can be used either alone or with 'position'"
    if "acceleration" in interfaces and "velocity" not in interfaces and "position" not in interfaces:
        return "'acceleration' needs 'velocity' and 'position'"
    if "effort" in interfaces and not (len(interfaces) == 1 or (
            len(interfaces) == 2 and "position" in interfaces)):
        return "'effort' command interface has to be used alone or with a 'position' interface"
    return None


def _ns(d) -> int:
    return d.sec * NS + d.nanosec


def validate_trajectory_msg(msg, joints: list[str], command_interfaces: list[str], *,
                            allow_partial_joints_goal: bool = False,
                            allow_nonzero_velocity_at_trajectory_end: bool = False,
                            allow_integration_in_goal_trajectories: bool = False) -> str | None:
    """JointTrajectoryController::validate_trajectory_msg (Jazzy), header.stamp 0 ("start now").
    None if JTC accepts the message, else the reason it logs."""
    if not allow_partial_joints_goal and len(msg.joint_names) != len(joints):
        return "Joints on incoming trajectory don't match the controller joints."
    if not msg.joint_names:
        return "Empty joint names on incoming trajectory."
    if not msg.points:
        return "Empty trajectory received."
    for name in msg.joint_names:
        if name not in joints:
            return f"Incoming joint {name} doesn't match the controller's joints."
    if not allow_nonzero_velocity_at_trajectory_end:
        for i, v in enumerate(msg.points[-1].velocities):
            if abs(v) > FLT_EPSILON:
                return (f"Velocity of last trajectory point of joint {msg.joint_names[i]} "
                        f"is not zero: {v:.15f}")
    if (msg.header.stamp.sec, msg.header.stamp.nanosec) != (0, 0):
        return "oracle: only header.stamp 0 (start on receipt) is modelled"
    has_effort = "effort" in command_interfaces
    n = len(msg.joint_names)
    previous = 0
    for i, p in enumerate(msg.points):
        t = _ns(p.time_from_start)
        if i > 0 and t <= previous:
            return f"Time between points {i - 1} and {i} is not strictly increasing"
        previous = t
        fields = {"positions": p.positions, "velocities": p.velocities,
                  "accelerations": p.accelerations}
        if allow_integration_in_goal_trajectories:
            if all(len(f) == 0 for f in fields.values()):
                return "The given trajectory has no position, velocity, or acceleration points."
            bad = [k for k, f in fields.items() if len(f) and len(f) != n]
        else:
            bad = [k for k, f in fields.items()
                   if len(f) != n and not (k != "positions" and len(f) == 0)]
        if bad:
            return f"Mismatch between joint_names size ({n}) and {bad[0]} at point #{i}."
        if not has_effort and len(p.effort):
            return ("Trajectories with effort fields are only supported for controllers using "
                    "the 'effort' command interface.")
    return None


def execution_from_rest(msg) -> str | None:
    """trajectory.cpp, Trajectory::set_point_before_trajectory_msg and Trajectory::sample: with
    the arm at rest (the state before the message has zero velocity and acceleration) and
    header.stamp 0, a first point at time 0 is commanded at once and the last point is held
    afterwards. None if the command neither jumps at the start nor keeps moving after the end."""
    first, last = msg.points[0], msg.points[-1]
    if _ns(first.time_from_start) != 0:
        return "oracle: the package's trajectories start at time 0"
    for name, point in (("first", first), ("last", last)):
        for field in ("velocities", "accelerations"):
            values = np.asarray(getattr(point, field), dtype=float)
            if values.size and np.abs(values).max() > FLT_EPSILON:
                j = int(np.argmax(np.abs(values)))
                return (f"{field} of the {name} point, joint {msg.joint_names[j]}: "
                        f"{values[j]:.3g} (the command would jump / keep moving)")
    return None


def controller_message(traj, interfaces: list[str]):
    """What goes to a JTC with these command interfaces: the package's message, with the
    feedforward efforts only for the effort interface."""
    msg = trajectory_to_msg(traj)
    if "effort" not in interfaces:
        for p in msg.points:
            p.effort = []
    return msg


@pytest.fixture(scope="module")
def published():
    """Every preset's published trajectory for the paper's 90-degree motion (n = 5), with the
    searches cut short: the end conditions do not depend on how far the optimiser got."""
    model = build_model(paper_config())
    out = {}
    for name, settings in PRESETS.items():
        settings = replace(settings, max_evaluations=2 * (settings.knots * len(settings.drives) + 1))
        out[name] = plan(model, paper_motion(90), settings).trajectory
    return out


@pytest.mark.parametrize("config", sorted(CONFIGURATIONS))
@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_every_preset_is_accepted_and_executed_from_rest_by_every_jtc_configuration(
        published, preset, config):
    interfaces = CONFIGURATIONS[config]
    assert command_interface_type_combinations(interfaces) is None
    msg = controller_message(published[preset], interfaces)
    assert validate_trajectory_msg(msg, list(DRIVES), interfaces) is None
    assert execution_from_rest(msg) is None
    if "effort" in interfaces:
        assert all(len(p.effort) == len(DRIVES) for p in msg.points)
        assert max(abs(p.effort[1]) for p in msg.points) > 10  # the feedforward moments


def test_the_oracle_rejects_what_jtc_rejects(published):
    """The rules above can fail: messages JTC refuses are refused by the oracle too."""
    traj = published["full"]
    with_effort = trajectory_to_msg(traj)
    assert "effort" in validate_trajectory_msg(with_effort, list(DRIVES), ["position"])
    assert validate_trajectory_msg(with_effort, list(DRIVES), ["position", "effort"]) is None
    moving = controller_message(traj, ["position"])
    moving.points[-1].velocities[1] = 0.0035  # the paper preset's end before the blend
    assert "not zero" in validate_trajectory_msg(moving, list(DRIVES), ["position"])
    assert validate_trajectory_msg(moving, list(DRIVES), ["position"],
                                   allow_nonzero_velocity_at_trajectory_end=True) is None
    jump = controller_message(traj, ["position"])
    jump.points[0].accelerations[2] = 0.85  # the full preset's start before the quintic spline
    assert "accelerations of the first point" in execution_from_rest(jump)
    late = controller_message(traj, ["position"])
    late.points[2].time_from_start = late.points[1].time_from_start
    assert "strictly increasing" in validate_trajectory_msg(late, list(DRIVES), ["position"])
    partial = controller_message(traj, ["position"])
    partial.joint_names = partial.joint_names[:5]
    assert "don't match" in validate_trajectory_msg(partial, list(DRIVES), ["position"])
    assert command_interface_type_combinations(["velocity", "effort"]) is not None
    assert command_interface_type_combinations(["effort", "velocity", "position"]) is not None
