"""Static pre-compensation: drive offsets that put P, sagging under gravity, on the rigid path."""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from flexarm_ros.cancel import check_cancel
from flexarm_ros.model.dynamics import points
from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.model.statics import static_equilibrium


def static_compensation(model: RfeModel, theta: np.ndarray, drives: list[str]) -> np.ndarray:
    """Offsets (rad) of ``drives`` such that, at rest in static equilibrium, P lies where the
    rigid arm's P is at the drive angles ``theta`` (in the model's drive order): radius and
    height of P are matched (two drives that hold the arm against gravity raise it, e.g. the
    paper arm's theta2 and theta3, see
    :func:`~flexarm_ros.planner.search.lifting_drives`; one drive matches them in the
    least-squares sense). ``drives``: URDF joint names."""
    names = list(model.drive_names)
    unknown = [d for d in drives if d not in names]
    if unknown:
        raise ValueError(f"drives: {unknown} are not drives of the robot; its drives are {names}")
    cols = [names.index(d) for d in drives]
    q = np.zeros(model.nq)
    q[model.drive_index] = theta
    target = points(model, q)["P"]

    def residual(offsets: np.ndarray) -> np.ndarray:
        check_cancel()  # a cancelled request stops here (flexarm_ros.cancel)
        th = np.array(theta, float)
        th[cols] += offsets
        q = np.zeros(model.nq)
        q[model.drive_index] = th
        q[model.flex_index] = static_equilibrium(model, th)
        P = points(model, q)["P"]
        return np.array([np.hypot(P[0], P[1]) - np.hypot(target[0], target[1]), P[2] - target[2]])

    return least_squares(residual, np.zeros(len(cols)), xtol=1e-12, ftol=1e-14).x


WRIST_AND_ARM = ("theta1", "theta2", "theta3", "theta4y", "theta4z")
"""The drives that move P of the paper arm (theta4x turns link 4 about its own axis)."""


def sagging_pose(model: RfeModel, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """P and the tool axis (unit vector from P's body origin to P) of the flexible arm resting in
    static equilibrium (C phi + G_f = 0) at the drive angles ``theta``."""
    q = np.zeros(model.nq)
    q[model.drive_index] = theta
    q[model.flex_index] = static_equilibrium(model, np.asarray(theta, float))
    P = points(model, q)["P"]
    tool = P - _body_origin(model, q)  # the tool axis of the deformed arm
    return P, tool / np.linalg.norm(tool)


def _body_origin(model: RfeModel, q: np.ndarray) -> np.ndarray:
    from flexarm_ros.model import kernels

    nj = model.kernel.qidx.shape[0]
    R, p, z = np.empty((nj, 3, 3)), np.empty((nj, 3)), np.empty((nj, 3))
    kernels.fk(model.kernel, np.ascontiguousarray(q, float), R, p, z)
    return p[model.p_body].copy()


def static_compensation_point(model: RfeModel, theta: np.ndarray, target: np.ndarray,
                              drives: tuple[str, ...] = WRIST_AND_ARM, *,
                              axis: np.ndarray | None = None, tol: float = 1e-10,
                              max_iter: int = 30) -> np.ndarray:
    """Drive angles, starting from ``theta`` (the rigid arm's IK solution), that put P of the
    **sagging** arm (static equilibrium under gravity) exactly on ``target`` (m, {0}).

    Only ``drives`` change. Two tasks with priorities, Gauss-Newton with a forward-difference
    Jacobian of the equilibrium pose: (1) P on the target (3 rows, solved exactly when the drives
    can move P in 3-D, e.g. theta1-theta3); (2) in the null space of (1), the tool axis of the
    deformed arm along ``axis`` (default: the rigid arm's axis at ``theta``), which the wrist
    drives theta4y/theta4z can restore -- without them link 4 stays tilted by the slope of the
    sagging link 3 (about 0.12 rad at the paper's pose) and P is still put on the target.
    Raises RuntimeError if P does not reach the target to ``tol`` m.
    """
    from flexarm_ros.planner.ik import drive_names, forward

    names = drive_names(model)
    cols = [names.index(d) for d in drives]
    th = np.array(theta, float)
    target = np.asarray(target, float)
    a_ref = forward(model, th).axis if axis is None else np.asarray(axis, float)
    h = 1e-7
    for _ in range(max_iter):
        P, a = sagging_pose(model, th)
        e1, e2 = target - P, a_ref - a
        if np.linalg.norm(e1) <= tol and (len(cols) <= 3 or np.linalg.norm(e2) <= 1e-9):
            return th
        J1, J2 = np.zeros((3, len(cols))), np.zeros((3, len(cols)))
        for k, c in enumerate(cols):
            e = th.copy()
            e[c] += h
            Pk, ak = sagging_pose(model, e)
            J1[:, k], J2[:, k] = (Pk - P) / h, (ak - a) / h
        J1p = _pinv(J1, 1e-9)
        step = J1p @ e1
        N = np.eye(len(cols)) - J1p @ J1
        step = step + _pinv(J2 @ N, 1e-6) @ (e2 - J2 @ step)
        # halve the step until the error of P does not grow (the first steps can be large)
        err0 = float(np.linalg.norm(e1))
        for _ in range(20):
            trial = th.copy()
            trial[cols] += step
            if float(np.linalg.norm(target - sagging_pose(model, trial)[0])) <= max(err0, tol):
                break
            step = 0.5 * step
        th = trial
    P, _ = sagging_pose(model, th)
    err = float(np.linalg.norm(target - P))
    if err <= tol:
        return th
    raise RuntimeError(
        f"static compensation: P of the sagging arm stays {err:.3g} m from the target with the "
        f"drives {list(drives)}; allow more drives (e.g. theta1,theta2,theta3) or move the target")


def _pinv(J: np.ndarray, cutoff: float) -> np.ndarray:
    """Pseudo-inverse dropping singular values below the absolute ``cutoff`` (a projected
    Jacobian of a task without freedom left is zero up to round-off, not singular)."""
    U, sv, Vt = np.linalg.svd(J, full_matrices=False)
    inv = np.where(sv > cutoff, 1.0 / np.where(sv > cutoff, sv, 1.0), 0.0)
    return (Vt.T * inv) @ U.T
