"""Where the arm is and where a request's plan starts from; no ROS here.

The planner node follows the arm's joint states (:class:`ArmFollower`, fed from
``sensor_msgs/JointState`` by the node) and plans every request from there, as MoveIt and every
controller stack do (a trajectory that starts elsewhere makes the drives jump, and a controller
refuses it):

* **approach** (``~/replan``, the start plan, a new plan on ``~/execute``, tasks, filter mode):
  the motion as written, preceded by an approach from the arm's rest pose to the motion's start
  (:func:`approach_settings`: ``PlanSettings.approach_from``, the approach long enough for the
  move within the drive limits). The paper's natural spline plans no approach: such a request
  is refused with the reason and the fix.
* **re-anchored** (``~/goal``: goals are ends, not starts): every drive starts at the arm's pose
  and ends where the goal says (:func:`reanchor`).

When the arm is already at the motion's start (within :data:`POSE_TOLERANCE`) the plan is the
one of the file, unchanged. A request while a drive moves faster than ``rest_velocity`` is
refused with the reason (:func:`moving_reason`): a plan from a moving arm would start from a
pose the arm has left. Before the first joint state the plans start at the motion's start (the
node says so once).
"""

from __future__ import annotations

import math
import threading
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from flexarm_ros.description.motion import DriveSpec, Motion
from flexarm_ros.errors import ConfigError
from flexarm_ros.nodes.motions import motion_label
from flexarm_ros.planner.problem import Reference, nominal_drives
from flexarm_ros.planner.settings import PlanSettings
from flexarm_ros.trajectory import JointTrajectory, Limits

POSE_TOLERANCE = 1e-4
"""rad (m for a prismatic drive): a drive this close to the motion's start is there."""

REST_VELOCITY = 1e-3
"""rad/s (m/s): default of the fastest drive rate at which the arm counts as resting."""

LIMIT_SHARE = 0.8
"""Share of the drive limits the nominal approach may use (the corrections need the rest)."""

QUINTIC_PEAK_RATE = 15.0 / 8.0
"""Peak rate of the quintic 10 u^3 - 15 u^4 + 6 u^5 per unit move and time."""

QUINTIC_PEAK_ACCELERATION = 10.0 / math.sqrt(3.0)
"""Peak acceleration of that quintic per unit move and time squared."""


class ArmMovingError(ConfigError):
    """A request arrived while the arm moves."""


@dataclass(frozen=True)
class ArmPose:
    """The drives' positions (rad; m prismatic) and rates in the model's drive order."""

    positions: np.ndarray
    velocities: np.ndarray


class ArmFollower:
    """The latest joint state of the arm (thread-safe: the executor writes, request handlers
    and the worker read); :meth:`pose` picks a robot's drives from it."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._latest: tuple[dict[str, int], np.ndarray, np.ndarray] | None = None
        self._complained = False

    def update(self, names: Sequence[str], positions: Sequence[float],
               velocities: Sequence[float]) -> str | None:
        """Take one joint state (an empty ``velocities`` means unknown rates, taken as zero).
        Returns a warning, once, for a state whose lengths disagree or that holds a non-finite
        value; such states are skipped."""
        q = np.asarray(positions, dtype=float)
        v = np.asarray(velocities, dtype=float) if len(velocities) else np.zeros_like(q)
        problem = None
        if len(q) != len(names) or len(v) != len(names):
            problem = (f"has {len(names)} names, {len(positions)} positions and "
                       f"{len(velocities)} velocities")
        elif not (np.isfinite(q).all() and np.isfinite(v).all()):
            problem = "holds a non-finite position or velocity"
        if problem is not None:
            if self._complained:
                return None
            self._complained = True
            return f"joint state {problem}: ignored (said once)"
        with self._lock:
            self._latest = ({n: k for k, n in enumerate(names)}, q, v)
        return None

    def pose(self, drives: Sequence[str]) -> ArmPose | None:
        """The drives' latest pose in the order of ``drives``; None before the first joint
        state; ConfigError if the joint states lack one of them."""
        with self._lock:
            latest = self._latest
        if latest is None:
            return None
        index, q, v = latest
        missing = [d for d in drives if d not in index]
        if missing:
            raise ConfigError(f"joint_states_topic: the joint states lack the drive(s) {missing} "
                              "of this robot; name the robot's state topic, or '' to plan from "
                              "the motion's start")
        cols = [index[d] for d in drives]
        return ArmPose(q[cols], v[cols])


def moving_reason(pose: ArmPose, drives: Sequence[str], rest_velocity: float) -> str | None:
    """Why the arm at ``pose`` is not at rest (its fastest drive and rate), or None."""
    k = int(np.argmax(np.abs(pose.velocities)))
    rate = float(abs(pose.velocities[k]))
    if rate <= rest_velocity:
        return None
    return (f"the arm is moving ({drives[k]} at {rate:.3g} /s > rest_velocity "
            f"{rest_velocity:g}); send the request again when it rests")


def resting_pose(follower: ArmFollower, drives: Sequence[str], rest_velocity: float,
                 ) -> np.ndarray | None:
    """The positions of ``drives`` to plan from: the arm's (raises :class:`ArmMovingError`
    while it moves), or None before the first joint state (plan from the motion's start)."""
    pose = follower.pose(drives)
    if pose is None:
        return None
    reason = moving_reason(pose, drives, rest_velocity)
    if reason is not None:
        raise ArmMovingError(reason)
    return pose.positions.copy()


def start_reason(pose: ArmPose | None, trajectory: JointTrajectory, drives: Sequence[str],
                 prismatic: Sequence[str], tolerance_deg: float, rest_velocity: float,
                 ) -> str | None:
    """Why ``trajectory`` should not start now from the arm at ``pose`` (it moves, or a drive
    is farther than ``tolerance_deg`` -- mm for a prismatic drive -- from its first point), or
    None (also without a pose: nothing to say)."""
    if pose is None:
        return None
    reason = moving_reason(pose, drives, rest_velocity)
    if reason is not None:
        return reason
    first = trajectory.reordered(tuple(drives)).positions[0]
    tol = np.array([tolerance_deg * 1e-3 if d in prismatic else math.radians(tolerance_deg)
                    for d in drives])
    if np.all(np.abs(pose.positions - first) <= tol):
        return None
    return f"the arm rests {_away(pose.positions, first, drives, prismatic, 'plan')}"


def start_of(motion: Motion | Reference, drives: Sequence[str]) -> np.ndarray:
    """The nominal drive positions at the motion's (or reference's) start, drive order."""
    return nominal_drives(motion, np.zeros(1), tuple(drives))[0][0]


def _away(pose: np.ndarray, start: np.ndarray, drives: Sequence[str],
          prismatic: Sequence[str], what: str = "motion") -> str:
    """The drive farthest from the start, for a reason ("theta1 90 deg from the motion's
    start")."""
    k = int(np.argmax(np.abs(pose - start)))
    d = float(pose[k] - start[k])
    amount = f"{d:.4g} m" if drives[k] in prismatic else f"{math.degrees(d):.4g} deg"
    return f"{drives[k]} {amount} from the {what}'s start"


def approach_time(delta: np.ndarray, limits: Limits, drives: Sequence[str], base: float) -> float:
    """Seconds of an approach moving the drives by ``delta`` (the quintic of
    :func:`flexarm_ros.planner.problem.approach_offset`) within :data:`LIMIT_SHARE` of the drive
    ``limits``: at least ``base``, rounded up to 0.1 s."""
    vel, acc = limits.per_drive(tuple(drives))
    d = np.abs(np.asarray(delta, dtype=float))
    need = [base]
    with np.errstate(divide="ignore", invalid="ignore"):
        need += list(np.nan_to_num(QUINTIC_PEAK_RATE * d / (LIMIT_SHARE * vel)))
        need += list(np.sqrt(np.nan_to_num(QUINTIC_PEAK_ACCELERATION * d / (LIMIT_SHARE * acc))))
    return math.ceil(max(need) * 10 - 1e-9) / 10


def approach_settings(settings: PlanSettings, start: np.ndarray, pose: np.ndarray | None,
                      drives: Sequence[str], prismatic: Sequence[str] = ()) -> PlanSettings:
    """``settings`` for a plan whose motion starts at ``start`` from an arm resting at
    ``pose``: unchanged if there is no pose or it is the start (within
    :data:`POSE_TOLERANCE`), else with ``approach_from`` = the pose and an approach long enough
    (:func:`approach_time`). Raises ConfigError if the formulation plans no approach."""
    if pose is None or np.all(np.abs(pose - start) <= POSE_TOLERANCE):
        return settings
    if settings.boundary != "rest":
        raise ConfigError(
            f"the arm rests {_away(pose, start, drives, prismatic)}, and the paper's natural "
            "spline (boundary 'natural', preset 'paper') plans no approach: use preset 'full', "
            "or send the motion as a ~/goal (it then starts where the arm is)")
    ta = approach_time(pose - start, settings.limits, drives, settings.approach_time)
    return replace(settings, approach_time=ta, approach_from=tuple(float(v) for v in pose))


def reanchor(motion: Motion, pose: np.ndarray | None, drives: Sequence[str], label: str = "",
             ) -> tuple[Motion, str]:
    """The goal ``motion`` from where the arm rests, and its ``label`` (a new one if the goal
    moved): every drive starts at ``pose`` and ends where the goal says (a held drive moves
    there with the law of the goal's moving drives, cycloidal if none, over the motion time).
    Unchanged without a pose. Raises ConfigError for a ``table`` drive that starts elsewhere
    (moving its samples would move its end) and for a goal the arm is already at."""
    if pose is None:
        return motion, label
    laws = Counter(s.law for s in motion.drives.values() if s.law not in ("constant", "table"))
    law = laws.most_common(1)[0][0] if laws else "cycloidal"
    out: dict[str, DriveSpec] = {}
    for name, q in zip(drives, pose):
        spec = motion.drives.get(name)
        if spec is None:
            continue
        here = float(q)
        if spec.law == "table":
            if abs(spec.samples[0][1] - here) > POSE_TOLERANCE:
                raise ConfigError(f"goal.drives.{name}: a table starts at its first sample; the "
                                  "arm rests elsewhere: start the table at the arm's pose")
            out[name] = spec
        elif spec.law == "constant":
            out[name] = (replace(spec, start=here) if abs(spec.start - here) <= POSE_TOLERANCE
                         else DriveSpec(law=law, start=here, end=spec.start))
        else:
            out[name] = replace(spec, start=here)
    anchored = replace(motion, drives={**motion.drives, **out})
    if not any(_moves(s) for s in anchored.drives.values()):
        raise ConfigError(f"goal: the arm is already there (every drive within {POSE_TOLERANCE:g} "
                          "of the goal's end): nothing to plan")
    if all(abs(a.start - b.start) <= POSE_TOLERANCE
           for a, b in zip(anchored.drives.values(), motion.drives.values())):
        return motion, label
    return anchored, f"from the arm's pose: {motion_label(None, anchored)}"


def _moves(spec: DriveSpec) -> bool:
    """Whether a drive function moves at all."""
    if spec.law in ("table", "spin_up"):
        return True
    return spec.end is not None and abs(spec.end - spec.start) > POSE_TOLERANCE
