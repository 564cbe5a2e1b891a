"""Inverse kinematics of the rigid arm: drive angles that put P (and optionally the tool) on a target.

The rigid arm is the model with every flexible coordinate at zero (phi = 0), so its forward
kinematics is :func:`flexarm_ros.model.kernels.fk` of the model itself; nothing here knows the
paper's geometry. The drives are found by name (``model.q_names[model.drive_index]``) and P as a
body and an offset (``model.p_body``, ``model.p_offset``); the **tool axis** is the unit vector
from P's body origin to P (for the paper arm: link 4, pointing from the wrist down to P).

Geometric Jacobian in {0} over the joints from P's body back to the base (joint axis z_j
through p_j): revolute ``dP/dq_j = z_j x (P - p_j)``, ``d(axis)/dq_j = z_j x axis``, angular
velocity ``z_j``; prismatic ``dP/dq_j = z_j``.

Tasks (what the rows of the damped least-squares system say):

* ``position``: P - x* (3 rows), always;
* with a target **orientation** R* of P's body: the rotation vector of R* R^T (3 rows) -- for
  the paper arm's six drives this determines every drive (3 + 3 = 6);
* without one: the **tool axis** kept at a direction a* (default: straight down, -Z0): 3 rows of
  rank 2. This is how the redundancy of the paper arm's six drives for a 3-D point is resolved:
  link 4 hangs vertically (as in the paper's pose theta4y = 135 deg at theta2 + theta3 = 45 deg),
  which fixes theta4y and theta4z given theta1..theta3; theta4x (a rotation about the tool axis)
  moves neither P nor the axis, its Jacobian column is zero and the damped least-squares step
  leaves it at its seed value (held at the start value along a path).

Solver: Levenberg-Marquardt damped least squares, Delta q = (J^T J + lambda^2 I)^-1 J^T e with
lambda adapted (halved after a successful step, raised after a failed one), each step projected
onto the joint limits (box constraints). Along a path every solve starts from the previous sample,
so the solution stays on one branch (for the paper arm: the elbow branch of the seed, see
:func:`seed`). A target that cannot be reached within the limits is refused with
:class:`UnreachableError`, which says how far from it P stays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from flexarm_ros.model import kernels
from flexarm_ros.model.rfe import RfeModel

DOWN = np.array([0.0, 0.0, -1.0])
"""The default tool axis: link 4 vertical, pointing down (-Z0)."""


class UnreachableError(ValueError):
    """The IK target lies outside the workspace (within the joint limits); says by how much."""


def drive_names(model: RfeModel) -> tuple[str, ...]:
    """Names of the model's drives, in the order of the drive vectors used everywhere."""
    return tuple(model.drive_names)


def default_joint_limits(model: RfeModel) -> np.ndarray:
    """(drives, 2) lower/upper drive angles (rad) from the robot's URDF ``<limit>`` (a
    ``continuous`` joint, or one without a range, is unlimited). A task can narrow them. (The
    paper gives no ranges; the shipped paper_arm.urdf has +-180 deg on theta2/theta3, +-360 deg on
    the wrist and a continuous column.)"""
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
    """P's position (m, {0}) and, optionally, the orientation of P's body (3x3 rotation in {0}),
    as its forward kinematics gives them, plus the tool axis (unit, {0})."""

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


def _tool_unit(model: RfeModel) -> np.ndarray:
    n = float(np.linalg.norm(model.p_offset))
    if n == 0.0:
        raise ValueError("P coincides with its body's origin: the model defines no tool axis")
    return np.asarray(model.p_offset, float) / n


def forward(model: RfeModel, theta: np.ndarray) -> Pose:
    """Rigid-arm forward kinematics of P at the drive angles ``theta`` (rad, drive order)."""
    R, p, _ = _frames(model, np.asarray(theta, float))
    Rb = R[model.p_body]
    P = p[model.p_body] + Rb @ model.p_offset
    return Pose(P, Rb.copy(), Rb @ _tool_unit(model))


def forward_path(model: RfeModel, theta: np.ndarray) -> np.ndarray:
    """P of the rigid arm for every row of ``theta`` (K, 6): shape (K, 3)."""
    return np.array([forward(model, th).position for th in np.atleast_2d(theta)])


def jacobian(model: RfeModel, theta: np.ndarray) -> tuple[Pose, np.ndarray, np.ndarray, np.ndarray]:
    """The pose and the Jacobians of P (3x6), of the tool axis (3x6) and the angular velocity of
    P's body (3x6) with respect to the drives (geometric, exact)."""
    R, p, z = _frames(model, np.asarray(theta, float))
    Rb = R[model.p_body]
    P = p[model.p_body] + Rb @ model.p_offset
    axis = Rb @ _tool_unit(model)
    nd = len(model.drive_index)
    Jp, Ja, Jw = np.zeros((3, nd)), np.zeros((3, nd)), np.zeros((3, nd))
    col = {int(k): i for i, k in enumerate(model.drive_index)}
    K = model.kernel
    j = model.p_body
    while j >= 0:  # the joints from P's body back to the base move P
        i = col.get(int(K.qidx[j]))
        if i is not None:  # (otherwise a flexible coordinate, zero for the rigid arm)
            if K.prismatic[j]:
                Jp[:, i] += z[j]
            else:
                Jp[:, i] += np.cross(z[j], P - p[j])
                Ja[:, i] += np.cross(z[j], axis)
                Jw[:, i] += z[j]
        j = int(K.parent[j])
    return Pose(P, Rb.copy(), axis), Jp, Ja, Jw


def rotation_error(target: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle, {0}) of target R^T: the small rotation that takes R to the
    target (its derivative with respect to the drives is the angular-velocity Jacobian)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(target @ R.T).as_rotvec()


def seed(model: RfeModel, target: np.ndarray) -> np.ndarray:
    """A start for the iteration when no previous solution exists: the column turned towards the
    target, link 2 at 60 deg, link 3 bent 30 deg down from it (the elbow-up branch, theta3 < 0,
    away from the stretched singularity theta3 = 0 of the paper's pose), link 4 vertical
    (theta4y = theta2 + theta3 + 90 deg). Written for the paper arm's drive names; for another
    arm every drive starts at zero except a first drive turned towards the target."""
    names = drive_names(model)
    th = np.zeros(len(names))
    th[0] = math.atan2(target[1], target[0])
    paper = {"theta2": math.radians(60.0), "theta3": math.radians(-30.0),
             "theta4y": math.radians(120.0)}
    for k, name in enumerate(names):
        th[k] = paper.get(name, th[k])
    return th


def solve(model: RfeModel, target: np.ndarray, *, theta0: np.ndarray | None = None,
          rotation: np.ndarray | None = None, axis: np.ndarray | None = DOWN,
          limits: np.ndarray | None = None, tol: float = 1e-12, max_iter: int = 200,
          orientation_weight: float = 1.0) -> np.ndarray:
    """Drive angles (rad) of the rigid arm that put P at ``target`` (m, {0}).

    ``rotation``: a target orientation of P's body (3x3) -- then the tool axis is not used.
    ``axis``: otherwise the tool-axis direction to keep (default straight down); ``None`` drops
    that task (the remaining redundancy then goes to the minimum-norm step from ``theta0``).
    ``limits``: (6, 2) joint ranges (rad; default :func:`default_joint_limits`).
    ``tol``: on the norm of the residual (m; orientation rows in rad, weighted).
    Raises :class:`UnreachableError` with the remaining distance of P if the damped iteration
    stalls before the target (outside the workspace, or beyond a joint limit).
    """
    target = np.asarray(target, float)
    lim = default_joint_limits(model) if limits is None else np.asarray(limits, float)
    th = seed(model, target) if theta0 is None else np.array(theta0, float)
    th = np.clip(th, lim[:, 0], lim[:, 1])
    if axis is not None:
        axis = np.asarray(axis, float) / np.linalg.norm(axis)
    th, e = _damped_least_squares(model, target, th, rotation, axis, lim, tol, max_iter,
                                  orientation_weight)
    if float(np.linalg.norm(e)) <= max(tol, 1e-10):
        return th
    # stalled: the distance P stays from the target with the tool task held (weight 1e3), so the
    # message gives the distance to the nearest reachable point of that task, not a compromise
    _, e = _damped_least_squares(model, target, th, rotation, axis, lim, tol, max_iter, 1e3)
    what = ("the given orientation" if rotation is not None else
            "the tool axis kept" if axis is not None else "any orientation")
    raise UnreachableError(
        f"target [{target[0]:.4g}, {target[1]:.4g}, {target[2]:.4g}] m is unreachable within the "
        f"joint limits with {what}: P stays {float(np.linalg.norm(e[:3])):.4g} m from it (the "
        "closest the damped iteration gets from its seed); move the point inside the workspace "
        "or relax the limits")


def _damped_least_squares(model: RfeModel, target: np.ndarray, th: np.ndarray,
                          rotation: np.ndarray | None, axis: np.ndarray | None, lim: np.ndarray,
                          tol: float, max_iter: int, w: float) -> tuple[np.ndarray, np.ndarray]:
    """Levenberg-Marquardt iteration of :func:`solve`; returns the angles and the residual."""

    def residual(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pose, Jp, Ja, Jw = jacobian(model, theta)
        if rotation is not None:
            e = np.r_[target - pose.position, w * rotation_error(rotation, pose.rotation)]
            J = np.vstack([Jp, w * Jw])
        elif axis is not None:
            e = np.r_[target - pose.position, w * (axis - pose.axis)]
            J = np.vstack([Jp, w * Ja])
        else:
            e, J = target - pose.position, Jp
        return e, J

    e, J = residual(th)
    lam = 1e-3
    for _ in range(max_iter):
        err = float(np.linalg.norm(e))
        if err <= tol:
            break
        step = np.linalg.solve(J.T @ J + lam**2 * np.eye(th.size), J.T @ e)
        trial = np.clip(th + step, lim[:, 0], lim[:, 1])
        e_t, J_t = residual(trial)
        if np.linalg.norm(e_t) < err:
            th, e, J = trial, e_t, J_t
            lam = max(lam / 3.0, 1e-12)
        else:
            lam *= 5.0
            if lam > 1e4:
                break
    return th, e
