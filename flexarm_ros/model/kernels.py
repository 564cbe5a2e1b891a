"""Compiled kernels of the chain dynamics: kinematics, inverse dynamics, mass matrix.

The manipulator discretised by the RFE method is a kinematic tree of single-axis joints, revolute
or prismatic (the three relative rotations of an rfe, eq. 2 = Rz(phi3) Ry(phi2) Rx(phi1), are
three revolute joints with massless frames between them; fixed joints are merged into their
parent body when the model is built). Its equations of motion (5),

    A(q) q'' + B(q, q') q' + C q + D q' = F(M) - G(q),

are never formed symbolically. Instead, as in Featherstone's algorithms, the left-hand side is
evaluated numerically:

* :func:`rnea` (recursive Newton-Euler) returns tau = A q'' + B q' + G for any (q, q', q''),
* :func:`crba` (composite rigid bodies) returns the mass matrix A(q),

both in the base frame with the homogeneous-transformation kinematics of :func:`fk`. The
algorithms built on them have a module each: the Newmark / HHT-alpha loop
(:mod:`~flexarm_ros.model.newmark`), the static equilibrium (:mod:`~flexarm_ros.model.statics`),
points along a trajectory (:mod:`~flexarm_ros.model.trajectory_points`), the forward
sensitivities (:mod:`~flexarm_ros.model.sensitivities`); the dense solvers they share are in
:mod:`~flexarm_ros.model.linalg`.

The kernels take the model as a :class:`KernelModel` (arrays in chain order, built once by
:mod:`flexarm_ros.model`; ``parent[j] < j``) and the split of q into drives and flexible
coordinates as :class:`Coordinates`. Gravity is a vector g in {0} (m/s^2, e.g. (0, 0, -9.81)).
They are compiled with numba when it is installed (:mod:`~flexarm_ros.model.jit`; a 5 s
simulation then takes milliseconds); without numba the same code runs as plain Python.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from flexarm_ros.model.jit import JIT, njit


class KernelModel(NamedTuple):
    """The chain as arrays, one row per joint j (= the body it moves), in chain order.

    parent: (nj,) int64, body of the parent (-1: the base {0}), always < j;
    qidx: (nj,) int64, index of joint j's coordinate in the eq. (4) vector q;
    prismatic: (nj,) bool, True: translation along the axis, False: rotation about it;
    axis: (nj, 3) unit axis in the joint frame; Rfix, pfix: (nj, 3, 3), (nj, 3) placement of the
    joint frame in the parent body's frame; mass (nj,), com (nj, 3) in the body frame, inertia
    (nj, 3, 3) about the centre of mass in body axes (mass 0: a massless intermediate frame);
    placement (nj,) int64, what the placement is (:func:`placement_kinds`): PLACED (any),
    ALIGNED (Rfix = 1) or COINCIDENT (Rfix = 1, pfix = 0: the second and third rotation of an
    rfe, eq. 2, about the same point as the first), so the kernels skip the products with 1 and 0.
    """

    parent: np.ndarray
    qidx: np.ndarray
    prismatic: np.ndarray
    axis: np.ndarray
    Rfix: np.ndarray
    pfix: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    placement: np.ndarray


PLACED, ALIGNED, COINCIDENT = 0, 1, 2  # KernelModel.placement


def placement_kinds(Rfix: np.ndarray, pfix: np.ndarray) -> np.ndarray:
    """KernelModel.placement for the fixed placements Rfix (nj, 3, 3), pfix (nj, 3): exactly
    the identity rotation, ALIGNED, and also no offset, COINCIDENT; else PLACED."""
    aligned = np.all(np.asarray(Rfix) == np.eye(3), axis=(1, 2))
    coincident = aligned & np.all(np.asarray(pfix) == 0.0, axis=1)
    return np.where(coincident, COINCIDENT, np.where(aligned, ALIGNED, PLACED)).astype(np.int64)


class Coordinates(NamedTuple):
    """The split of q (eq. 4) into prescribed drives and flexible coordinates phi.

    drive_index (nd,), flex_index (nf,) int64 positions in q; stiffness, damping (nf,): the
    diagonals of C and D of eq. (5) on the flexible coordinates (N m/rad, N m s/rad).
    """

    drive_index: np.ndarray
    flex_index: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray


@njit(**JIT)
def fk(K: KernelModel, q: np.ndarray, R: np.ndarray, p: np.ndarray, z: np.ndarray) -> None:
    """Forward kinematics of every body: :func:`fk_from` body 0 (see there)."""
    fk_from(K, q, R, p, z, 0)


@njit(inline="always", **JIT)
def fk_from(K: KernelModel, q: np.ndarray, R: np.ndarray, p: np.ndarray, z: np.ndarray,
            first: int) -> None:
    """Forward kinematics: body frames (R[j], p[j]) in {0} and joint axes z[j] in {0}.

    Body frame j = frame of its parent * fixed placement (Rfix, pfix) * the joint's motion
    (rotation about, or translation along, axis[j] by its coordinate): the product of
    homogeneous transformations of eq. (2) along the chain. The rotation by q about the unit
    axis a (Rodrigues, cos q I + sin q [a]x + (1 - cos q) a a^T) is applied to the placed
    frame T = R_parent Rfix row by row: row_r (T Rot) = cos q row_r + sin q (row_r x a) +
    (1 - cos q) (row_r . a) a, with row_r . a = z_r; no temporary arrays. A joint at exactly
    q = 0 (every flexible joint of the rigid arm, the linear variant's kinematics) is skipped:
    the rotation by 0 (cos 1, sin 0) and the translation by 0 leave the frame's numbers as they
    are, so the result is the same to the bit without the sine and cosine. Likewise an ALIGNED
    placement (``K.placement``) copies the parent's rotation instead of multiplying it by 1, and
    a COINCIDENT one its origin too (the products with 1 and 0 give the same numbers).
    ``first``: the frames from body ``first`` on alone, those before it as they are (a body's
    frame depends on its ancestors' only, which have smaller indices: after a change of
    coordinates of bodies >= first, the same numbers as the whole pass). Inlined into its
    callers (numba's ``inline="always"``): :func:`fk` is its loop from 0, compiled as before.
    """
    parent, qidx, prismatic, axis, Rfix, pfix = K.parent, K.qidx, K.prismatic, K.axis, K.Rfix, K.pfix
    placement = K.placement
    nj = qidx.shape[0]
    for j in range(first, nj):
        pj = parent[j]
        kind = placement[j]
        if pj >= 0 and kind != PLACED:
            for r in range(3):
                a0, a1, a2 = R[pj, r, 0], R[pj, r, 1], R[pj, r, 2]
                R[j, r, 0], R[j, r, 1], R[j, r, 2] = a0, a1, a2
                if kind == COINCIDENT:
                    p[j, r] = p[pj, r]
                else:
                    p[j, r] = p[pj, r] + a0 * pfix[j, 0] + a1 * pfix[j, 1] + a2 * pfix[j, 2]
        elif pj >= 0:
            for r in range(3):
                a0, a1, a2 = R[pj, r, 0], R[pj, r, 1], R[pj, r, 2]
                for c in range(3):
                    R[j, r, c] = a0 * Rfix[j, 0, c] + a1 * Rfix[j, 1, c] + a2 * Rfix[j, 2, c]
                p[j, r] = p[pj, r] + a0 * pfix[j, 0] + a1 * pfix[j, 1] + a2 * pfix[j, 2]
        else:
            for r in range(3):
                for c in range(3):
                    R[j, r, c] = Rfix[j, r, c]
                p[j, r] = pfix[j, r]
        x, y, w = axis[j, 0], axis[j, 1], axis[j, 2]
        for r in range(3):
            z[j, r] = R[j, r, 0] * x + R[j, r, 1] * y + R[j, r, 2] * w
        qj = q[qidx[j]]
        if qj == 0.0:  # no motion: the placed frame as it is (bit-identical to the rotation by 0)
            continue
        if prismatic[j]:
            for r in range(3):
                p[j, r] += z[j, r] * qj
            continue
        sq, cq = math.sin(qj), math.cos(qj)
        vq = 1.0 - cq
        for r in range(3):
            t0, t1, t2 = R[j, r, 0], R[j, r, 1], R[j, r, 2]
            zr = vq * z[j, r]
            R[j, r, 0] = cq * t0 + sq * (t1 * w - t2 * y) + zr * x
            R[j, r, 1] = cq * t1 + sq * (t2 * x - t0 * w) + zr * y
            R[j, r, 2] = cq * t2 + sq * (t0 * y - t1 * x) + zr * w


@njit(**JIT)
def cross(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float,
          ) -> tuple[float, float, float]:
    """The cross product (a0, a1, a2) x (b0, b1, b2), componentwise."""
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(**JIT)
def rnea(K: KernelModel, q, qd, qdd, gravity: np.ndarray, R, p, z, tau: np.ndarray) -> None:
    """Inverse dynamics tau = A(q) q'' + B(q, q') q' + G(q) (eq. 5 without C, D and M).

    Recursive Newton-Euler in {0}: the forward pass propagates angular velocity w, angular
    acceleration e and the acceleration a of each body's origin from the base outwards (a
    revolute joint adds z q' to w and z q'' + w x z q' to e; a prismatic one adds
    z q'' + 2 w x z q' to a); gravity enters as the acceleration -g of the base. The backward
    pass sums each body's force m a_c and moment I e + w x I w with those of its children;
    tau_j is the moment about (revolute) or the force along (prismatic) joint j's axis. Where a
    body's origin coincides with its parent's (an rfe's second and third rotation, eq. 2) the
    lever-arm products are exactly zero and skipped (the same numbers). Needs the
    kinematics (R, p, z) of :func:`fk` at the same q; ``gravity`` is the vector g in {0}.
    ``tau`` is indexed like q (eq. 4).
    """
    rnea_buffered(K, q, qd, qdd, gravity, R, p, z, tau, np.empty((5, K.qidx.shape[0], 3)))


@njit(**JIT)
def rnea_buffered(K: KernelModel, q, qd, qdd, gravity: np.ndarray, R, p, z, tau: np.ndarray,
                  work: np.ndarray) -> None:
    """:func:`rnea` with its work arrays passed in (``work`` (5, nj, 3), e.g. ChainData.work):
    allocation-free. The two passes are a function each (:func:`rnea_forward`,
    :func:`rnea_backward`), every array used in its one loop: numba's reference-count pruning
    then removes the atomic counts of their arguments (an array whose last use is before the
    end of a loop keeps its count, an atomic operation per call and array). The integrator's
    loop calls the two passes itself: this function keeps ~18 counted arguments across a
    call."""
    rnea_forward(K, qd, qdd, gravity, R, p, z, work)
    rnea_backward(K, p, z, tau, work)


@njit(**JIT)
def rnea_forward(K: KernelModel, qd, qdd, gravity: np.ndarray, R, p, z, work: np.ndarray,
                 ) -> None:
    """The forward pass of :func:`rnea_buffered`: each body's velocity, accelerations and own
    force and moment into ``work`` (:func:`rnea_forward_from` body 0)."""
    rnea_forward_from(K, qd, qdd, gravity, R, p, z, work, 0)


@njit(inline="always", **JIT)
def rnea_forward_from(K: KernelModel, qd, qdd, gravity: np.ndarray, R, p, z, work: np.ndarray,
                      first: int) -> None:
    """The forward pass of :func:`rnea_buffered` from body ``first`` on, the rows of ``work``
    before it those of a forward pass at the same inputs of those bodies (as
    :func:`fk_from`'s ``first``; inlined into its callers likewise)."""
    parent, qidx, prismatic, mass, com, inertia = (K.parent, K.qidx, K.prismatic, K.mass, K.com,
                                                   K.inertia)
    nj = qidx.shape[0]
    # work[0, j]: angular velocity of body j, work[1, j] its angular acceleration, work[2, j]
    # the linear acceleration of its origin (gravity trick), work[3, j] the force on the subtree
    # of j and work[4, j] the moment about the origin of j (own, then summed); indexed in place,
    # no row views (each would cost an atomic reference count per call)
    for j in range(first, nj):
        pj = parent[j]
        if pj >= 0:
            w0, w1, w2 = work[0, pj, 0], work[0, pj, 1], work[0, pj, 2]
            e0, e1, e2 = work[1, pj, 0], work[1, pj, 1], work[1, pj, 2]
            a0, a1, a2 = work[2, pj, 0], work[2, pj, 1], work[2, pj, 2]
            px, py, pz = p[pj, 0], p[pj, 1], p[pj, 2]
        else:
            w0 = w1 = w2 = 0.0
            e0 = e1 = e2 = 0.0
            a0, a1, a2 = -gravity[0], -gravity[1], -gravity[2]
            px = py = pz = 0.0
        d0, d1, d2 = p[j, 0] - px, p[j, 1] - py, p[j, 2] - pz
        if d0 != 0.0 or d1 != 0.0 or d2 != 0.0:  # else the lever-arm terms are exactly 0
            t0, t1, t2 = cross(e0, e1, e2, d0, d1, d2)
            u0, u1, u2 = cross(w0, w1, w2, d0, d1, d2)
            v0, v1, v2 = cross(w0, w1, w2, u0, u1, u2)
            a0, a1, a2 = a0 + t0 + v0, a1 + t1 + v1, a2 + t2 + v2
        k = qidx[j]
        zx, zy, zz = z[j, 0], z[j, 1], z[j, 2]
        s0, s1, s2 = cross(w0, w1, w2, zx * qd[k], zy * qd[k], zz * qd[k])
        if prismatic[j]:
            a0 += zx * qdd[k] + 2.0 * s0
            a1 += zy * qdd[k] + 2.0 * s1
            a2 += zz * qdd[k] + 2.0 * s2
        else:
            e0, e1, e2 = e0 + zx * qdd[k] + s0, e1 + zy * qdd[k] + s1, e2 + zz * qdd[k] + s2
            w0, w1, w2 = w0 + zx * qd[k], w1 + zy * qd[k], w2 + zz * qd[k]
        work[0, j, 0], work[0, j, 1], work[0, j, 2] = w0, w1, w2
        work[1, j, 0], work[1, j, 1], work[1, j, 2] = e0, e1, e2
        work[2, j, 0], work[2, j, 1], work[2, j, 2] = a0, a1, a2
        m = mass[j]
        if m == 0.0:
            work[3, j, 0] = work[3, j, 1] = work[3, j, 2] = 0.0
            work[4, j, 0] = work[4, j, 1] = work[4, j, 2] = 0.0
            continue
        c0 = R[j, 0, 0] * com[j, 0] + R[j, 0, 1] * com[j, 1] + R[j, 0, 2] * com[j, 2]
        c1 = R[j, 1, 0] * com[j, 0] + R[j, 1, 1] * com[j, 1] + R[j, 1, 2] * com[j, 2]
        c2 = R[j, 2, 0] * com[j, 0] + R[j, 2, 1] * com[j, 1] + R[j, 2, 2] * com[j, 2]
        t0, t1, t2 = cross(e0, e1, e2, c0, c1, c2)
        u0, u1, u2 = cross(w0, w1, w2, c0, c1, c2)
        v0, v1, v2 = cross(w0, w1, w2, u0, u1, u2)
        f0 = m * (a0 + t0 + v0)
        f1 = m * (a1 + t1 + v1)
        f2 = m * (a2 + t2 + v2)
        # body-frame angular velocity/acceleration, inertia product, back to {0}
        bw0 = R[j, 0, 0] * w0 + R[j, 1, 0] * w1 + R[j, 2, 0] * w2
        bw1 = R[j, 0, 1] * w0 + R[j, 1, 1] * w1 + R[j, 2, 1] * w2
        bw2 = R[j, 0, 2] * w0 + R[j, 1, 2] * w1 + R[j, 2, 2] * w2
        be0 = R[j, 0, 0] * e0 + R[j, 1, 0] * e1 + R[j, 2, 0] * e2
        be1 = R[j, 0, 1] * e0 + R[j, 1, 1] * e1 + R[j, 2, 1] * e2
        be2 = R[j, 0, 2] * e0 + R[j, 1, 2] * e1 + R[j, 2, 2] * e2
        h0 = inertia[j, 0, 0] * bw0 + inertia[j, 0, 1] * bw1 + inertia[j, 0, 2] * bw2
        h1 = inertia[j, 1, 0] * bw0 + inertia[j, 1, 1] * bw1 + inertia[j, 1, 2] * bw2
        h2 = inertia[j, 2, 0] * bw0 + inertia[j, 2, 1] * bw1 + inertia[j, 2, 2] * bw2
        g0, g1, g2 = cross(bw0, bw1, bw2, h0, h1, h2)
        n0 = inertia[j, 0, 0] * be0 + inertia[j, 0, 1] * be1 + inertia[j, 0, 2] * be2 + g0
        n1 = inertia[j, 1, 0] * be0 + inertia[j, 1, 1] * be1 + inertia[j, 1, 2] * be2 + g1
        n2 = inertia[j, 2, 0] * be0 + inertia[j, 2, 1] * be1 + inertia[j, 2, 2] * be2 + g2
        x0, x1, x2 = cross(c0, c1, c2, f0, f1, f2)
        work[3, j, 0], work[3, j, 1], work[3, j, 2] = f0, f1, f2
        work[4, j, 0] = R[j, 0, 0] * n0 + R[j, 0, 1] * n1 + R[j, 0, 2] * n2 + x0
        work[4, j, 1] = R[j, 1, 0] * n0 + R[j, 1, 1] * n1 + R[j, 1, 2] * n2 + x1
        work[4, j, 2] = R[j, 2, 0] * n0 + R[j, 2, 1] * n1 + R[j, 2, 2] * n2 + x2


@njit(**JIT)
def rnea_backward(K: KernelModel, p, z, tau: np.ndarray, work: np.ndarray) -> None:
    """The backward pass of :func:`rnea_buffered`: the forces and moments of ``work`` summed
    from the leaves to the base, tau their components along the joint axes."""
    parent, qidx, prismatic = K.parent, K.qidx, K.prismatic
    for j in range(qidx.shape[0] - 1, -1, -1):  # children have larger indices: summed into j
        if prismatic[j]:
            tau[qidx[j]] = z[j, 0] * work[3, j, 0] + z[j, 1] * work[3, j, 1] + z[j, 2] * work[3, j, 2]
        else:
            tau[qidx[j]] = z[j, 0] * work[4, j, 0] + z[j, 1] * work[4, j, 1] + z[j, 2] * work[4, j, 2]
        pj = parent[j]
        if pj >= 0:
            d0, d1, d2 = p[j, 0] - p[pj, 0], p[j, 1] - p[pj, 1], p[j, 2] - p[pj, 2]
            if d0 != 0.0 or d1 != 0.0 or d2 != 0.0:
                x0, x1, x2 = cross(d0, d1, d2, work[3, j, 0], work[3, j, 1], work[3, j, 2])
                work[4, pj, 0] += work[4, j, 0] + x0
                work[4, pj, 1] += work[4, j, 1] + x1
                work[4, pj, 2] += work[4, j, 2] + x2
            else:  # coincident origins (an rfe's second and third rotation): no lever arm
                work[4, pj, 0] += work[4, j, 0]
                work[4, pj, 1] += work[4, j, 1]
                work[4, pj, 2] += work[4, j, 2]
            work[3, pj, 0] += work[3, j, 0]
            work[3, pj, 1] += work[3, j, 1]
            work[3, pj, 2] += work[3, j, 2]


@njit(**JIT)
def crba(K: KernelModel, R, p, z, A: np.ndarray) -> None:
    """Mass matrix A(q) of eq. (5) by composite rigid bodies, indexed like q.

    For the composite of the subtree of body j (mass M, first moment s, inertia J_o about the
    origin of {0}) a unit acceleration of joint j produces, if revolute, the force
    F = z_j x (s - M p_j) and the moment about the origin N_o = J_o z_j - s x (z_j x p_j); if
    prismatic, F = M z_j and N_o = s x z_j. Then A_ij = z_i . (N_o - p_i x F) for a revolute and
    z_i . F for a prismatic ancestor i of j (and i = j). Entries of coordinates on different
    branches of a tree are zero and not written: allocate A with zeros.
    """
    crba_block(K, R, p, z, A, np.ones(A.shape[0], dtype=np.bool_))


@njit(**JIT)
def crba_block(K: KernelModel, R, p, z, A: np.ndarray, wanted: np.ndarray) -> None:
    """:func:`crba` writing only the entries A_ij with both coordinates ``wanted`` (by q index):
    the integrator needs the flexible block A_ff alone."""
    parent, qidx, prismatic, mass, com, inertia = (K.parent, K.qidx, K.prismatic, K.mass, K.com,
                                                   K.inertia)
    nj = qidx.shape[0]
    Mc = np.zeros(nj)
    sc = np.zeros((nj, 3))
    Jc = np.zeros((nj, 3, 3))
    Iw = np.empty((3, 3))
    for j in range(nj - 1, -1, -1):
        m = mass[j]
        J = Jc[j]
        if m != 0.0:
            Rj = R[j]
            c0 = p[j, 0] + Rj[0, 0] * com[j, 0] + Rj[0, 1] * com[j, 1] + Rj[0, 2] * com[j, 2]
            c1 = p[j, 1] + Rj[1, 0] * com[j, 0] + Rj[1, 1] * com[j, 1] + Rj[1, 2] * com[j, 2]
            c2 = p[j, 2] + Rj[2, 0] * com[j, 0] + Rj[2, 1] * com[j, 1] + Rj[2, 2] * com[j, 2]
            I = inertia[j]
            for r in range(3):
                for c in range(3):
                    acc = 0.0
                    for k in range(3):
                        acc += Rj[r, k] * (I[k, 0] * Rj[c, 0] + I[k, 1] * Rj[c, 1] + I[k, 2] * Rj[c, 2])
                    Iw[r, c] = acc
            cc = c0 * c0 + c1 * c1 + c2 * c2
            J[0, 0] += Iw[0, 0] + m * (cc - c0 * c0)
            J[1, 1] += Iw[1, 1] + m * (cc - c1 * c1)
            J[2, 2] += Iw[2, 2] + m * (cc - c2 * c2)
            J[0, 1] += Iw[0, 1] - m * c0 * c1
            J[0, 2] += Iw[0, 2] - m * c0 * c2
            J[1, 2] += Iw[1, 2] - m * c1 * c2
            J[1, 0] = J[0, 1]
            J[2, 0] = J[0, 2]
            J[2, 1] = J[1, 2]
            Mc[j] += m
            sc[j, 0] += m * c0
            sc[j, 1] += m * c1
            sc[j, 2] += m * c2
        M = Mc[j]
        s0, s1, s2 = sc[j, 0], sc[j, 1], sc[j, 2]
        zx, zy, zz = z[j, 0], z[j, 1], z[j, 2]
        if prismatic[j]:
            F0, F1, F2 = M * zx, M * zy, M * zz
            N0, N1, N2 = cross(s0, s1, s2, zx, zy, zz)
        else:
            px, py, pz = p[j, 0], p[j, 1], p[j, 2]
            F0, F1, F2 = cross(zx, zy, zz, s0 - M * px, s1 - M * py, s2 - M * pz)
            u0, u1, u2 = cross(zx, zy, zz, px, py, pz)
            v0, v1, v2 = cross(s0, s1, s2, u0, u1, u2)
            N0 = J[0, 0] * zx + J[0, 1] * zy + J[0, 2] * zz - v0
            N1 = J[1, 0] * zx + J[1, 1] * zy + J[1, 2] * zz - v1
            N2 = J[2, 0] * zx + J[2, 1] * zy + J[2, 2] * zz - v2
        kj = qidx[j]
        i = j if wanted[kj] else -1
        while i >= 0:
            if not wanted[qidx[i]]:
                i = parent[i]
                continue
            if prismatic[i]:
                a = z[i, 0] * F0 + z[i, 1] * F1 + z[i, 2] * F2
            else:
                x0, x1, x2 = cross(p[i, 0], p[i, 1], p[i, 2], F0, F1, F2)
                a = z[i, 0] * (N0 - x0) + z[i, 1] * (N1 - x1) + z[i, 2] * (N2 - x2)
            ki = qidx[i]
            A[ki, kj] = a
            A[kj, ki] = a
            i = parent[i]
        pj = parent[j]
        if pj >= 0:  # the subtree of j joins its parent's composite
            Mc[pj] += M
            sc[pj, 0] += s0
            sc[pj, 1] += s1
            sc[pj, 2] += s2
            for r in range(3):
                for c in range(3):
                    Jc[pj, r, c] += J[r, c]


@njit(**JIT)
def point(R, p, body: int, offset: np.ndarray, out: np.ndarray) -> None:
    """Position in {0} of a point fixed in a body (e.g. P on link 4)."""
    for r in range(3):
        out[r] = (
            p[body, r] + R[body, r, 0] * offset[0] + R[body, r, 1] * offset[1] + R[body, r, 2] * offset[2]
        )


@njit(**JIT)
def points_into(R, p, bodies: np.ndarray, offsets: np.ndarray, X: np.ndarray, k: int) -> None:
    """X[k, i] = the position in {0} of the point ``offsets[i]`` fixed in body ``bodies[i]``,
    for every i < X.shape[1] (:func:`point` for a row of points, indexed in place: no row views,
    which would cost an atomic reference count each per call)."""
    for i in range(X.shape[1]):
        j = bodies[i]
        for r in range(3):
            X[k, i, r] = (p[j, r] + R[j, r, 0] * offsets[i, 0] + R[j, r, 1] * offsets[i, 1]
                          + R[j, r, 2] * offsets[i, 2])


@njit(**JIT)
def potential_gravity(K: KernelModel, R, p, gravity: np.ndarray) -> float:
    """Gravitational potential energy V = -sum m g . c of all bodies (c: centre of mass in {0})."""
    mass, com = K.mass, K.com
    V = 0.0
    for j in range(mass.shape[0]):
        if mass[j] != 0.0:
            for r in range(3):
                cr = p[j, r] + R[j, r, 0] * com[j, 0] + R[j, r, 1] * com[j, 1] + R[j, r, 2] * com[j, 2]
                V -= mass[j] * gravity[r] * cr
    return V


class ChainData(NamedTuple):
    """The workspace of evaluating the chain (Pinocchio's ``Data``): the kinematics R (nj, 3, 3),
    p, z (nj, 3) of :func:`fk`; q, q', q'', a zero vector and the RNEA output tau (nq,), indexed
    like q; the mass matrix A (nq, nq); the work arrays of :func:`rnea_buffered` (5, nj, 3).
    Allocated once per kernel call, never shared."""

    R: np.ndarray
    p: np.ndarray
    z: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    zero: np.ndarray
    tau: np.ndarray
    A: np.ndarray
    work: np.ndarray


@njit(**JIT)
def chain_data(nj: int, nq: int) -> ChainData:
    """A fresh :class:`ChainData` for nj bodies and nq coordinates (all zero but R, p, z)."""
    R, p, z = frame_buffers(nj)
    return ChainData(R, p, z, np.zeros(nq), np.zeros(nq), np.zeros(nq), np.zeros(nq), np.zeros(nq),
                     np.zeros((nq, nq)), np.empty((5, nj, 3)))


@njit(**JIT)
def frame_buffers(nj: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Uninitialised R (nj, 3, 3), p (nj, 3), z (nj, 3) for :func:`fk`."""
    return np.empty((nj, 3, 3)), np.empty((nj, 3)), np.empty((nj, 3))
