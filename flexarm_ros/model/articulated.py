"""The articulated-body solve of the integrator's Newton system, O(n) instead of O(n^3).

The Newton matrix of the HHT-alpha step (:func:`~flexarm_ros.model.newmark.integrate`) is the
flexible block of the mass matrix of eq. (5) plus a diagonal,

    S = A_ff(q) + diag(k),   k = (1 + alpha_H) (gamma_N h D + beta_N h^2 C),

and S x = b is exactly the forward dynamics of the chain at rest and without gravity, with the
drives prescribed at zero acceleration (hybrid dynamics) and the diagonal k acting like the
armature of each flexible joint: A_ff x = b - k x. Featherstone's articulated-body algorithm
solves it in one pass down the tree and one up, O(nj), without forming A_ff (composite bodies,
O(nj^2)) or factorising it (Cholesky, O(nf^3)). At rest and without gravity its bias terms
vanish; all spatial quantities are kept in the base frame {0} (about its origin), so no
coordinate transform is needed between a body and its parent: the articulated inertia a body
hands to its parent is added as it is.

Spatial vectors here are (angular; linear) 6-vectors in {0}: a motion (w; v_O) with v_O the
velocity of the body point at the origin of {0}, a force (n_O; F) with n_O the moment about that
origin. A body of mass m with centre of mass c and central inertia I_c (both in {0}) has the
spatial inertia [[I_c + m (|c|^2 1 - c c^T), m [c]x], [-m [c]x, m 1]]; a revolute joint with axis
z through p has the motion subspace s = (z; p x z), a prismatic one s = (0; z).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from flexarm_ros.model.jit import JIT, njit
from flexarm_ros.model.kernels import KernelModel


class ArticulatedData(NamedTuple):
    """The workspace of :func:`articulated_solve` for nj bodies (preallocated once per run):
    IA (nj, 6, 6) the articulated inertias (symmetric, the upper triangle kept), pA (nj, 6)
    the articulated forces, U (nj, 6) = IA s, D (nj,) = s . U + k, u (nj,) = b - s . pA,
    acc (nj, 6) the spatial accelerations; s (6,) a joint's motion subspace; inside (nj,) whether
    body j lies in the subtree of a free joint (its own or an ancestor's)."""

    IA: np.ndarray
    pA: np.ndarray
    U: np.ndarray
    D: np.ndarray
    u: np.ndarray
    acc: np.ndarray
    s: np.ndarray
    inside: np.ndarray


@njit(**JIT)
def articulated_data(nj: int) -> ArticulatedData:
    """A fresh :class:`ArticulatedData` for nj bodies."""
    return ArticulatedData(np.empty((nj, 6, 6)), np.empty((nj, 6)), np.empty((nj, 6)),
                           np.empty(nj), np.empty(nj), np.empty((nj, 6)), np.empty(6),
                           np.empty(nj, dtype=np.bool_))


@njit(**JIT, inline="always")  # a call kept as a call has an exit path that keeps the counts
def _add_body_inertia(mass, com, I, R, p, j: int, IA: np.ndarray) -> None:
    """IA[j] += the spatial inertia of body j (KernelModel's mass, com, inertia I) about the
    origin of {0}, in {0} (its upper triangle: the articulated inertias are symmetric and only
    r <= c is kept). Arrays indexed in place, no views or model fields taken per joint: each
    costs an atomic reference count."""
    m = mass[j]
    c0 = p[j, 0] + R[j, 0, 0] * com[j, 0] + R[j, 0, 1] * com[j, 1] + R[j, 0, 2] * com[j, 2]
    c1 = p[j, 1] + R[j, 1, 0] * com[j, 0] + R[j, 1, 1] * com[j, 1] + R[j, 1, 2] * com[j, 2]
    c2 = p[j, 2] + R[j, 2, 0] * com[j, 0] + R[j, 2, 1] * com[j, 1] + R[j, 2, 2] * com[j, 2]
    mc0, mc1, mc2 = m * c0, m * c1, m * c2
    cc = c0 * c0 + c1 * c1 + c2 * c2
    for r in range(3):  # R I R^T + m (|c|^2 1 - c c^T), upper left
        cr = c0 if r == 0 else (c1 if r == 1 else c2)
        for col in range(r, 3):
            acc = 0.0
            for k in range(3):
                acc += R[j, r, k] * (I[j, k, 0] * R[j, col, 0] + I[j, k, 1] * R[j, col, 1]
                                     + I[j, k, 2] * R[j, col, 2])
            acc -= (mc0 if col == 0 else (mc1 if col == 1 else mc2)) * cr
            if r == col:
                acc += m * cc
            IA[j, r, col] += acc
    # m [c]x (upper right); m 1 (lower right)
    IA[j, 0, 4] -= mc2
    IA[j, 0, 5] += mc1
    IA[j, 1, 3] += mc2
    IA[j, 1, 5] -= mc0
    IA[j, 2, 3] -= mc1
    IA[j, 2, 4] += mc0
    for r in range(3, 6):
        IA[j, r, r] += m


@njit(**JIT)
def _motion_axis(prismatic: bool, p, z, j: int, s: np.ndarray) -> None:
    """s = joint j's motion subspace in {0}: (z; p x z) if revolute, (0; z) if prismatic."""
    zx, zy, zz = z[j, 0], z[j, 1], z[j, 2]
    if prismatic:
        s[0] = s[1] = s[2] = 0.0
        s[3], s[4], s[5] = zx, zy, zz
    else:
        px, py, pz = p[j, 0], p[j, 1], p[j, 2]
        s[0], s[1], s[2] = zx, zy, zz
        s[3], s[4], s[5] = py * zz - pz * zy, pz * zx - px * zz, px * zy - py * zx


@njit(**JIT)
def articulated_solve(K: KernelModel, R, p, z, free: np.ndarray, k: np.ndarray, b: np.ndarray,
                      x: np.ndarray, w: ArticulatedData) -> bool:
    """Solve (A_ff(q) + diag(k_f)) x_f = b_f for the coordinates marked ``free`` (by q index;
    the others held at zero acceleration), by the articulated-body algorithm (module
    docstring); k, b, x are indexed like q (eq. 4), only their free entries are read/written.
    Needs the kinematics (R, p, z) of :func:`~flexarm_ros.model.kernels.fk` at q. The same
    matrix as the flexible block of :func:`~flexarm_ros.model.kernels.crba` plus diag(k);
    returns False if it is not positive definite (a free joint moving no mass, k = 0).

    Its three passes are a function each, every array used in its one loop (so numba's
    reference-count pruning removes the atomic counts of their arguments); the integrator's
    loop calls them itself. The two passes that divide are compiled with numba's NumPy error
    model: the divisors are the pivots D, positive where they are used, and the check for a
    division by zero that Python's model adds is an exit path that keeps the counts (~30
    atomic operations a call)."""
    articulated_reset(K, free, w)
    if not articulated_inertias(K, R, p, z, free, k, b, w):
        return False
    articulated_accelerations(K, p, z, free, x, w)
    return True


@njit(**JIT)
def articulated_reset(K: KernelModel, free: np.ndarray, w: ArticulatedData) -> None:
    """The first pass of :func:`articulated_solve`: which bodies take part (w.inside) and their
    articulated inertias and forces set to zero."""
    parent, qidx = K.parent, K.qidx
    IA, pA, inside = w.IA, w.pA, w.inside
    for j in range(qidx.shape[0]):  # bodies outside every free subtree (the drives) take no part
        inside[j] = free[qidx[j]] or (parent[j] >= 0 and inside[parent[j]])
        if not inside[j]:
            continue
        for r in range(6):
            pA[j, r] = 0.0
            for c in range(r, 6):
                IA[j, r, c] = 0.0


@njit(**JIT, error_model="numpy")  # no ZeroDivisionError path: see articulated_solve
def articulated_inertias(K: KernelModel, R, p, z, free: np.ndarray, k: np.ndarray,
                         b: np.ndarray, w: ArticulatedData) -> bool:
    """The second pass of :func:`articulated_solve`, from the leaves to the base: each body's
    articulated inertia and force handed to its parent (w.IA, pA, U, D, u); False as soon as a
    pivot D is not positive (the bodies after it are then skipped)."""
    parent, qidx, prismatic, mass, com, inertia = (K.parent, K.qidx, K.prismatic, K.mass, K.com,
                                                   K.inertia)
    IA, pA, U, D, u, s, inside = w.IA, w.pA, w.U, w.D, w.u, w.s, w.inside
    positive = True
    for j in range(qidx.shape[0] - 1, -1, -1):  # children first: their inertias are in IA[j]
        if not (positive and inside[j]):  # (no break: one way out of the loop, see above)
            continue
        if mass[j] != 0.0:
            _add_body_inertia(mass, com, inertia, R, p, j, IA)
        kj = qidx[j]
        pj = parent[j]
        if free[kj]:
            _motion_axis(prismatic[j], p, z, j, s)
            d = k[kj]
            uj = b[kj]
            for r in range(6):  # U = IA s from the upper triangle of the symmetric IA
                v = 0.0
                for c in range(r):
                    v += IA[j, c, r] * s[c]
                for c in range(r, 6):
                    v += IA[j, r, c] * s[c]
                U[j, r] = v
                d += s[r] * v
                uj -= s[r] * pA[j, r]
            positive = d > 0.0
            D[j], u[j] = d, uj
            if positive and pj >= 0 and inside[pj]:
                f = uj / d
                for r in range(6):
                    Ur = U[j, r]
                    Urd = Ur / d
                    pA[pj, r] += pA[j, r] + Ur * f
                    for c in range(r, 6):
                        IA[pj, r, c] += IA[j, r, c] - Urd * U[j, c]
        elif pj >= 0 and inside[pj]:  # a held joint hands its whole articulated body on
            for r in range(6):
                pA[pj, r] += pA[j, r]
                for c in range(r, 6):
                    IA[pj, r, c] += IA[j, r, c]
    return positive


@njit(**JIT, error_model="numpy")  # no ZeroDivisionError path: see articulated_solve
def articulated_accelerations(K: KernelModel, p, z, free: np.ndarray, x: np.ndarray,
                              w: ArticulatedData) -> None:
    """The third pass of :func:`articulated_solve`, from the base outwards (the base at rest):
    the free joints' accelerations x and the bodies' spatial accelerations w.acc."""
    parent, qidx, prismatic = K.parent, K.qidx, K.prismatic
    U, D, u, acc, s, inside = w.U, w.D, w.u, w.acc, w.s, w.inside
    for j in range(qidx.shape[0]):
        pj = parent[j]
        kj = qidx[j]
        if free[kj]:
            _motion_axis(prismatic[j], p, z, j, s)
            v = u[j]
            if pj >= 0:
                for r in range(6):
                    v -= U[j, r] * acc[pj, r]
            xj = v / D[j]
            x[kj] = xj
            for r in range(6):
                acc[j, r] = (acc[pj, r] if pj >= 0 else 0.0) + s[r] * xj
        else:
            for r in range(6):
                acc[j, r] = acc[pj, r] if pj >= 0 and inside[pj] else 0.0
