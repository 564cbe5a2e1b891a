"""Tasks defined in space (``config/tasks/*.yaml``): PTP, LIN and CIRC motions of P, as the Pilz
industrial motion planner (MoveIt) names them, turned into a timed rigid-arm reference.

A task starts from a pose at rest (drive angles, or a position of P solved by inverse kinematics)
and runs a list of motion commands, each from rest to rest (a Pilz sequence with blend radius 0):

* ``PTP``: point to point in joint space. All drives start and stop together (fully
  synchronised, Pilz's PTP): theta(s) = theta_0 + s (theta_goal - theta_0), s in [0, 1], with one
  time law on s limited by the tightest drive. P follows whatever curve the rigid arm makes.
* ``LIN``: P on the straight line from the current position to the goal.
* ``CIRC``: P on a circular arc to the goal, given by an ``interim`` point on the arc or by the
  arc's ``center`` (the shorter arc; start and goal must be equidistant from it, as Pilz checks).

Goals are positions of P in the base frame {0} (m), optionally with the ``orientation`` of P's
frame as a quaternion [x, y, z, w] (then the orientation is interpolated by slerp along LIN/CIRC, as
Pilz does); or, for PTP, drive positions (degrees; m for a prismatic drive). Without an
orientation, on a robot whose spec's redundancy rule is a tool axis, the tool axis keeps its start
direction (from a position start: the rule's, e.g. the paper arm's link 4 straight down); the rest
of the redundancy as the spec declares it (``planning``; :mod:`flexarm_ros.planner.ik`).

Time law (:class:`TimeLaw`) on the path parameter s (arc length for LIN/CIRC, the fraction of the
joint move for PTP): ``trapezoidal`` (Pilz's: constant acceleration, cruise, constant braking;
time-optimal under the limits, or with a given ``duration`` accelerating for a quarter of it, as
the drive law of the same name) or ``cycloidal`` (the paper's fig. 4 law: zero acceleration at
both ends, gentler on the flexible link). Limits, all checked at every sample: Cartesian
``max_trans_vel``/``max_trans_acc`` of P (Pilz's cartesian_limits, times the velocity/acceleration
scaling factors) and the drive limits ``max_velocity``/``max_acceleration`` (rad/s, rad/s^2,
Pilz's joint_limits). A law that would exceed the drive limits is stretched in time (uniformly,
which scales rates by 1/k and accelerations by 1/k^2); a task with a fixed ``duration`` that
cannot keep the limits is refused with the duration it would need.

Every bad task is refused with :class:`TaskError`, one line naming the field and the fix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, Slerp

from flexarm_ros.description.fields import Fields, read_yaml
from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.planner import ik
from flexarm_ros.planner.problem import Reference
from flexarm_ros.planner.task_laws import PROFILES, Arc, TaskError, TimeLaw, circle, time_law

__all__ = ["PROFILES", "TYPES", "Arc", "Command", "Goal", "Task", "TaskError", "TaskReference",
           "TimeLaw", "build_reference", "circle", "load_task", "parse_task", "task_from_points",
           "time_law"]

TYPES = ("PTP", "LIN", "CIRC")
NODE_SPACING = 0.01
"""m between the IK solutions along a LIN/CIRC, interpolated by a cubic spline in s."""


# --------------------------------------------------------------------------------------------
# Task description
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Goal:
    """Where a motion ends: a position of P (m, {0}) with an optional orientation of P's body
    (quaternion x, y, z, w), or drive positions as the file gives them (degrees; metres for a
    prismatic drive; for PTP), converted for the robot by :func:`build_reference`."""

    position: np.ndarray | None = None
    orientation: np.ndarray | None = None
    joints: dict[str, float] | None = None


@dataclass(frozen=True)
class Command:
    """One motion command, from rest to rest."""

    type: str
    goal: Goal
    interim: np.ndarray | None = None
    center: np.ndarray | None = None
    duration: float | None = None
    profile: str = "trapezoidal"
    velocity_scaling: float = 1.0
    acceleration_scaling: float = 1.0


@dataclass(frozen=True)
class Task:
    """A start pose at rest, the motion commands, the hold after them and the limits."""

    start: Goal
    commands: tuple[Command, ...]
    hold: float = 2.0
    max_trans_vel: float = math.inf
    max_trans_acc: float = math.inf
    max_velocity: float = math.inf
    max_acceleration: float = math.inf
    joint_limits: dict[str, tuple[float, float]] = field(default_factory=dict)
    description: str = ""
    orientations_if_possible: bool = False  # dropped on a robot that cannot turn P's frame
    minimise_time: float | None = None  # m: the residual bound of the shortest motion (issue 22)
    path_error_bound: float | None = None  # m: of the shortest LIN/CIRC (planner/cycle_path.py)


MAX_POSITION_M = 1e3
"""Largest coordinate of a position in a task (m, {0}): far beyond any arm's reach (a goal out
of reach is refused by the inverse kinematics), and small enough that a path's length and its
node count stay finite (1e308 made the length infinite: "cannot convert float infinity")."""


MAX_MOTIONS, MAX_TASK_SECONDS = 100, 1e4  # commands; s of a command or hold (memory: budget.py)


def _array(values: tuple[float, ...] | None) -> np.ndarray | None:
    return None if values is None else np.array(values, float)


def _position(f: Fields, key: str) -> np.ndarray | None:
    """The position ``key`` of ``f`` (3 finite numbers, m), each within :data:`MAX_POSITION_M`."""
    v = _array(f.numbers(key, 3))
    if v is not None and np.max(np.abs(v)) > MAX_POSITION_M:
        raise TaskError(f"{f.path}.{key}: {v.tolist()} has a coordinate beyond "
                        f"{MAX_POSITION_M:g} m; give a position of P (m, base frame) within "
                        "the robot's reach")
    return v


def _goal(data: Any, path: str) -> Goal:
    f = Fields(data, path, ("position", "orientation", "joints_deg"))
    pos, quat = _position(f, "position"), _array(f.numbers("orientation", 4))
    joints = f.data.get("joints_deg")
    if quat is not None:
        if np.linalg.norm(quat) < 1e-9:
            raise TaskError(f"{path}.orientation: a zero quaternion; give [x, y, z, w] of norm 1")
        quat = quat / np.linalg.norm(quat)
    if joints is not None:
        j = Fields(joints, path + ".joints_deg", None)
        if pos is not None:
            raise TaskError(f"{path}: give either position or joints_deg, not both")
        return Goal(joints={k: j.number(k) for k in j.data})
    if pos is None:
        raise TaskError(f"{path}: give position: [x, y, z] (m, base frame) or joints_deg")
    return Goal(position=pos, orientation=quat)


def parse_task(data: Any, where: str = "task") -> Task:
    """A :class:`Task` from a mapping as found in ``config/tasks/*.yaml``."""
    f = Fields(data, where, ("description", "start", "motions", "hold", "cartesian_limits",
                           "drive_limits", "joint_limits_deg", "minimise_time"))
    if "start" not in f.data:
        raise TaskError(f"{where}.start: missing; give position: [x, y, z] or joints_deg")
    start = _goal(f.data["start"], where + ".start")
    cl = Fields(f.data.get("cartesian_limits", {}), where + ".cartesian_limits",
              ("max_trans_vel", "max_trans_acc"))
    dl = Fields(f.data.get("drive_limits", {}), where + ".drive_limits",
              ("max_velocity", "max_acceleration"))
    limits_deg = f.data.get("joint_limits_deg", {})
    jl = Fields(limits_deg, where + ".joint_limits_deg", None)
    joint_limits = {}
    for name in jl.data:
        lo_hi = jl.numbers(name, 2)
        if not lo_hi[0] < lo_hi[1]:
            raise TaskError(f"{where}.joint_limits_deg.{name}: {list(lo_hi)} needs lower < upper")
        joint_limits[name] = (lo_hi[0], lo_hi[1])  # degrees (m), as in the file
    motions = f.data.get("motions")
    if not isinstance(motions, list) or not motions:
        raise TaskError(f"{where}.motions: give a non-empty list of PTP/LIN/CIRC commands")
    if len(motions) > MAX_MOTIONS:
        raise TaskError(f"{where}.motions: {len(motions)} commands exceed {MAX_MOTIONS}")
    commands = []
    for i, m in enumerate(motions):
        p = f"{where}.motions[{i}]"
        c = Fields(m, p, ("type", "goal", "interim", "center", "duration", "profile",
                        "velocity_scaling", "acceleration_scaling"))
        kind = c.data.get("type")
        if kind not in TYPES:
            raise TaskError(f"{p}.type: {kind!r} is not one of {list(TYPES)}")
        if "goal" not in c.data:
            raise TaskError(f"{p}.goal: missing; give position: [x, y, z] (m) or joints_deg")
        goal = _goal(c.data["goal"], p + ".goal")
        interim, center = _position(c, "interim"), _position(c, "center")
        if kind == "CIRC" and (interim is None) == (center is None):
            raise TaskError(f"{p}: a CIRC needs exactly one of interim: [x, y, z] or center")
        if kind != "CIRC" and (interim is not None or center is not None):
            raise TaskError(f"{p}: interim/center belong to CIRC, not {kind}")
        if kind != "PTP" and goal.joints is not None:
            raise TaskError(f"{p}.goal: a {kind} goal is a position of P, not joints_deg")
        profile = c.data.get("profile", "trapezoidal")
        if profile not in PROFILES:
            raise TaskError(f"{p}.profile: {profile!r} is not one of {list(PROFILES)}")
        scaling = {}
        for key in ("velocity_scaling", "acceleration_scaling"):
            s = c.number(key, 1.0)
            if not 0 < s <= 1:
                raise TaskError(f"{p}.{key}: {s!r} must lie in (0, 1] (a Pilz scaling factor)")
            scaling[key] = s
        commands.append(Command(kind, goal, interim, center,
                                c.optional_number("duration", positive=True), profile, **scaling))
    inf, hold = math.inf, f.number("hold", 2.0, nonneg=True)
    for value, key in [(hold, "hold")] + [(c.duration, f"motions[{i}].duration")
                                          for i, c in enumerate(commands)]:
        if value is not None and value > MAX_TASK_SECONDS:
            raise TaskError(f"{where}.{key}: {value:g} s exceeds {MAX_TASK_SECONDS:g} s")
    residual_bound, path_error_bound = _minimise_time(f.data.get("minimise_time"), where,
                                                      commands)
    return Task(start=start, commands=tuple(commands), hold=hold,
                minimise_time=residual_bound, path_error_bound=path_error_bound,
                max_trans_vel=cl.number("max_trans_vel", inf, positive=True),
                max_trans_acc=cl.number("max_trans_acc", inf, positive=True),
                max_velocity=dl.number("max_velocity", inf, positive=True),
                max_acceleration=dl.number("max_acceleration", inf, positive=True),
                joint_limits=joint_limits, description=str(f.data.get("description", "")))


def _minimise_time(value: Any, where: str, commands: list[Command],
                   ) -> tuple[float | None, float | None]:
    """The task option ``minimise_time`` (issue 22): ``true`` (the residual bound 0.1 mm), a
    mapping ``{residual_bound: r, path_error_bound: e}`` (m; e for a LIN/CIRC only, default
    1 mm), or absent/``false``: (the residual bound, the path error bound) of the shortest
    motion, for a task of one PTP, LIN or CIRC (its own duration is then ignored; a PTP's time
    law too). Returns (None, None) without the option."""
    from flexarm_ros.planner.cycle_answer import DEFAULT_RESIDUAL_BOUND
    from flexarm_ros.planner.cycle_path import DEFAULT_PATH_ERROR_BOUND

    key = f"{where}.minimise_time"
    if value is None or value is False:
        return None, None
    if len(commands) != 1:
        raise TaskError(f"{key}: the shortest motion is planned for a task of one command, not "
                        f"{[c.type for c in commands]}; split the task or drop minimise_time")
    path = commands[0].type != "PTP"
    if value is True:
        return DEFAULT_RESIDUAL_BOUND, DEFAULT_PATH_ERROR_BOUND if path else None
    f = Fields(value, key, ("residual_bound", "path_error_bound"))
    bound = f.number("residual_bound", DEFAULT_RESIDUAL_BOUND, positive=True)
    if not path and "path_error_bound" in f.data:
        raise TaskError(f"{key}.path_error_bound: a PTP has no path to keep; drop it (it "
                        "bounds a LIN or CIRC)")
    return bound, (f.number("path_error_bound", DEFAULT_PATH_ERROR_BOUND, positive=True)
                   if path else None)


def load_task(path: str | Path) -> Task:
    """Read and check a task YAML file."""
    return parse_task(read_yaml(path, "task file"), where=f"task({Path(path).name})")


# --------------------------------------------------------------------------------------------
# The timed reference
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Segment:
    """One command made concrete: the drives theta(s) as a spline in s, the path of P x(s) (None:
    the rigid arm's, for PTP), the time law, and when it starts."""

    command: Command
    t0: float
    law: TimeLaw
    theta: CubicSpline
    path: Any  # callable s -> (K, 3), or None


@dataclass
class TaskReference:
    """A task as a timed rigid-arm reference: :meth:`reference` for the planner, and the data."""

    model: RfeModel
    task: Task
    segments: list[Segment]
    start: np.ndarray  # drive angles at the start (rad)

    @property
    def duration(self) -> float:
        last = self.segments[-1]
        return last.t0 + last.law.duration

    @property
    def end(self) -> np.ndarray:
        last = self.segments[-1]
        return last.theta(last.law.length)

    def _locate(self, t: np.ndarray) -> np.ndarray:
        starts = np.array([s.t0 for s in self.segments])
        return np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.segments) - 1)

    def drives(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """theta, theta', theta'' (K, 6) at the times ``t``: theta(s(t)) and the chain rule
        theta' = theta_s s', theta'' = theta_ss s'^2 + theta_s s''. At rest outside."""
        t = np.asarray(t, float)
        out = [np.zeros((t.size, len(self.start))) for _ in range(3)]
        out[0][:] = self.start
        which = self._locate(t)
        for k, seg in enumerate(self.segments):
            m = (which == k) & (t >= seg.t0)
            if not m.any():
                continue
            s, sd, sdd = seg.law(t[m] - seg.t0)
            d1 = seg.theta(s, 1)
            out[0][m] = seg.theta(s)
            out[1][m] = d1 * sd[:, None]
            out[2][m] = seg.theta(s, 2) * sd[:, None] ** 2 + d1 * sdd[:, None]
        return out[0], out[1], out[2]

    def path(self, t: np.ndarray) -> np.ndarray:
        """The desired position of P (K, 3) at the times ``t``: on the line or arc, or for PTP
        the rigid arm's P at the reference angles."""
        t = np.asarray(t, float)
        P = np.zeros((t.size, 3))
        which = self._locate(t)
        for k, seg in enumerate(self.segments):
            m = which == k
            if not m.any():
                continue
            s, _, _ = seg.law(t[m] - seg.t0)
            P[m] = (ik.forward_path(self.model, seg.theta(s)) if seg.path is None
                    else seg.path(s))
        return P

    def reference(self) -> Reference:
        """The planner's view (:class:`flexarm_ros.planner.problem.Reference`)."""
        return Reference(self.duration, self.drives, self.path)


def _limits(model: RfeModel, task: Task) -> np.ndarray:
    lim = ik.default_joint_limits(model)
    names = ik.drive_names(model)
    _known(names, task.joint_limits, "task.joint_limits_deg")
    for name, lo_hi in task.joint_limits.items():
        lim[names.index(name)] = _si(model, name, np.array(lo_hi))
    return lim


def _si(model: RfeModel, name: str, value: Any) -> Any:
    """A drive position from a task file (degrees; metres for a prismatic drive) in SI."""
    return value if name in model.prismatic_drives else np.radians(value)


def _known(names: tuple[str, ...], given: dict, where: str) -> None:
    unknown = sorted(set(given) - set(names))
    if unknown:
        raise TaskError(f"{where}: {unknown} are not drives of the robot; its drives are "
                        f"{list(names)}")


def _drive_peaks(seg_theta: CubicSpline, law: TimeLaw, step: float = 1e-3,
                 ) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0.0, law.duration, max(3, int(math.ceil(law.duration / step)) + 1))
    s, sd, sdd = law(t)
    d1 = seg_theta(s, 1)
    vel = np.abs(d1 * sd[:, None]).max(axis=0)
    acc = np.abs(seg_theta(s, 2) * sd[:, None] ** 2 + d1 * sdd[:, None]).max(axis=0)
    return vel, acc


def build_reference(model: RfeModel, task: Task) -> TaskReference:
    """Inverse kinematics along every command and its time law: the timed rigid-arm reference.

    Raises :class:`TaskError` for an unreachable point (with the distance), a zero-length LIN,
    collinear CIRC points, or limits a fixed duration cannot keep.
    """
    lim = _limits(model, task)
    names = ik.drive_names(model)
    if task.orientations_if_possible and ik.freedom(model, lim).orientation < 6:
        task = _without_orientations(task)

    def solve(x: np.ndarray, theta0: np.ndarray | None, rot: np.ndarray | None,
              axis: np.ndarray | None, where: str) -> np.ndarray:
        try:
            return ik.solve(model, x, theta0=theta0, rotation=rot, axis=axis, limits=lim)
        except ik.UnreachableError as exc:
            raise TaskError(f"{where}: {exc}") from None

    # the start pose
    if task.start.joints is not None:
        theta = np.zeros(len(names))  # drives not named start at 0, as in motion files
        _known(names, task.start.joints, "task.start.joints_deg")
        for name, v in task.start.joints.items():
            theta[names.index(name)] = _si(model, name, v)
        if np.any(theta < lim[:, 0]) or np.any(theta > lim[:, 1]):
            raise TaskError("task.start.joints_deg: outside the joint limits")
    else:
        rot0 = (None if task.start.orientation is None
                else Rotation.from_quat(task.start.orientation).as_matrix())
        theta = solve(task.start.position, None, rot0, ik.SPEC, "task.start.position")
    start = theta.copy()
    pose = ik.forward(model, theta)
    # the tool axis kept where no orientation is given, on a robot whose rule is a tool axis
    axis = pose.axis if model.config.planning.tool_axis is not None else None
    segments: list[Segment] = []
    t0 = 0.0
    for i, cmd in enumerate(task.commands):
        where = f"task.motions[{i}]"
        x0 = ik.forward(model, theta).position
        R0 = ik.forward(model, theta).rotation
        if cmd.type == "PTP":
            if cmd.goal.joints is not None:
                goal = theta.copy()
                _known(names, cmd.goal.joints, where + ".goal.joints_deg")
                for name, v in cmd.goal.joints.items():
                    goal[names.index(name)] = _si(model, name, v)
                if np.any(goal < lim[:, 0]) or np.any(goal > lim[:, 1]):
                    raise TaskError(f"{where}.goal.joints_deg: outside the joint limits")
            else:
                rot = (None if cmd.goal.orientation is None
                       else Rotation.from_quat(cmd.goal.orientation).as_matrix())
                goal = solve(cmd.goal.position, theta, rot, axis, where + ".goal")
            delta = goal - theta
            if np.max(np.abs(delta)) < 1e-9:
                raise TaskError(f"{where}.goal: equals the current pose; a PTP needs a move")
            spline = CubicSpline([0.0, 1.0], np.vstack([theta, goal]), bc_type=((1, delta), (1, delta)))
            big = np.abs(delta) > 1e-12
            vmax = np.min(task.max_velocity * cmd.velocity_scaling / np.abs(delta[big]))
            amax = np.min(task.max_acceleration * cmd.acceleration_scaling / np.abs(delta[big]))
            law = time_law(1.0, cmd.profile, vmax, amax, cmd.duration, where)
            path = None
        else:
            target = cmd.goal.position
            if cmd.type == "LIN":
                length = float(np.linalg.norm(target - x0))
                if length < 1e-6:
                    raise TaskError(f"{where}.goal: a LIN of length {length:.3g} m (the goal is "
                                    "the current position); give a distinct goal or use PTP")
                direction = (target - x0) / length

                def path(s: np.ndarray, x0=x0, d=direction) -> np.ndarray:
                    return x0 + np.asarray(s, float)[:, None] * d
            else:
                arc = circle(x0, target, interim=cmd.interim, center=cmd.center, where=where)
                length = arc.radius * arc.angle
                path = arc.point
            # orientation: slerp from the start's to the goal's when one is given
            rots = None
            if cmd.goal.orientation is not None:
                key = Rotation.concatenate([Rotation.from_matrix(R0),
                                            Rotation.from_quat(cmd.goal.orientation)])
                rots = Slerp([0.0, length], key)
            n_nodes = max(21, int(math.ceil(length / NODE_SPACING)) + 1)
            s_nodes = np.linspace(0.0, length, n_nodes)
            xs = path(s_nodes)
            sol = np.empty((n_nodes, len(theta)))
            th = theta
            for k in range(n_nodes):
                rot = None if rots is None else rots(s_nodes[k]).as_matrix()
                th = solve(xs[k], th, rot, None if rot is not None else axis,
                           f"{where} at s = {s_nodes[k]:.3f} m")
                sol[k] = th
            spline = CubicSpline(s_nodes, sol)
            law = time_law(length, cmd.profile, task.max_trans_vel * cmd.velocity_scaling,
                           task.max_trans_acc * cmd.acceleration_scaling, cmd.duration, where)
            goal = sol[-1]
        # the drive limits at every sample: stretch the law, or refuse a fixed duration
        vel, acc = _drive_peaks(spline, law)
        vl = task.max_velocity * cmd.velocity_scaling
        al = task.max_acceleration * cmd.acceleration_scaling
        k_need = max(float(np.max(vel / vl)), math.sqrt(float(np.max(acc / al))))
        if k_need > 1.0:
            if cmd.duration is not None:
                j = int(np.argmax(np.maximum(vel / vl, np.sqrt(acc / al))))
                raise TaskError(
                    f"{where}.duration: {law.duration:g} s drives {names[j]} at "
                    f"{vel[j]:.3g} rad/s, {acc[j]:.3g} rad/s^2, beyond the drive limits "
                    f"({vl:.3g}, {al:.3g}); give >= {law.duration * k_need * 1.001:.4g} s")
            law = law.stretched(k_need * 1.001)
        segments.append(Segment(cmd, t0, law, spline, path))
        t0 += law.duration
        theta = goal
    return TaskReference(model, task, segments, start)


def _without_orientations(task: Task) -> Task:
    """``task`` with every orientation dropped (the redundancy rule then holds the tool)."""
    plain = lambda g: replace(g, orientation=None)
    return replace(task, start=plain(task.start),
                   commands=tuple(replace(c, goal=plain(c.goal)) for c in task.commands))


def _quaternions(orientations: np.ndarray | None, count: int, where: str) -> list:
    """Unit quaternions [x, y, z, w] per waypoint (None where the row is zero: not given). A
    path whose every orientation is the message's default (identity, or zero) carries positions
    only: then none is given."""
    if orientations is None:
        return [None] * count
    q = np.asarray(orientations, float)
    if q.shape != (count, 4) or not np.all(np.isfinite(q)):
        raise TaskError(f"{where}.poses[].pose.orientation: give {count} finite quaternions")
    default = np.all(np.abs(q[:, :3]) < 1e-12, axis=1)  # identity (w = +-1) or zero (w = 0)
    if np.all(default):
        return [None] * count
    norms = np.linalg.norm(q, axis=1)
    return [None if n < 1e-9 else row / n for row, n in zip(q, norms)]


def task_from_points(points: np.ndarray, *, max_trans_vel: float, max_trans_acc: float,
                     hold: float = 2.0, max_velocity: float = math.inf,
                     max_acceleration: float = math.inf, where: str = "path",
                     orientations: np.ndarray | None = None) -> Task:
    """Waypoints of P (K >= 2, m, {0}; e.g. the poses of a ``nav_msgs/Path``) as a task: start
    at the first, a LIN to each next one (from rest to rest, cycloidal law, as fast as the
    Cartesian and drive limits allow), then ``hold``. ``orientations`` (K, 4; quaternions
    x, y, z, w of P's frame; a zero row: none given; all of them the message default: none)
    are honoured where the robot has the
    drives to turn P's frame in 3-D (slerp along each LIN), else dropped: the robot's
    redundancy rule holds the tool (:func:`build_reference`)."""
    pts = np.asarray(points, float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2:
        raise TaskError(f"{where}: give at least two positions of P (got {len(pts)})")
    if not np.all(np.isfinite(pts)):
        k = int(np.argwhere(~np.isfinite(pts))[0, 0])
        raise TaskError(f"{where}.poses[{k}].pose.position: not finite")
    if np.any(np.abs(pts) > MAX_POSITION_M):
        k = int(np.argwhere(np.abs(pts) > MAX_POSITION_M)[0, 0])
        raise TaskError(f"{where}.poses[{k}].pose.position: {pts[k].tolist()} has a coordinate "
                        f"beyond {MAX_POSITION_M:g} m; give waypoints within the robot's reach")
    for k in range(1, len(pts)):
        if np.linalg.norm(pts[k] - pts[k - 1]) < 1e-6:
            raise TaskError(f"{where}.poses[{k}]: the same position as poses[{k - 1}] (a LIN of "
                            "zero length); drop repeated waypoints")
    for name, v in (("max_trans_vel", max_trans_vel), ("max_trans_acc", max_trans_acc)):
        if not v > 0:
            raise TaskError(f"{where}: {name} {v!r} must be > 0")
    quats = _quaternions(orientations, len(pts), where)
    commands = tuple(Command("LIN", Goal(position=p, orientation=q), profile="cycloidal")
                     for p, q in zip(pts[1:], quats[1:]))
    return Task(start=Goal(position=pts[0], orientation=quats[0]), commands=commands, hold=hold,
                max_trans_vel=max_trans_vel, max_trans_acc=max_trans_acc,
                max_velocity=max_velocity, max_acceleration=max_acceleration,
                description=f"{where}: {len(pts)} waypoints", orientations_if_possible=True)
