"""Points fixed in bodies along a simulated trajectory, compiled: P and the flexible links' ends,
deformed and of the rigid arm at the same drive values, for both variants (nonlinear: the
kinematics of eq. 2 at (theta, phi); linear, eq. 3: first order in phi about the rigid arm).
"""

from __future__ import annotations

import numpy as np

from flexarm_ros.model.jit import JIT, njit
from flexarm_ros.model.kernels import Coordinates, KernelModel, cross, fk, frame_buffers, points_into


@njit(**JIT)
def _flex_positions(coords: Coordinates) -> np.ndarray:
    """For each coordinate of q: its position in phi if it is flexible, else -1."""
    nq = coords.drive_index.shape[0] + coords.flex_index.shape[0]
    flex_of = np.full(nq, -1, dtype=np.int64)
    for i in range(coords.flex_index.shape[0]):
        flex_of[coords.flex_index[i]] = i
    return flex_of


@njit(**JIT)
def _linear_points(qidx, parent, flex_of, phi, k, p, z, bodies, X_rigid, k_rigid, X) -> None:
    """Row k of the linear variant's (eq. 3) deformed points X, first order in phi, from the
    rigid frames (p, z) and the rigid points (row k_rigid of X_rigid): x = x_rigid + sum_j z_j x
    (x_rigid - p_j) phi_j over the flexible joints j on the path from the base to the point's
    body (rows indexed in place: no row views, an atomic reference count each)."""
    for i in range(bodies.shape[0]):
        x0, x1, x2 = X_rigid[k_rigid, i, 0], X_rigid[k_rigid, i, 1], X_rigid[k_rigid, i, 2]
        y0, y1, y2 = x0, x1, x2
        j = bodies[i]
        while j >= 0:
            f = flex_of[qidx[j]]
            if f >= 0:
                ph = phi[k, f]
                c0, c1, c2 = cross(z[j, 0], z[j, 1], z[j, 2],
                                    x0 - p[j, 0], x1 - p[j, 1], x2 - p[j, 2])
                y0 += c0 * ph
                y1 += c1 * ph
                y2 += c2 * ph
            j = parent[j]
        X[k, i, 0], X[k, i, 1], X[k, i, 2] = y0, y1, y2


@njit(**JIT)
def deformed_points(K: KernelModel, coords: Coordinates, theta, phi, bodies, offsets, linear, X):
    """Along a trajectory, only the deformed points of :func:`trajectory_points`: X[k, i] the
    position in {0} of ``offsets[i]`` in body ``bodies[i]`` at (theta_k, phi_k). What an
    objective needs (P), at one forward kinematics per step instead of two for the nonlinear
    variant."""
    nq = coords.drive_index.shape[0] + coords.flex_index.shape[0]
    drive_idx, flex_idx = coords.drive_index, coords.flex_index
    R, p, z = frame_buffers(K.qidx.shape[0])
    q = np.zeros(nq)
    flex_of = _flex_positions(coords)
    qidx, parent = K.qidx, K.parent
    rigid = np.empty((1, bodies.shape[0], 3))
    for k in range(theta.shape[0]):
        for i in range(drive_idx.shape[0]):
            q[drive_idx[i]] = theta[k, i]
        for i in range(flex_idx.shape[0]):
            q[flex_idx[i]] = 0.0 if linear else phi[k, i]
        fk(K, q, R, p, z)
        if linear:
            points_into(R, p, bodies, offsets, rigid, 0)
            _linear_points(qidx, parent, flex_of, phi, k, p, z, bodies, rigid, 0, X)
        else:
            points_into(R, p, bodies, offsets, X, k)


@njit(**JIT)
def trajectory_points(K: KernelModel, coords: Coordinates, theta, phi, bodies, offsets, frames,
                      linear, X, X_rigid, R_rigid, deformed_given=False):
    """Along a trajectory: points fixed in bodies, deformed and rigid, and rigid frame rotations.

    For each step k: X[k, i] = position in {0} of ``offsets[i]`` in body ``bodies[i]`` at
    (theta_k, phi_k), X_rigid[k, i] the same at phi = 0 (the rigid arm at the same drive values),
    R_rigid[k, l] the rotation of body ``frames[l]`` at phi = 0. For the linear variant (eq. 3)
    the deformed positions are first order in phi: x = x_rigid + sum_j z_j x (x_rigid - p_j)
    phi_j over the flexible joints j on the path from the base to the point's body.
    ``deformed_given`` (nonlinear variant): X holds the deformed points already (the
    integrator's, :class:`~flexarm_ros.model.newmark.Response` ``points``, from the kinematics
    of its drive-moment pass at the same state): only the rigid ones are computed, one forward
    kinematics per step instead of two.
    """
    nj = K.qidx.shape[0]
    nq = coords.drive_index.shape[0] + coords.flex_index.shape[0]
    drive_idx, flex_idx, qidx, parent = coords.drive_index, coords.flex_index, K.qidx, K.parent
    R = np.empty((nj, 3, 3))
    p = np.empty((nj, 3))
    z = np.empty((nj, 3))
    q = np.zeros(nq)
    flex_of = _flex_positions(coords)
    for k in range(theta.shape[0]):
        for i in range(drive_idx.shape[0]):
            q[drive_idx[i]] = theta[k, i]
        for i in range(flex_idx.shape[0]):
            q[flex_idx[i]] = 0.0
        fk(K, q, R, p, z)
        points_into(R, p, bodies, offsets, X_rigid, k)
        for l in range(frames.shape[0]):
            for r in range(3):
                for c in range(3):
                    R_rigid[k, l, r, c] = R[frames[l], r, c]
        if linear:
            _linear_points(qidx, parent, flex_of, phi, k, p, z, bodies, X_rigid, k, X)
        elif not deformed_given:
            for i in range(flex_idx.shape[0]):
                q[flex_idx[i]] = phi[k, i]
            fk(K, q, R, p, z)
            points_into(R, p, bodies, offsets, X, k)


@njit(**JIT)
def tip_deflection(R_rigid: np.ndarray, rotation: np.ndarray, on_base: bool, X: np.ndarray,
                   X_rigid: np.ndarray, tip: np.ndarray) -> None:
    """tip[k] (K, 3): the deformed minus the rigid position of point 1 of :func:`trajectory_points`
    (the end of the first flexible link), in that link's undeformed frame R_ref^T (X[k, 1] -
    X_rigid[k, 1]), R_ref = R_rigid[k, 0] ``rotation`` (the rigid frame of its body times the
    link frame's fixed rotation in it), or ``rotation`` itself for a link frame on the base
    (``on_base``). One compiled loop instead of NumPy's batched product and einsum after it
    (sums in the same order: the same numbers)."""
    for k in range(tip.shape[0]):
        d0 = X[k, 1, 0] - X_rigid[k, 1, 0]
        d1 = X[k, 1, 1] - X_rigid[k, 1, 1]
        d2 = X[k, 1, 2] - X_rigid[k, 1, 2]
        for i in range(3):
            if on_base:
                r0, r1, r2 = rotation[0, i], rotation[1, i], rotation[2, i]
            else:
                r0 = r1 = r2 = 0.0
                for m in range(3):
                    r0 += R_rigid[k, 0, 0, m] * rotation[m, i]
                    r1 += R_rigid[k, 0, 1, m] * rotation[m, i]
                    r2 += R_rigid[k, 0, 2, m] * rotation[m, i]
            tip[k, i] = r0 * d0 + r1 * d1 + r2 * d2
