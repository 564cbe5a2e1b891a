"""Static pre-compensation: drive offsets that put P, sagging under gravity, on the rigid path."""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from flexarm_ros.cancel import check_cancel
from flexarm_ros.errors import FlexarmError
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


def static_drives(model: RfeModel) -> tuple[str, ...]:
    """The drives static compensation may move: the spec's ``planning.static_drives`` (the paper
    arm: those that move P, theta4x turns link 4 about its own axis), else every drive."""
    return tuple(model.config.planning.static_drives) or tuple(model.drive_names)


class StaticCompensationError(FlexarmError, ValueError):
    """No drive angles put P of the sagging arm on the point; ``nearest`` is the closest point
    P reaches at rest (m, {0}) and ``theta`` the drive angles there."""

    def __init__(self, message: str, nearest: np.ndarray, theta: np.ndarray) -> None:
        super().__init__(message)
        self.nearest, self.theta = nearest, theta


def sagging_pose(model: RfeModel, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """P and the tool axis (unit vector from P's body origin to P; zero without one) of the
    flexible arm resting in static equilibrium (C phi + G_f = 0) at the drive angles ``theta``."""
    check_cancel()  # every residual of the compensation of a point passes here
    q = np.zeros(model.nq)
    q[model.drive_index] = theta
    q[model.flex_index] = static_equilibrium(model, np.asarray(theta, float))
    P = points(model, q)["P"]
    tool = P - _body_origin(model, q)  # the tool axis of the deformed arm
    n = float(np.linalg.norm(tool))
    return P, tool / n if n > 1e-12 else np.zeros(3)


def _body_origin(model: RfeModel, q: np.ndarray) -> np.ndarray:
    from flexarm_ros.model import kernels

    nj = model.kernel.qidx.shape[0]
    R, p, z = np.empty((nj, 3, 3)), np.empty((nj, 3)), np.empty((nj, 3))
    kernels.fk(model.kernel, np.ascontiguousarray(q, float), R, p, z)
    return p[model.p_body].copy()


def static_compensation_point(model: RfeModel, theta: np.ndarray, target: np.ndarray,
                              drives: tuple[str, ...] | None = None, *,
                              axis: np.ndarray | None = None, tol: float = 1e-10,
                              max_iter: int = 60) -> np.ndarray:
    """Drive angles, starting from ``theta`` (the rigid arm's IK solution), that put P of the
    **sagging** arm (static equilibrium under gravity) exactly on ``target`` (m, {0}).

    Only ``drives`` change (default :func:`static_drives`). Two tasks with priorities, solved as
    the inverse kinematics solves its own (:func:`~flexarm_ros.planner.ik.prioritised_step`:
    Levenberg-Marquardt on the first, the second in its null space; forward-difference Jacobians
    of the equilibrium pose; the URDF's position limits kept): (1) P on the target (3 rows);
    (2) the tool axis of the deformed arm along ``axis`` (default: the rigid arm's axis at
    ``theta``), which wrist drives can restore -- without them (or where holding the axis
    would put P out of reach, as at the paper arm's stretched rest pose, theta3 = 0) the axis
    gives way and P is still put on the target. The damping carries the iteration through the
    stretched singularity (theta3 = 0) to the solution beyond it.
    Raises :class:`StaticCompensationError` naming the nearest point P reaches at rest if P
    does not reach the target to ``tol`` m.
    """
    from flexarm_ros.planner import ik

    names = ik.drive_names(model)
    drives = static_drives(model) if drives is None else tuple(drives)
    unknown = [d for d in drives if d not in names]
    if unknown:
        raise ValueError(f"drives: {unknown} are not drives of the robot; its drives are "
                         f"{list(names)}")
    cols = [names.index(d) for d in drives]
    th = np.array(theta, float)
    target = np.asarray(target, float)
    a_ref = ik.forward(model, th).axis if axis is None else np.asarray(axis, float)
    lim = ik.default_joint_limits(model)[cols]

    def levels(t: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        h = 1e-7
        P, a = sagging_pose(model, t)
        J1, J2 = np.zeros((3, len(cols))), np.zeros((3, len(cols)))
        for k, c in enumerate(cols):
            e = t.copy()
            e[c] += h
            Pk, ak = sagging_pose(model, e)
            J1[:, k], J2[:, k] = (Pk - P) / h, (ak - a) / h
        out = [(target - P, J1)]
        if np.any(a_ref):
            out.append((a_ref - a, J2))
        return out

    lv = levels(th)
    norms = [float(np.linalg.norm(e)) for e, _ in lv]
    lam = 1e-3
    for _ in range(max_iter):
        if norms[0] <= tol and len(lv) == 1:
            break
        # the prioritised step; if it fails, P's task alone (the axis step leaks into P's
        # error through the forward-difference Jacobians at the 1e-9 m level)
        for use in (lv, lv[:1]):
            dq = ik.limited_step(use, lam, th[cols], lim)
            trial = th.copy()
            trial[cols] = np.clip(th[cols] + dq, lim[:, 0], lim[:, 1])
            P, a = sagging_pose(model, trial)
            trial_norms = [float(np.linalg.norm(target - P))] + (
                [float(np.linalg.norm(a_ref - a))] if len(lv) > 1 else [])
            ok = ik.progress(trial_norms, norms, tol)
            if ok:
                break
        if float(np.linalg.norm(dq)) < 1e-14:
            break
        if ok:
            th, norms = trial, trial_norms
            lv = levels(th)
            lam = max(lam / 3.0, 1e-12)
        else:
            lam *= 5.0
            if lam > 1e4:
                break
    if norms[0] <= tol:
        return th
    P, _ = sagging_pose(model, th)
    others = [n for n in static_drives(model) + names if n not in drives and n in names]
    moving = [n for n in dict.fromkeys(others)
              if np.linalg.norm(ik.jacobian(model, th)[1][:, names.index(n)]) > 1e-9]
    remedy = (f"allow the drive(s) {moving} too, or move the target" if moving
              else "move the target")
    raise StaticCompensationError(
        f"static compensation: P of the sagging arm stays {norms[0]:.3g} m from the target "
        f"[{target[0]:.4g}, {target[1]:.4g}, {target[2]:.4g}] m with the drives {list(drives)}; "
        f"the nearest point it reaches at rest is [{P[0]:.4g}, {P[1]:.4g}, {P[2]:.4g}] m; "
        f"{remedy}", P, th)
