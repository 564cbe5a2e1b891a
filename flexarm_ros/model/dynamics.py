"""Equations of motion (5) of the RFE model, evaluated numerically: one function per term.

All functions take the model of :func:`flexarm_ros.model.builder.build_model` and vectors ordered as
eq. (4) (``model.q_names``); they are thin wrappers over the compiled kernels.
"""

from __future__ import annotations

import numpy as np

from flexarm_ros.model import kernels
from flexarm_ros.model.rfe import Frame, RfeModel


def body_frames(model: RfeModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward kinematics: rotation R[j], origin p[j] of every kernel body and joint axes z[j]
    in {0} at the coordinates q (eq. 4 order)."""
    nj = model.kernel.qidx.shape[0]
    R, p, z = np.empty((nj, 3, 3)), np.empty((nj, 3)), np.empty((nj, 3))
    kernels.fk(model.kernel, np.ascontiguousarray(q, dtype=float), R, p, z)
    return R, p, z


def mass_matrix(model: RfeModel, q: np.ndarray) -> np.ndarray:
    """A(q) of eq. (5), symmetric positive definite, shape (m, m)."""
    R, p, z = body_frames(model, q)
    A = np.zeros((model.nq, model.nq))
    kernels.crba(model.kernel, R, p, z, A)
    return A


def inverse_dynamics(model: RfeModel, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                     *, gravity: np.ndarray | None = None) -> np.ndarray:
    """tau = A(q) q'' + B(q, q') q' + G(q): the generalised forces the motion needs, without the
    sde springs and dampers (C q, D q'). On the drive coordinates, adding nothing else, these are
    the drive moments M of eq. (5). ``gravity``: the vector g in {0} (default: the model's)."""
    R, p, z = body_frames(model, q)
    tau = np.zeros(model.nq)
    g = model.gravity if gravity is None else np.asarray(gravity, float)
    kernels.rnea(model.kernel, np.asarray(q, float), np.asarray(qd, float),
                 np.asarray(qdd, float), g, R, p, z, tau)
    return tau


def gravity_forces(model: RfeModel, q: np.ndarray) -> np.ndarray:
    """G(q): generalised gravity forces (the forces needed to hold the arm still at q)."""
    zero = np.zeros(model.nq)
    return inverse_dynamics(model, q, zero, zero)


def _pose(f: Frame, R: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rotation, position) in {0} of the frame ``f`` with the body frames (R, p) of
    :func:`body_frames`."""
    if f.body < 0:
        return f.rotation.copy(), f.offset.copy()
    return R[f.body] @ f.rotation, p[f.body] + R[f.body] @ f.offset


def frame_pose(model: RfeModel, frame: str, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rotation, position) in {0} of a frame of the model (a URDF link, rfe or sde frame)."""
    R, p, _ = body_frames(model, q)
    return _pose(model.frames[frame], R, p)


def frame_poses(model: RfeModel, q: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(rotation, position) in the base frame {0} of every frame of the published URDF at the
    coordinates ``q`` (eq. 4 order)."""
    R, p, _ = body_frames(model, q)
    return {name: _pose(f, R, p) for name, f in model.frames.items()}


def points(model: RfeModel, q: np.ndarray) -> dict[str, np.ndarray]:
    """Positions in {0} of P, of the end of the first flexible link ('tip', the paper's link 3)
    and the rotation of that link's undeformed frame ('R3': the URDF link frame, rfe 0's)."""
    R, p, z = body_frames(model, q)
    P, tip = np.empty(3), np.empty(3)
    kernels.point(R, p, model.p_body, model.p_offset, P)
    kernels.point(R, p, model.tip_body, model.tip_offset, tip)
    out = {"P": P, "tip": tip}
    if model.flexible_links:
        out["R3"] = _pose(model.frames[model.flexible_links[0].frame], R, p)[0]
    return out


def energy(model: RfeModel, q: np.ndarray, qd: np.ndarray) -> dict[str, float]:
    """Kinetic T = 1/2 q'^T A q', gravitational V_g and elastic V_e = 1/2 phi^T C phi energies."""
    q = np.asarray(q, float)
    qd = np.asarray(qd, float)
    R, p, z = body_frames(model, q)
    A = np.zeros((model.nq, model.nq))
    kernels.crba(model.kernel, R, p, z, A)
    T = 0.5 * qd @ A @ qd
    Vg = kernels.potential_gravity(model.kernel, R, p, model.gravity)
    phi = q[model.flex_index]
    Ve = 0.5 * float(np.sum(model.stiffness * phi**2))
    return {"kinetic": float(T), "gravity": float(Vg), "elastic": Ve, "total": float(T + Vg + Ve)}
