"""Inverse kinematics of the rigid arm for any chain: drive angles that put P (and, where the
robot has the freedom, the tool) on a target.

The rigid arm is the model with every flexible coordinate at zero (phi = 0), so its forward
kinematics is :func:`flexarm_ros.model.kernels.fk` of the model itself; nothing here knows one
robot's geometry. The drives are found by name (``model.drive_names``) and P as a body and an
offset (``model.p_body``, ``model.p_offset``); the **tool axis** is the unit vector from P's
body origin to P (the paper arm: link 4, from the wrist down to P; the UR5 example: its tool
extension). What a robot adds is data in its spec's ``planning:`` block
(:class:`~flexarm_ros.description.spec.Planning`): the redundancy rule and the seed.

Geometric Jacobian in {0} over the joints from P's body back to the base (joint axis z_j
through p_j): revolute ``dP/dq_j = z_j x (P - p_j)``, ``d(axis)/dq_j = z_j x axis``, angular
velocity ``z_j``; prismatic ``dP/dq_j = z_j``.

Tasks, in priority order (each solved in the null space of the ones before it):

1. **position** P - x* (3 rows), always; with a target **orientation** R* of P's body also its
   rotation vector (3 rows) -- refused on a robot whose drives cannot turn P's body in 3-D
   (fewer than six independent directions, :func:`freedom`);
2. without an orientation, the **tool axis** kept along a* (the spec's ``tool_axis``, or the
   direction given by the caller, e.g. the start's along a path). Where the drives can hold the
   axis besides P (rank of [J_P; J_axis] = 5, the paper arm and the UR5) it is part of the
   task, solved exactly: for the paper arm's six drives, link 4 hangs vertically, which fixes
   theta4y and theta4z given theta1..theta3; where they cannot, it is kept as close as P allows;
3. the spec's **posture** (``posture_deg``): drives kept near given values, in what null space
   is left (e.g. the lift of two_flexible_links, redundant with its shoulder and elbow for a
   3-D point). What freedom remains after that (the paper arm's theta4x, a rotation about the
   tool axis that moves neither P nor the axis) keeps its seed value: the damped step is the
   minimum-norm one.

Solver: damped least squares on the first task (Levenberg-Marquardt, lambda halved after a
successful step, raised after a failed one), the others through the damped pseudo-inverses of
their Jacobians projected on the null spaces before them; each step clipped to the URDF's
position limits (box constraints: a drive at its limit that the step would push beyond drops out
of the step). Along a path every solve starts from the previous sample, so the solution stays on
one branch; without one it starts from :func:`seed`. A target that cannot be reached within the
limits is refused with :class:`UnreachableError`, naming the nearest point P reaches.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from flexarm_ros.model import kernels
from flexarm_ros.model.rfe import RfeModel

DOWN = np.array([0.0, 0.0, -1.0])
"""A tool axis pointing straight down (-Z0)."""

SPEC = "spec"
"""``axis=SPEC``: the tool axis of the robot's redundancy rule (``planning.tool_axis``)."""


class UnreachableError(ValueError):
    """The IK target lies outside the workspace (within the joint limits); says by how much."""


def drive_names(model: RfeModel) -> tuple[str, ...]:
    """Names of the model's drives, in the order of the drive vectors used everywhere."""
    return tuple(model.drive_names)


def default_joint_limits(model: RfeModel) -> np.ndarray:
    """(drives, 2) lower/upper drive positions (rad, m) from the robot's URDF ``<limit>`` (a
    ``continuous`` joint, or one without a range, is unlimited). A task can narrow them."""
    return np.array(_urdf_limits(model.config.urdf, model.config.urdf_source,
                                 drive_names(model)))


@lru_cache(maxsize=8)
def _urdf_limits(urdf: str, source: str, names: tuple[str, ...]) -> tuple[tuple[float, float], ...]:
    from flexarm_ros.model.urdf import parse_urdf

    joints = {j.name: j for j in parse_urdf(urdf, source).joints}
    out = []
    for name in names:
        j = joints.get(name)
        lo = hi = None
        if j is not None and j.type != "continuous" and j.limit is not None:
            lo, hi = getattr(j.limit, "lower", None), getattr(j.limit, "upper", None)
        out.append((lo, hi) if lo is not None and hi is not None and lo < hi
                   else (-math.inf, math.inf))
    return tuple(out)


@dataclass(frozen=True)
class Pose:
    """P's position (m, {0}), the orientation of P's URDF frame (``end_point.frame``, 3x3 in {0};
    what a task's quaternion and a ``nav_msgs/Path`` orientation give), and the tool axis (unit,
    {0}; zero when P is its body's origin), as the rigid arm's forward kinematics gives them."""

    position: np.ndarray
    rotation: np.ndarray
    axis: np.ndarray


def _frames(model: RfeModel, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    q = np.zeros(model.nq)
    q[model.drive_index] = theta
    nj = model.kernel.qidx.shape[0]
    R, p, z = np.empty((nj, 3, 3)), np.empty((nj, 3)), np.empty((nj, 3))
    kernels.fk(model.kernel, q, R, p, z)
    return R, p, z


def has_tool_axis(model: RfeModel) -> bool:
    """Whether P lies off its body's origin, so that a tool axis is defined."""
    return float(np.linalg.norm(model.p_offset)) > 1e-12


def _tool_unit(model: RfeModel) -> np.ndarray:
    """The tool axis in P's body frame (zero when P is the body's origin: no axis)."""
    n = float(np.linalg.norm(model.p_offset))
    return np.asarray(model.p_offset, float) / n if n > 1e-12 else np.zeros(3)


def _frame_rotation(model: RfeModel, R: np.ndarray) -> np.ndarray:
    """The rotation of P's URDF frame (the spec's ``end_point.frame``) in {0}, from the body
    rotations ``R``; on a flexible link the frame's body (the link's first rfe) turns with P's
    body for the rigid arm."""
    f = model.frames[model.p_frame]
    return (R[f.body] @ f.rotation) if f.body >= 0 else f.rotation.copy()


def forward(model: RfeModel, theta: np.ndarray) -> Pose:
    """Rigid-arm forward kinematics of P at the drive angles ``theta`` (rad, drive order)."""
    R, p, _ = _frames(model, np.asarray(theta, float))
    Rb = R[model.p_body]
    P = p[model.p_body] + Rb @ model.p_offset
    return Pose(P, _frame_rotation(model, R), Rb @ _tool_unit(model))


def forward_path(model: RfeModel, theta: np.ndarray) -> np.ndarray:
    """P of the rigid arm for every row of ``theta`` (K, drives): shape (K, 3)."""
    return np.array([forward(model, th).position for th in np.atleast_2d(theta)])


def jacobian(model: RfeModel, theta: np.ndarray) -> tuple[Pose, np.ndarray, np.ndarray, np.ndarray]:
    """The pose and the Jacobians of P, of the tool axis and of the angular velocity of P's body
    (each 3 x drives) with respect to the drives (geometric, exact)."""
    R, p, z = _frames(model, np.asarray(theta, float))
    Rb = R[model.p_body]
    P = p[model.p_body] + Rb @ model.p_offset
    axis = Rb @ _tool_unit(model)
    nd = len(model.drive_index)
    Jp, Ja, Jw = np.zeros((3, nd)), np.zeros((3, nd)), np.zeros((3, nd))
    bodies, cols, prismatic = _chain(model)
    if bodies.size:
        zj = z[bodies]
        rev = ~prismatic
        np.add.at(Jp.T, cols[prismatic], zj[prismatic])
        np.add.at(Jp.T, cols[rev], np.cross(zj[rev], P - p[bodies[rev]]))
        np.add.at(Ja.T, cols[rev], np.cross(zj[rev], axis))
        np.add.at(Jw.T, cols[rev], zj[rev])
    return Pose(P, _frame_rotation(model, R), axis), Jp, Ja, Jw


def _chain(model: RfeModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bodies from P's body back to the base whose joint is a drive (a flexible coordinate
    is zero for the rigid arm), their drive columns and which are prismatic."""
    col = {int(k): i for i, k in enumerate(model.drive_index)}
    K = model.kernel
    bodies, cols = [], []
    j = model.p_body
    while j >= 0:
        i = col.get(int(K.qidx[j]))
        if i is not None:
            bodies.append(j)
            cols.append(i)
        j = int(K.parent[j])
    b = np.array(bodies, dtype=np.int64)
    return b, np.array(cols, dtype=np.int64), np.asarray(K.prismatic, bool)[b]


def rotation_error(target: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle, {0}) of target R^T: the small rotation that takes R to the
    target (its derivative with respect to the drives is the angular-velocity Jacobian)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(target @ R.T).as_rotvec()


@dataclass(frozen=True)
class Freedom:
    """How many independent directions the drives give (largest rank over a few poses within
    the limits): P alone, P and the tool axis, P and the orientation of P's body."""

    position: int
    axis: int
    orientation: int


def freedom(model: RfeModel, limits: np.ndarray | None = None) -> Freedom:
    """The robot's :class:`Freedom` (six drives of a general arm: 3, 5, 6; the paper arm and the
    UR5 example: 3, 5, 6; two_flexible_links: 3, 3, 4)."""
    lim = default_joint_limits(model) if limits is None else np.asarray(limits, float)
    # the rigid kinematics is the URDF's and P's: the same key, the same answer
    key = (model.config.urdf, tuple(model.drive_names), model.p_frame,
           np.asarray(model.p_offset, float).tobytes(), lim.tobytes())
    if key not in _FREEDOM:
        if len(_FREEDOM) > 32:
            _FREEDOM.clear()
        _FREEDOM[key] = _freedom(model, lim)
    return _FREEDOM[key]


_FREEDOM: dict[tuple, Freedom] = {}


def _freedom(model: RfeModel, lim: np.ndarray) -> Freedom:
    lo, hi = np.maximum(lim[:, 0], -math.pi), np.minimum(lim[:, 1], math.pi)
    rng = np.random.default_rng(0)
    ranks = np.zeros(3, int)
    for _ in range(4):
        _, Jp, Ja, Jw = jacobian(model, rng.uniform(lo, hi))
        for k, J in enumerate((Jp, np.vstack([Jp, Ja]), np.vstack([Jp, Jw]))):
            sv = np.linalg.svd(J, compute_uv=False)
            ranks[k] = max(ranks[k], int(np.sum(sv > 1e-8 * max(sv[0], 1e-300))))
    return Freedom(*map(int, ranks))


def _joint_of(model: RfeModel, drive: int) -> int:
    """The body whose joint is drive column ``drive``."""
    return int(np.flatnonzero(model.kernel.qidx == model.drive_index[drive])[0])


def seed(model: RfeModel, target: np.ndarray) -> np.ndarray:
    """A start for the iteration when no previous solution exists: the spec's ``ik_seed_deg``
    (the branch: the paper arm's elbow up, away from its stretched singularity theta3 = 0, with
    link 4 vertical), the drives it does not name at 0, and the first revolute drive turned so
    that P lies in the target's half-plane about that drive's axis (the paper arm's column and
    the UR5's shoulder pan towards the target)."""
    names = drive_names(model)
    values = dict(model.config.planning.seed)
    th = np.array([values.get(n, 0.0) for n in names])
    revolute = [k for k, n in enumerate(names) if n not in set(model.prismatic_drives)]
    if revolute:
        k = revolute[0]
        j = _joint_of(model, k)
        _, p, z = _frames(model, th)
        a = z[j]
        u, v = forward(model, th).position - p[j], np.asarray(target, float) - p[j]
        u, v = u - (u @ a) * a, v - (v @ a) * a
        if np.linalg.norm(u) > 1e-9 and np.linalg.norm(v) > 1e-9:
            th[k] += math.atan2(float(a @ np.cross(u, v)), float(u @ v))
    return th


def solve(model: RfeModel, target: np.ndarray, *, theta0: np.ndarray | None = None,
          rotation: np.ndarray | None = None, axis: np.ndarray | str | None = SPEC,
          limits: np.ndarray | None = None, tol: float = 1e-12, max_iter: int = 200,
          orientation_weight: float = 1.0) -> np.ndarray:
    """Drive positions (rad, m) of the rigid arm that put P at ``target`` (m, {0}).

    ``rotation``: a target orientation of P's body (3x3) -- then the tool axis is not used;
    refused (:class:`UnreachableError`) on a robot without the freedom to turn P's body in 3-D.
    ``axis``: otherwise the tool-axis direction to keep; :data:`SPEC` (default): the robot's
    ``planning.tool_axis``; ``None`` drops that task. ``limits``: (drives, 2) ranges (default
    :func:`default_joint_limits`). ``tol``: on the norm of the first task's residual (m;
    orientation rows in rad, weighted). Raises :class:`UnreachableError` with the nearest point
    P reaches if the iteration stalls before the target (outside the workspace, or beyond a
    limit).
    """
    target = np.asarray(target, float)
    lim = default_joint_limits(model) if limits is None else np.asarray(limits, float)
    th = seed(model, target) if theta0 is None else np.array(theta0, float)
    th = np.clip(th, lim[:, 0], lim[:, 1])
    if isinstance(axis, str):
        axis = model.config.planning.tool_axis
    axis = None if axis is None or not has_tool_axis(model) else np.asarray(axis, float)
    if axis is not None:
        axis = axis / np.linalg.norm(axis)
    free = freedom(model, lim)
    if rotation is not None and free.orientation < 6:
        raise UnreachableError(
            f"orientation: the robot's drives turn P's body about {free.orientation - 3} "
            "axes only (of 3); give no orientation (the tool axis rule then applies)")
    hard_axis = rotation is None and axis is not None and free.axis >= 5
    names = drive_names(model)
    posture = [(names.index(n), v) for n, v in model.config.planning.posture]
    job = _Job(model, target, rotation, axis, hard_axis, posture, lim, tol, orientation_weight)
    th, e = job.iterate(th, max_iter)
    if float(np.linalg.norm(e)) <= max(tol, 1e-10):
        return th
    # stalled: the point P reaches with the tool task held (weight 1e3), so the message gives
    # the nearest reachable point of that task, not a compromise
    job.weight = 1e3
    th, _ = job.iterate(th, max_iter)
    P = forward(model, th).position
    what = ("the given orientation" if rotation is not None else
            "the tool axis kept" if hard_axis else "any orientation")
    raise UnreachableError(
        f"target [{target[0]:.4g}, {target[1]:.4g}, {target[2]:.4g}] m is unreachable within the "
        f"joint limits with {what}: P stays {float(np.linalg.norm(P - target)):.4g} m from it "
        f"(nearest point reached [{P[0]:.4g}, {P[1]:.4g}, {P[2]:.4g}] m); move the point inside "
        "the workspace or relax the limits")


@dataclass
class _Job:
    """One IK problem: the prioritised tasks of :func:`solve` and their damped iteration."""

    model: RfeModel
    target: np.ndarray
    rotation: np.ndarray | None
    axis: np.ndarray | None
    hard_axis: bool
    posture: list[tuple[int, float]]
    lim: np.ndarray
    tol: float
    weight: float

    def tasks(self, theta: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """(residual, Jacobian) of every priority level at ``theta``, the first one first."""
        pose, Jp, Ja, Jw = jacobian(self.model, theta)
        w = self.weight
        e, J = [self.target - pose.position], [Jp]
        if self.rotation is not None:
            e.append(w * rotation_error(self.rotation, pose.rotation))
            J.append(w * Jw)
        elif self.hard_axis:
            e.append(w * (self.axis - pose.axis))
            J.append(w * Ja)
        levels = [(np.concatenate(e), np.vstack(J))]
        if self.axis is not None and self.rotation is None and not self.hard_axis:
            levels.append((self.axis - pose.axis, Ja))
        if self.posture:
            cols = [c for c, _ in self.posture]
            S = np.zeros((len(cols), theta.size))
            S[np.arange(len(cols)), cols] = 1.0
            levels.append((np.array([v for _, v in self.posture]) - theta[cols], S))
        return levels

    def iterate(self, th: np.ndarray, max_iter: int) -> tuple[np.ndarray, np.ndarray]:
        """Damped iteration from ``th``; returns the angles and the first task's residual."""
        levels = self.tasks(th)
        norms = [float(np.linalg.norm(e)) for e, _ in levels]
        lam = 1e-3
        for _ in range(max_iter):
            dq = limited_step(levels, lam, th, self.lim)
            if float(np.linalg.norm(dq)) < 1e-15:
                break
            trial = np.clip(th + dq, self.lim[:, 0], self.lim[:, 1])
            trial_levels = self.tasks(trial)
            if len(levels) > 1 and norms[0] <= self.tol:
                # the first task met, a step of the others leaves it off by second-order terms:
                # back onto it by Gauss-Newton steps of the first task alone (a projection)
                for _ in range(3):
                    back = limited_step(trial_levels[:1], 1e-12, trial, self.lim)
                    trial = np.clip(trial + back, self.lim[:, 0], self.lim[:, 1])
                    trial_levels = self.tasks(trial)
                    if float(np.linalg.norm(trial_levels[0][0])) <= self.tol:
                        break
            trial_norms = [float(np.linalg.norm(e)) for e, _ in trial_levels]
            if progress(trial_norms, norms, self.tol):
                th, levels, norms = trial, trial_levels, trial_norms
                lam = max(lam / 3.0, 1e-12)
            else:
                lam *= 5.0
                if lam > 1e4 or norms[0] <= self.tol:  # (met: the rest is at its best too)
                    break
        return th, levels[0][0]


def prioritised_step(levels: list[tuple[np.ndarray, np.ndarray]], lam: float,
                     free: np.ndarray) -> np.ndarray:
    """The step of task-priority damped least squares over the drives ``free`` (bool mask):
    each level's damped least-squares step J_N^T (J_N J_N^T + d^2 I)^-1 r through its Jacobian
    J_N projected on the null space of the levels before it (r: its residual less what the
    steps before did), d = ``lam`` (Levenberg-Marquardt on the first level; at least 1e-6 on the
    others, so a step rejected on the first level shrinks them too); singular values of J_N
    below 1e-9 (no freedom left: round-off) are dropped."""
    dq, N = np.zeros(free.size), np.diag(free.astype(float))
    for level, (e, J) in enumerate(levels):
        Jn = J @ N
        U, sv, Vt = np.linalg.svd(Jn, full_matrices=False)
        d = lam if level == 0 else max(lam, 1e-6)
        gain = np.where(sv > 1e-9, sv / (sv**2 + d**2), 0.0)
        dq = dq + (Vt.T * gain) @ (U.T @ (e - J @ dq))
        keep = sv > 1e-9
        N = N - Vt[keep].T @ Vt[keep]
    return dq


def limited_step(levels: list[tuple[np.ndarray, np.ndarray]], lam: float, th: np.ndarray,
                 lim: np.ndarray) -> np.ndarray:
    """:func:`prioritised_step` in which a drive at its limit (``lim``: (drives, 2)) that the
    step would push beyond it drops out of the step."""
    dq = prioritised_step(levels, lam, np.ones(th.size, bool))
    blocked = ((th <= lim[:, 0]) & (dq < 0)) | ((th >= lim[:, 1]) & (dq > 0))
    return prioritised_step(levels, lam, ~blocked) if blocked.any() else dq


def progress(new: list[float], old: list[float], tol: float) -> bool:
    """Lexicographic progress: better on a level, no worse on those before it (the first one
    counts as met below ``tol``)."""
    for k, (a, b) in enumerate(zip(new, old)):
        floor = tol if k == 0 else 0.0
        if a < b * (1.0 - 1e-12) and not (k == 0 and a <= tol and b <= tol):
            return True
        if a > max(b, floor):
            return False
    return False


def _pinv(J: np.ndarray, cutoff: float) -> np.ndarray:
    """Pseudo-inverse dropping singular values below the absolute ``cutoff`` (a projected
    Jacobian of a task without freedom left is zero up to round-off, not singular)."""
    U, sv, Vt = np.linalg.svd(J, full_matrices=False)
    inv = np.where(sv > cutoff, 1.0 / np.where(sv > cutoff, sv, 1.0), 0.0)
    return (Vt.T * inv) @ U.T
