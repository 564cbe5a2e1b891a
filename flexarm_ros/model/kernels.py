"""Compiled kernels of the chain dynamics: kinematics, inverse dynamics, mass matrix, Newmark.

The manipulator discretised by the RFE method is a kinematic tree of single-axis joints, revolute
or prismatic (the three relative rotations of an rfe, eq. 2 = Rz(phi3) Ry(phi2) Rx(phi1), are
three revolute joints with massless frames between them; fixed joints are merged into their
parent body when the model is built). Its equations of motion (5),

    A(q) q'' + B(q, q') q' + C q + D q' = F(M) - G(q),

are never formed symbolically. Instead, as in Featherstone's algorithms, the left-hand side is
evaluated numerically:

* :func:`rnea` (recursive Newton-Euler) returns tau = A q'' + B q' + G for any (q, q', q''),
* :func:`crba` (composite rigid bodies) returns the mass matrix A(q),

both in the base frame with the homogeneous-transformation kinematics of :func:`fk`.
:func:`integrate` is the Newmark / HHT-alpha loop for the flexible coordinates with all drive
angles prescribed (kinematic input, eq. 6); it returns the drive moments M as a by-product.

The kernels take the model as a :class:`KernelModel` (arrays in chain order, built once by
:mod:`flexarm_ros.model`; ``parent[j] < j``), the split of q into drives and flexible coordinates
as :class:`Coordinates` and the integrator's constants as :class:`NewmarkSettings`. Gravity is a
vector g in {0} (m/s^2, e.g. (0, 0, -9.81)). They are compiled with numba when it is installed (a
5 s simulation then takes milliseconds); without numba the same code runs as plain Python.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

try:  # numba is optional: same code, interpreted, if it is missing or disabled
    from numba import njit
except ImportError:  # pragma: no cover - exercised only without numba

    def njit(*args, **kwargs):  # type: ignore[no-redef]
        if args and callable(args[0]):
            return args[0]
        return lambda f: f


def _defer_numba_blas_import() -> bool:
    """Keep numba's start-up from importing scipy.linalg (about 0.2 s, a tenth of a
    ``flexarm plan``; docs/BENCHMARKS.md, start-up).

    When numba's first kernel runs, ``numba.np.arraymath`` probes once whether a BLAS exists
    for ``np.dot`` and the like, by importing ``scipy.linalg.cython_blas`` (hence all of
    scipy.linalg). Here that probe runs with an ``ensure_blas`` that finds scipy without
    importing scipy.linalg and keeps numba's own guard against a BLAS of the wrong integer
    width; numba's own function is put back right after. The BLAS itself is bound where numba
    always binds it, when a kernel that uses it (the sensitivities' ``np.dot``) first runs or
    compiles. Returns whether the probe was deferred: on any other numba (no such function,
    arraymath imported already) nothing is changed."""
    import importlib.util
    import sys

    try:
        import numba.np.linalg as numba_linalg
    except ImportError:  # pragma: no cover - without numba
        return False
    real = getattr(numba_linalg, "ensure_blas", None)
    if real is None or "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules:
        return False

    def ensure_blas() -> None:
        if importlib.util.find_spec("scipy") is None:
            raise ImportError("scipy 0.16+ is required for linear algebra")
        guard = getattr(numba_linalg, "_check_lapack_int_width", None)
        if guard is not None:
            guard()

    numba_linalg.ensure_blas = ensure_blas
    try:
        import numba.np.arraymath  # noqa: F401  (runs the probe)
    finally:
        numba_linalg.ensure_blas = real
    return True


if njit.__module__.startswith("numba"):
    _defer_numba_blas_import()


JIT = {"cache": True, "fastmath": False, "nogil": True}

# Status codes of integrate()
OK, NOT_CONVERGED, NOT_FINITE = 0, 1, 2


class KernelModel(NamedTuple):
    """The chain as arrays, one row per joint j (= the body it moves), in chain order.

    parent: (nj,) int64, body of the parent (-1: the base {0}), always < j;
    qidx: (nj,) int64, index of joint j's coordinate in the eq. (4) vector q;
    prismatic: (nj,) bool, True: translation along the axis, False: rotation about it;
    axis: (nj, 3) unit axis in the joint frame; Rfix, pfix: (nj, 3, 3), (nj, 3) placement of the
    joint frame in the parent body's frame; mass (nj,), com (nj, 3) in the body frame, inertia
    (nj, 3, 3) about the centre of mass in body axes (mass 0: a massless intermediate frame).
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


class Coordinates(NamedTuple):
    """The split of q (eq. 4) into prescribed drives and flexible coordinates phi.

    drive_index (nd,), flex_index (nf,) int64 positions in q; stiffness, damping (nf,): the
    diagonals of C and D of eq. (5) on the flexible coordinates (N m/rad, N m s/rad).
    """

    drive_index: np.ndarray
    flex_index: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray


class NewmarkSettings(NamedTuple):
    """Constants of :func:`integrate`: step h (s), HHT alpha in [-1/3, 0] (0: trapezoidal
    Newmark), Newton tolerance on the position correction (rad) and iteration limit, the linear
    variant (eq. 3) flag and whether to compute the drive moments."""

    h: float
    hht_alpha: float
    tolerance: float
    max_iterations: int
    linear: bool
    with_moments: bool


@njit(**JIT)
def _rotation(a: np.ndarray, q: float, out: np.ndarray) -> None:
    """Rotation by q about the unit axis a (Rodrigues): out = I + sin q K + (1 - cos q) K^2."""
    s, c = math.sin(q), math.cos(q)
    v = 1.0 - c
    x, y, z = a[0], a[1], a[2]
    out[0, 0] = c + x * x * v
    out[0, 1] = x * y * v - z * s
    out[0, 2] = x * z * v + y * s
    out[1, 0] = y * x * v + z * s
    out[1, 1] = c + y * y * v
    out[1, 2] = y * z * v - x * s
    out[2, 0] = z * x * v - y * s
    out[2, 1] = z * y * v + x * s
    out[2, 2] = c + z * z * v


@njit(**JIT)
def fk(K: KernelModel, q: np.ndarray, R: np.ndarray, p: np.ndarray, z: np.ndarray) -> None:
    """Forward kinematics: body frames (R[j], p[j]) in {0} and joint axes z[j] in {0}.

    Body frame j = frame of its parent * fixed placement (Rfix, pfix) * the joint's motion
    (rotation about, or translation along, axis[j] by its coordinate): the product of
    homogeneous transformations of eq. (2) along the chain.
    """
    parent, qidx, prismatic, axis, Rfix, pfix = K.parent, K.qidx, K.prismatic, K.axis, K.Rfix, K.pfix
    nj = qidx.shape[0]
    Rj = np.empty((3, 3))
    eye = np.eye(3)
    origin = np.zeros(3)
    for j in range(nj):
        pj = parent[j]
        Rp = R[pj] if pj >= 0 else eye
        pp = p[pj] if pj >= 0 else origin
        for r in range(3):
            for c in range(3):
                R[j, r, c] = Rp[r, 0] * Rfix[j, 0, c] + Rp[r, 1] * Rfix[j, 1, c] + Rp[r, 2] * Rfix[j, 2, c]
        for r in range(3):
            p[j, r] = pp[r] + Rp[r, 0] * pfix[j, 0] + Rp[r, 1] * pfix[j, 1] + Rp[r, 2] * pfix[j, 2]
            z[j, r] = R[j, r, 0] * axis[j, 0] + R[j, r, 1] * axis[j, 1] + R[j, r, 2] * axis[j, 2]
        qj = q[qidx[j]]
        if prismatic[j]:
            for r in range(3):
                p[j, r] += z[j, r] * qj
            continue
        _rotation(axis[j], qj, Rj)
        for r in range(3):
            a0, a1, a2 = R[j, r, 0], R[j, r, 1], R[j, r, 2]
            for c in range(3):
                R[j, r, c] = a0 * Rj[0, c] + a1 * Rj[1, c] + a2 * Rj[2, c]


@njit(**JIT)
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(**JIT)
def rnea(K: KernelModel, q, qd, qdd, gravity: np.ndarray, R, p, z, tau: np.ndarray) -> None:
    """Inverse dynamics tau = A(q) q'' + B(q, q') q' + G(q) (eq. 5 without C, D and M).

    Recursive Newton-Euler in {0}: the forward pass propagates angular velocity w, angular
    acceleration e and the acceleration a of each body's origin from the base outwards (a
    revolute joint adds z q' to w and z q'' + w x z q' to e; a prismatic one adds
    z q'' + 2 w x z q' to a); gravity enters as the acceleration -g of the base. The backward
    pass sums each body's force m a_c and moment I e + w x I w with those of its children;
    tau_j is the moment about (revolute) or the force along (prismatic) joint j's axis. Needs the
    kinematics (R, p, z) of :func:`fk` at the same q; ``gravity`` is the vector g in {0}.
    ``tau`` is indexed like q (eq. 4).
    """
    parent, qidx, prismatic, mass, com, inertia = (K.parent, K.qidx, K.prismatic, K.mass, K.com,
                                                   K.inertia)
    nj = qidx.shape[0]
    W = np.empty((nj, 3))  # angular velocity of body j
    E = np.empty((nj, 3))  # angular acceleration
    Acc = np.empty((nj, 3))  # linear acceleration of the origin (gravity trick)
    F = np.empty((nj, 3))  # force on the subtree of j (own, then summed)
    N = np.empty((nj, 3))  # moment about the origin of j (own, then summed)
    for j in range(nj):
        pj = parent[j]
        if pj >= 0:
            w0, w1, w2 = W[pj, 0], W[pj, 1], W[pj, 2]
            e0, e1, e2 = E[pj, 0], E[pj, 1], E[pj, 2]
            a0, a1, a2 = Acc[pj, 0], Acc[pj, 1], Acc[pj, 2]
            px, py, pz = p[pj, 0], p[pj, 1], p[pj, 2]
        else:
            w0 = w1 = w2 = 0.0
            e0 = e1 = e2 = 0.0
            a0, a1, a2 = -gravity[0], -gravity[1], -gravity[2]
            px = py = pz = 0.0
        d0, d1, d2 = p[j, 0] - px, p[j, 1] - py, p[j, 2] - pz
        t0, t1, t2 = _cross(e0, e1, e2, d0, d1, d2)
        u0, u1, u2 = _cross(w0, w1, w2, d0, d1, d2)
        v0, v1, v2 = _cross(w0, w1, w2, u0, u1, u2)
        a0, a1, a2 = a0 + t0 + v0, a1 + t1 + v1, a2 + t2 + v2
        k = qidx[j]
        zx, zy, zz = z[j, 0], z[j, 1], z[j, 2]
        s0, s1, s2 = _cross(w0, w1, w2, zx * qd[k], zy * qd[k], zz * qd[k])
        if prismatic[j]:
            a0 += zx * qdd[k] + 2.0 * s0
            a1 += zy * qdd[k] + 2.0 * s1
            a2 += zz * qdd[k] + 2.0 * s2
        else:
            e0, e1, e2 = e0 + zx * qdd[k] + s0, e1 + zy * qdd[k] + s1, e2 + zz * qdd[k] + s2
            w0, w1, w2 = w0 + zx * qd[k], w1 + zy * qd[k], w2 + zz * qd[k]
        W[j, 0], W[j, 1], W[j, 2] = w0, w1, w2
        E[j, 0], E[j, 1], E[j, 2] = e0, e1, e2
        Acc[j, 0], Acc[j, 1], Acc[j, 2] = a0, a1, a2
        m = mass[j]
        if m == 0.0:
            F[j, 0] = F[j, 1] = F[j, 2] = 0.0
            N[j, 0] = N[j, 1] = N[j, 2] = 0.0
            continue
        Rj = R[j]
        c0 = Rj[0, 0] * com[j, 0] + Rj[0, 1] * com[j, 1] + Rj[0, 2] * com[j, 2]
        c1 = Rj[1, 0] * com[j, 0] + Rj[1, 1] * com[j, 1] + Rj[1, 2] * com[j, 2]
        c2 = Rj[2, 0] * com[j, 0] + Rj[2, 1] * com[j, 1] + Rj[2, 2] * com[j, 2]
        t0, t1, t2 = _cross(e0, e1, e2, c0, c1, c2)
        u0, u1, u2 = _cross(w0, w1, w2, c0, c1, c2)
        v0, v1, v2 = _cross(w0, w1, w2, u0, u1, u2)
        f0 = m * (a0 + t0 + v0)
        f1 = m * (a1 + t1 + v1)
        f2 = m * (a2 + t2 + v2)
        # body-frame angular velocity/acceleration, inertia product, back to {0}
        bw0 = Rj[0, 0] * w0 + Rj[1, 0] * w1 + Rj[2, 0] * w2
        bw1 = Rj[0, 1] * w0 + Rj[1, 1] * w1 + Rj[2, 1] * w2
        bw2 = Rj[0, 2] * w0 + Rj[1, 2] * w1 + Rj[2, 2] * w2
        be0 = Rj[0, 0] * e0 + Rj[1, 0] * e1 + Rj[2, 0] * e2
        be1 = Rj[0, 1] * e0 + Rj[1, 1] * e1 + Rj[2, 1] * e2
        be2 = Rj[0, 2] * e0 + Rj[1, 2] * e1 + Rj[2, 2] * e2
        I = inertia[j]
        h0 = I[0, 0] * bw0 + I[0, 1] * bw1 + I[0, 2] * bw2
        h1 = I[1, 0] * bw0 + I[1, 1] * bw1 + I[1, 2] * bw2
        h2 = I[2, 0] * bw0 + I[2, 1] * bw1 + I[2, 2] * bw2
        g0, g1, g2 = _cross(bw0, bw1, bw2, h0, h1, h2)
        n0 = I[0, 0] * be0 + I[0, 1] * be1 + I[0, 2] * be2 + g0
        n1 = I[1, 0] * be0 + I[1, 1] * be1 + I[1, 2] * be2 + g1
        n2 = I[2, 0] * be0 + I[2, 1] * be1 + I[2, 2] * be2 + g2
        x0, x1, x2 = _cross(c0, c1, c2, f0, f1, f2)
        F[j, 0], F[j, 1], F[j, 2] = f0, f1, f2
        N[j, 0] = Rj[0, 0] * n0 + Rj[0, 1] * n1 + Rj[0, 2] * n2 + x0
        N[j, 1] = Rj[1, 0] * n0 + Rj[1, 1] * n1 + Rj[1, 2] * n2 + x1
        N[j, 2] = Rj[2, 0] * n0 + Rj[2, 1] * n1 + Rj[2, 2] * n2 + x2
    for j in range(nj - 1, -1, -1):  # children have larger indices: all summed into N[j], F[j]
        if prismatic[j]:
            tau[qidx[j]] = z[j, 0] * F[j, 0] + z[j, 1] * F[j, 1] + z[j, 2] * F[j, 2]
        else:
            tau[qidx[j]] = z[j, 0] * N[j, 0] + z[j, 1] * N[j, 1] + z[j, 2] * N[j, 2]
        pj = parent[j]
        if pj >= 0:
            d0, d1, d2 = p[j, 0] - p[pj, 0], p[j, 1] - p[pj, 1], p[j, 2] - p[pj, 2]
            x0, x1, x2 = _cross(d0, d1, d2, F[j, 0], F[j, 1], F[j, 2])
            N[pj, 0] += N[j, 0] + x0
            N[pj, 1] += N[j, 1] + x1
            N[pj, 2] += N[j, 2] + x2
            F[pj, 0] += F[j, 0]
            F[pj, 1] += F[j, 1]
            F[pj, 2] += F[j, 2]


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
    _crba(K, R, p, z, A, np.ones(A.shape[0], dtype=np.bool_))


@njit(**JIT)
def _crba(K: KernelModel, R, p, z, A: np.ndarray, wanted: np.ndarray) -> None:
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
            N0, N1, N2 = _cross(s0, s1, s2, zx, zy, zz)
        else:
            px, py, pz = p[j, 0], p[j, 1], p[j, 2]
            F0, F1, F2 = _cross(zx, zy, zz, s0 - M * px, s1 - M * py, s2 - M * pz)
            u0, u1, u2 = _cross(zx, zy, zz, px, py, pz)
            v0, v1, v2 = _cross(s0, s1, s2, u0, u1, u2)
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
                x0, x1, x2 = _cross(p[i, 0], p[i, 1], p[i, 2], F0, F1, F2)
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


@njit(**JIT)
def _load_state(k, ph, phd, theta, theta_d, theta_dd, drive_idx, flex_idx, undeformed, q, qd, qdd):
    """Fill q, q', q'' (eq. 4 order) with the drive values of step k and the flexible state; the
    flexible accelerations in q'' are left as they are. ``undeformed`` puts phi = phi' = 0."""
    for i in range(drive_idx.shape[0]):
        q[drive_idx[i]] = theta[k, i]
        qd[drive_idx[i]] = theta_d[k, i]
        qdd[drive_idx[i]] = theta_dd[k, i]
    for i in range(flex_idx.shape[0]):
        q[flex_idx[i]] = 0.0 if undeformed else ph[i]
        qd[flex_idx[i]] = 0.0 if undeformed else phd[i]


@njit(**JIT)
def _cholesky_solve(S: np.ndarray, b: np.ndarray, x: np.ndarray) -> bool:
    """Solve S x = b for symmetric positive definite S in place (S is overwritten by its
    Cholesky factor). Returns False if S is not positive definite."""
    n = S.shape[0]
    for j in range(n):
        d = S[j, j]
        for k in range(j):
            d -= S[j, k] * S[j, k]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        S[j, j] = d
        for i in range(j + 1, n):
            v = S[i, j]
            for k in range(j):
                v -= S[i, k] * S[j, k]
            S[i, j] = v / d
    for i in range(n):
        v = b[i]
        for k in range(i):
            v -= S[i, k] * x[k]
        x[i] = v / S[i, i]
    for i in range(n - 1, -1, -1):
        v = x[i]
        for k in range(i + 1, n):
            v -= S[k, i] * x[k]
        x[i] = v / S[i, i]
    return True


@njit(**JIT)
def lu_factor(M, piv) -> bool:
    """In-place LU factorisation with partial pivoting (M = P L U); False if singular."""
    n = M.shape[0]
    for k in range(n):
        m = k
        big = abs(M[k, k])
        for i in range(k + 1, n):
            if abs(M[i, k]) > big:
                big = abs(M[i, k])
                m = i
        if not big > 0.0:
            return False
        piv[k] = m
        if m != k:
            for c in range(n):
                M[k, c], M[m, c] = M[m, c], M[k, c]
        for i in range(k + 1, n):
            M[i, k] /= M[k, k]
            f = M[i, k]
            if f != 0.0:
                for c in range(k + 1, n):
                    M[i, c] -= f * M[k, c]
    return True


@njit(**JIT)
def lu_solve(M, piv, B) -> None:
    """Solve (P L U) X = B in place for all columns of B (n, m)."""
    n = M.shape[0]
    m = B.shape[1]
    for k in range(n):
        if piv[k] != k:
            for c in range(m):
                B[k, c], B[piv[k], c] = B[piv[k], c], B[k, c]
    for i in range(n):
        for k in range(i):
            f = M[i, k]
            if f != 0.0:
                for c in range(m):
                    B[i, c] -= f * B[k, c]
    for i in range(n - 1, -1, -1):
        for k in range(i + 1, n):
            f = M[i, k]
            if f != 0.0:
                for c in range(m):
                    B[i, c] -= f * B[k, c]
        d = M[i, i]
        for c in range(m):
            B[i, c] /= d


@njit(**JIT)
def frame_buffers(nj: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Uninitialised R (nj, 3, 3), p (nj, 3), z (nj, 3) for :func:`fk`."""
    return np.empty((nj, 3, 3)), np.empty((nj, 3)), np.empty((nj, 3))


@njit(**JIT)
def _gravity_residual(K, coords, gravity, phi, q, R, p, z, zero, tau, r) -> None:
    """r = C phi + G_f(theta, phi) at the drive angles already in q (the statics of eq. 5)."""
    flex_idx = coords.flex_index
    for i in range(flex_idx.shape[0]):
        q[flex_idx[i]] = phi[i]
    fk(K, q, R, p, z)
    rnea(K, q, zero, zero, gravity, R, p, z, tau)
    for i in range(flex_idx.shape[0]):
        r[i] = coords.stiffness[i] * phi[i] + tau[flex_idx[i]]


@njit(**JIT)
def static_equilibrium(K: KernelModel, coords: Coordinates, gravity: np.ndarray,
                       theta: np.ndarray, linear: bool, tol: float, max_iter: int,
                       phi: np.ndarray) -> tuple[int, float]:
    """phi solving C phi + G_f(theta, phi) = 0 (eq. 5 at rest, drives held at theta), by
    Newton's method with a forward-difference tangent C + dG_f/dphi (step 1e-7 rad; the
    geometric stiffness of gravity). ``linear`` (eq. 3): G_f at phi = 0, one division by C.
    Writes phi; returns (Newton steps, or -1 if not converged in ``max_iter``; the last
    residual's largest entry, N m). Converged: the largest step < ``tol`` (rad) or the largest
    residual < ``tol`` x max C."""
    drive_idx, flex_idx, c_f = coords.drive_index, coords.flex_index, coords.stiffness
    nf = flex_idx.shape[0]
    nq = nf + drive_idx.shape[0]
    R, p, z = frame_buffers(K.qidx.shape[0])
    q = np.zeros(nq)
    zero = np.zeros(nq)
    tau = np.zeros(nq)
    r = np.empty(nf)
    r2 = np.empty(nf)
    e = np.empty(nf)
    J = np.empty((nf, nf))
    step = np.empty((nf, 1))
    piv = np.zeros(nf, dtype=np.int64)
    for i in range(drive_idx.shape[0]):
        q[drive_idx[i]] = theta[i]
    c_max = 0.0
    for i in range(nf):
        phi[i] = 0.0
        c_max = max(c_max, c_f[i])
    _gravity_residual(K, coords, gravity, phi, q, R, p, z, zero, tau, r)
    if linear:
        for i in range(nf):
            phi[i] = -r[i] / c_f[i]
        return 0, 0.0
    h = 1e-7
    for it in range(max_iter):
        for k in range(nf):
            for i in range(nf):
                e[i] = phi[i]
            e[k] += h
            _gravity_residual(K, coords, gravity, e, q, R, p, z, zero, tau, r2)
            for i in range(nf):
                J[i, k] = (r2[i] - r[i]) / h
        for i in range(nf):
            step[i, 0] = -r[i]
        if not lu_factor(J, piv):
            return -1, math.inf
        lu_solve(J, piv, step)
        big_step = 0.0
        for i in range(nf):
            phi[i] += step[i, 0]
            big_step = max(big_step, abs(step[i, 0]))
        _gravity_residual(K, coords, gravity, phi, q, R, p, z, zero, tau, r)
        big_r = 0.0
        for i in range(nf):
            big_r = max(big_r, abs(r[i]))
        if big_step < tol or big_r < tol * c_max:
            return it + 1, big_r
    big_r = 0.0
    for i in range(nf):
        big_r = max(big_r, abs(r[i]))
    return -1, big_r


@njit(**JIT)
def integrate(K: KernelModel, coords: Coordinates, gravity: np.ndarray, settings: NewmarkSettings,
              theta, theta_d, theta_dd, phi0, phid0, phi, phi_d, phi_dd, moments, iterations):
    """Newmark / HHT-alpha integration of eq. (5) with the drives prescribed (eq. 6).

    Unknowns are the flexible coordinates phi; the drive values theta(t_k) with their rates come
    from the drive functions (arrays of shape (steps + 1, nd)). Per step the HHT-alpha
    equilibrium (alpha_H = ``settings.hht_alpha``)

        A_ff phi''_{k+1} + (1 + alpha_H) f_{k+1} - alpha_H f_k = 0,
        f = [B q' + G]_f + A_f,theta theta'' + C phi + D phi',

    is solved by Newton iterations with the tangent A_ff + gamma_N h (1 + alpha_H) D +
    beta_N h^2 (1 + alpha_H) C (configuration-dependent parts of f are left out of the tangent:
    they are small against C). alpha_H = 0 is the trapezoidal Newmark rule (beta_N = 1/4,
    gamma_N = 1/2); for alpha_H < 0, beta_N = (1 - alpha_H)^2 / 4, gamma_N = 1/2 - alpha_H. The
    predictor extrapolates phi'' linearly; the iteration stops when the position correction
    beta_N h^2 |d phi''| <= tolerance; f_k of the next step is the last iterate's, updated exactly
    in its linear part C phi + D phi'.

    ``settings.linear`` selects the linear variant (eq. 3): A and the forcing are evaluated at the
    undeformed configuration phi = 0 with the velocity-product terms B q' dropped, so the
    equations are linear in phi (and miss the centrifugal stiffening/deflection, as the paper
    notes).

    Writes phi, phi_d, phi_dd, (if ``settings.with_moments``) the drive moments (steps + 1, nd)
    from the full nonlinear inverse dynamics at the simulated state, and the Newton iterations
    per step; returns (status, step index): status OK, NOT_CONVERGED or NOT_FINITE.
    """
    drive_idx, flex_idx, c_f, d_f = coords.drive_index, coords.flex_index, coords.stiffness, coords.damping
    h, hht_alpha, tol, max_iter = settings.h, settings.hht_alpha, settings.tolerance, settings.max_iterations
    linear, with_moments = settings.linear, settings.with_moments
    nf = flex_idx.shape[0]
    nd = drive_idx.shape[0]
    nq = nd + nf
    nj = K.qidx.shape[0]
    steps = theta.shape[0] - 1
    beta_n = 0.25 * (1.0 - hht_alpha) ** 2
    gamma_n = 0.5 - hht_alpha
    R = np.empty((nj, 3, 3))
    p = np.empty((nj, 3))
    z = np.empty((nj, 3))
    q = np.zeros(nq)
    qd = np.zeros(nq)
    qdd = np.zeros(nq)
    zero = np.zeros(nq)
    tau = np.zeros(nq)
    A = np.zeros((nq, nq))
    S = np.empty((nf, nf))
    r = np.empty(nf)
    delta = np.empty(nf)
    f_old = np.empty(nf)
    ph = np.empty(nf)
    phd = np.empty(nf)
    a_new = np.empty(nf)
    f_it = np.empty(nf)
    is_flex = np.zeros(nq, dtype=np.bool_)
    for i in range(nf):
        is_flex[flex_idx[i]] = True

    # --- initial accelerations: A_ff phi''_0 = -f_0
    for i in range(nf):
        phi[0, i] = phi0[i]
        phi_d[0, i] = phid0[i]
        qdd[flex_idx[i]] = 0.0
    _load_state(0, phi[0], phi_d[0], theta, theta_d, theta_dd, drive_idx, flex_idx, linear, q, qd, qdd)
    fk(K, q, R, p, z)
    rnea(K, q, zero if linear else qd, qdd, gravity, R, p, z, tau)
    _crba(K, R, p, z, A, is_flex)
    for i in range(nf):
        f_old[i] = tau[flex_idx[i]] + c_f[i] * phi[0, i] + d_f[i] * phi_d[0, i]
        r[i] = -f_old[i]
        for jj in range(nf):
            S[i, jj] = A[flex_idx[i], flex_idx[jj]]
    if not _cholesky_solve(S, r, delta):
        return NOT_FINITE, 0
    for i in range(nf):
        phi_dd[0, i] = delta[i]
    iterations[0] = 0
    if with_moments:
        for i in range(nf):
            qdd[flex_idx[i]] = delta[i]
        _load_state(0, phi[0], phi_d[0], theta, theta_d, theta_dd, drive_idx, flex_idx, False, q, qd, qdd)
        fk(K, q, R, p, z)
        rnea(K, q, qd, qdd, gravity, R, p, z, tau)
        for i in range(nd):
            moments[0, i] = tau[drive_idx[i]]

    for k in range(steps):
        for i in range(nf):  # predictor: linear extrapolation of phi''
            a_new[i] = 2.0 * phi_dd[k, i] - phi_dd[k - 1, i] if k > 0 else phi_dd[k, i]
        converged = False
        it = 0
        while it < max_iter:
            it += 1
            for i in range(nf):
                ph[i] = (phi[k, i] + h * phi_d[k, i]
                         + h * h * ((0.5 - beta_n) * phi_dd[k, i] + beta_n * a_new[i]))
                phd[i] = phi_d[k, i] + h * ((1.0 - gamma_n) * phi_dd[k, i] + gamma_n * a_new[i])
                qdd[flex_idx[i]] = 0.0
            _load_state(k + 1, ph, phd, theta, theta_d, theta_dd, drive_idx, flex_idx, linear, q, qd, qdd)
            fk(K, q, R, p, z)
            rnea(K, q, zero if linear else qd, qdd, gravity, R, p, z, tau)
            _crba(K, R, p, z, A, is_flex)
            for i in range(nf):
                fi = tau[flex_idx[i]] + c_f[i] * ph[i] + d_f[i] * phd[i]
                inert = 0.0
                for jj in range(nf):
                    Aij = A[flex_idx[i], flex_idx[jj]]
                    inert += Aij * a_new[jj]
                    S[i, jj] = Aij
                S[i, i] += (1.0 + hht_alpha) * (gamma_n * h * d_f[i] + beta_n * h * h * c_f[i])
                r[i] = -(inert + (1.0 + hht_alpha) * fi - hht_alpha * f_old[i])
                f_it[i] = fi  # f at this iterate, for the next step's f_old
            if not _cholesky_solve(S, r, delta):
                return NOT_FINITE, k + 1
            corr = 0.0
            for i in range(nf):
                a_new[i] += delta[i]
                corr = max(corr, abs(delta[i]) * beta_n * h * h)
            if not math.isfinite(corr):
                return NOT_FINITE, k + 1
            if corr <= tol:
                converged = True
                break
        # accept the step; f_{k+1} = f at the last iterate + the exact change of C phi + D phi'
        for i in range(nf):
            d_a = delta[i]
            phi_dd[k + 1, i] = a_new[i]
            phi[k + 1, i] = (
                phi[k, i] + h * phi_d[k, i] + h * h * ((0.5 - beta_n) * phi_dd[k, i] + beta_n * a_new[i])
            )
            phi_d[k + 1, i] = phi_d[k, i] + h * ((1.0 - gamma_n) * phi_dd[k, i] + gamma_n * a_new[i])
            f_old[i] = f_it[i] + c_f[i] * beta_n * h * h * d_a + d_f[i] * gamma_n * h * d_a
            if not math.isfinite(phi[k + 1, i]) or abs(phi[k + 1, i]) > 1e3:
                return NOT_FINITE, k + 1
        iterations[k + 1] = it
        if not converged:
            return NOT_CONVERGED, k + 1
        if with_moments:
            # drive moments M: full nonlinear inverse dynamics at the actual state, either variant
            for i in range(nf):
                qdd[flex_idx[i]] = a_new[i]
            _load_state(k + 1, phi[k + 1], phi_d[k + 1], theta, theta_d, theta_dd, drive_idx,
                        flex_idx, False, q, qd, qdd)
            fk(K, q, R, p, z)
            rnea(K, q, qd, qdd, gravity, R, p, z, tau)
            for i in range(nd):
                moments[k + 1, i] = tau[drive_idx[i]]
    return OK, steps


@njit(**JIT)
def _flex_positions(coords: Coordinates) -> np.ndarray:
    """For each coordinate of q: its position in phi if it is flexible, else -1."""
    nq = coords.drive_index.shape[0] + coords.flex_index.shape[0]
    flex_of = np.full(nq, -1, dtype=np.int64)
    for i in range(coords.flex_index.shape[0]):
        flex_of[coords.flex_index[i]] = i
    return flex_of


@njit(**JIT)
def _linear_points(qidx, parent, flex_of, phi_k, p, z, bodies, X_rigid_k, X_k) -> None:
    """The linear variant's (eq. 3) deformed points, first order in phi, from the rigid frames
    (p, z) and the rigid points: x = x_rigid + sum_j z_j x (x_rigid - p_j) phi_j over the
    flexible joints j on the path from the base to the point's body."""
    for i in range(bodies.shape[0]):
        x0, x1, x2 = X_rigid_k[i, 0], X_rigid_k[i, 1], X_rigid_k[i, 2]
        y0, y1, y2 = x0, x1, x2
        j = bodies[i]
        while j >= 0:
            f = flex_of[qidx[j]]
            if f >= 0:
                ph = phi_k[f]
                c0, c1, c2 = _cross(z[j, 0], z[j, 1], z[j, 2],
                                    x0 - p[j, 0], x1 - p[j, 1], x2 - p[j, 2])
                y0 += c0 * ph
                y1 += c1 * ph
                y2 += c2 * ph
            j = parent[j]
        X_k[i, 0], X_k[i, 1], X_k[i, 2] = y0, y1, y2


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
    npt = bodies.shape[0]
    rigid = np.empty((npt, 3))
    for k in range(theta.shape[0]):
        for i in range(drive_idx.shape[0]):
            q[drive_idx[i]] = theta[k, i]
        for i in range(flex_idx.shape[0]):
            q[flex_idx[i]] = 0.0 if linear else phi[k, i]
        fk(K, q, R, p, z)
        if linear:
            for i in range(npt):
                point(R, p, bodies[i], offsets[i], rigid[i])
            _linear_points(K.qidx, K.parent, flex_of, phi[k], p, z, bodies, rigid, X[k])
        else:
            for i in range(npt):
                point(R, p, bodies[i], offsets[i], X[k, i])


@njit(**JIT)
def trajectory_points(K: KernelModel, coords: Coordinates, theta, phi, bodies, offsets, frames,
                      linear, X, X_rigid, R_rigid):
    """Along a trajectory: points fixed in bodies, deformed and rigid, and rigid frame rotations.

    For each step k: X[k, i] = position in {0} of ``offsets[i]`` in body ``bodies[i]`` at
    (theta_k, phi_k), X_rigid[k, i] the same at phi = 0 (the rigid arm at the same drive values),
    R_rigid[k, l] the rotation of body ``frames[l]`` at phi = 0. For the linear variant (eq. 3)
    the deformed positions are first order in phi: x = x_rigid + sum_j z_j x (x_rigid - p_j)
    phi_j over the flexible joints j on the path from the base to the point's body.
    """
    nj = K.qidx.shape[0]
    nq = coords.drive_index.shape[0] + coords.flex_index.shape[0]
    drive_idx, flex_idx, qidx, parent = coords.drive_index, coords.flex_index, K.qidx, K.parent
    R = np.empty((nj, 3, 3))
    p = np.empty((nj, 3))
    z = np.empty((nj, 3))
    q = np.zeros(nq)
    flex_of = _flex_positions(coords)
    npt = bodies.shape[0]
    for k in range(theta.shape[0]):
        for i in range(drive_idx.shape[0]):
            q[drive_idx[i]] = theta[k, i]
        for i in range(flex_idx.shape[0]):
            q[flex_idx[i]] = 0.0
        fk(K, q, R, p, z)
        for i in range(npt):
            point(R, p, bodies[i], offsets[i], X_rigid[k, i])
        for l in range(frames.shape[0]):
            for r in range(3):
                for c in range(3):
                    R_rigid[k, l, r, c] = R[frames[l], r, c]
        if linear:
            _linear_points(qidx, parent, flex_of, phi[k], p, z, bodies, X_rigid[k], X[k])
        else:
            for i in range(flex_idx.shape[0]):
                q[flex_idx[i]] = phi[k, i]
            fk(K, q, R, p, z)
            for i in range(npt):
                point(R, p, bodies[i], offsets[i], X[k, i])
