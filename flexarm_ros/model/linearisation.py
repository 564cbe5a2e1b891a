"""The linearisation of one step for the forward sensitivities
(:mod:`flexarm_ros.model.sensitivities`): the derivatives of the flexible coordinates'
generalized forces tau_f(q, q', [theta'', 0]) (eq. 5) and of A_ff(q) a with respect to the
flexible state and the corrected drives, by forward differences of the recursive Newton-Euler
algorithm (:func:`linearise`), with the mass matrix's blocks A_ff, A_f,theta, into the blocks
of one (nf, width) array (:class:`Offsets`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from flexarm_ros.model.jit import JIT, njit
from flexarm_ros.model.kernels import (
    ChainData,
    Coordinates,
    KernelModel,
    chain_data,
    crba,
    fk,
    fk_from,
    frame_buffers,
    rnea_backward,
    rnea_forward,
    rnea_forward_from,
)

EPS = 1e-7  # rad, rad/s: forward-difference step of the RNEA derivatives


class Offsets(NamedTuple):
    """Column offsets of the blocks of one linearisation (an (nf, width) array, see
    :func:`linearise`): F_q, F_q', H_q, A_ff (nf columns each), F_theta, F_theta',
    A_f,theta, H_theta (nc each), and the width."""

    f_q: int
    f_qd: int
    h_q: int
    a_ff: int
    f_theta: int
    f_thetad: int
    a_ftheta: int
    h_theta: int
    width: int


class Scratch(NamedTuple):
    """Buffers of one thread's :func:`step_matrices`: the chain's (:class:`ChainData`), the base
    point's q'' (qz) and a second RNEA output (tau2), indexed like q (eq. 4); tau0, m0 (nf,)
    the base point's tau_f and A_ff a; the base point's kinematics R0, p0, z0 (as ChainData's)
    and its two RNEA forward passes (work arrays as ChainData.work): with its q', q'' and
    gravity (fwd0) and with q' = 0, q'' = qz, no gravity (fwdz, gravity0 = 0 g); body_of (nq,)
    the body whose joint each coordinate is: a difference in coordinate k recomputes the
    passes from that body on (:func:`linearise`)."""

    chain: ChainData
    qz: np.ndarray
    tau2: np.ndarray
    tau0: np.ndarray
    m0: np.ndarray
    R0: np.ndarray
    p0: np.ndarray
    z0: np.ndarray
    fwd0: np.ndarray
    fwdz: np.ndarray
    gravity0: np.ndarray
    body_of: np.ndarray


@njit(**JIT)
def blocks(nf: int, nc: int) -> Offsets:
    """The column offsets of the blocks of one linearisation (:class:`Offsets`)."""
    return Offsets(0, nf, 2 * nf, 3 * nf, 4 * nf, 4 * nf + nc, 4 * nf + 2 * nc, 4 * nf + 3 * nc,
                   4 * nf + 4 * nc)


@njit(**JIT)
def scratch(K: KernelModel, gravity: np.ndarray, nq: int, nf: int) -> Scratch:
    """Fresh :class:`Scratch` for the chain K with nq coordinates, nf flexible."""
    nj = K.qidx.shape[0]
    R0, p0, z0 = frame_buffers(nj)
    body_of = np.zeros(nq, dtype=np.int64)
    for j in range(nj):
        body_of[K.qidx[j]] = j
    return Scratch(chain_data(nj, nq), np.zeros(nq), np.zeros(nq), np.zeros(nf), np.zeros(nf),
                   R0, p0, z0, np.empty((5, nj, 3)), np.empty((5, nj, 3)), 0.0 * gravity, body_of)


@njit(**JIT)
def keep(src: np.ndarray, dst: np.ndarray, stop: int) -> None:
    """Rows (the second index: bodies) 0 .. stop - 1 of a work array (5, nj, 3) copied."""
    for a in range(src.shape[0]):
        for j in range(stop):
            for r in range(3):
                dst[a, j, r] = src[a, j, r]


@njit(**JIT)
def keep_frames(R: np.ndarray, p: np.ndarray, z: np.ndarray, R_to: np.ndarray,
                 p_to: np.ndarray, z_to: np.ndarray, stop: int) -> None:
    """The frames of bodies 0 .. stop - 1 (as :func:`fk` writes them) copied."""
    for j in range(stop):
        for r in range(3):
            for c in range(3):
                R_to[j, r, c] = R[j, r, c]
            p_to[j, r] = p[j, r]
            z_to[j, r] = z[j, r]


@njit(**JIT)
def linearise(K: KernelModel, coords: Coordinates, gravity: np.ndarray, run, k: int,
              cols: np.ndarray, exact: bool, s: Scratch, L: np.ndarray) -> None:
    """At the state of step k of ``run`` (a :class:`~flexarm_ros.model.sensitivities.Run`),
    into the blocks of L (:func:`blocks`): the derivatives of tau_f(q, q', [theta'', 0]) with
    respect to phi (F_q) and phi' (F_q') (both only if ``exact``), the corrected drives' angles
    (F_theta) and rates (F_theta'); A_ff and A_f,theta (corrected columns); and the
    derivatives of A_ff(q) a with respect to phi (H_q, if ``exact``) and the corrected drive
    angles (H_theta). Forward differences of the RNEA,
    step EPS, one RNEA per velocity direction, kinematics and two RNEA per position direction.

    A difference in the coordinate of body j changes the kinematics and the RNEA's forward pass
    from body j on only (its ancestors have smaller indices): those passes start at j, the rows
    before it those of the base point (kept in ``s``; the same numbers as whole passes), the
    backward pass over every body. Each difference starts from the base point exactly (a
    coordinate is reset to its value, not moved back by -EPS: until 2026-12-25 the later
    directions were differenced at a point moved by that rounding, dP within 3e-18 of these
    numbers). The passes are called here, not through
    :func:`~flexarm_ros.model.kernels.rnea_buffered` (whose arguments held across its calls
    cost numba's atomic reference counts: 18 a call, 54 calls a node)."""
    drive_idx, flex_idx = coords.drive_index, coords.flex_index
    th, thd, thdd = run.theta[k], run.theta_d[k], run.theta_dd[k]
    ph, phd, a = run.phi[k], run.phi_d[k], run.phi_dd[k]
    c = s.chain
    R, p, z, q, qd, qdd, qz, A, work = c.R, c.p, c.z, c.q, c.qd, c.qdd, s.qz, c.A, c.work
    R0, p0, z0, fwd0, fwdz, gravity0, body_of = s.R0, s.p0, s.z0, s.fwd0, s.fwdz, s.gravity0, s.body_of
    tau, tau2, tau0, m0, zero = c.tau, s.tau2, s.tau0, s.m0, c.zero
    nf = flex_idx.shape[0]
    nc = cols.shape[0]
    nj = K.qidx.shape[0]
    o = blocks(nf, nc)
    for i in range(drive_idx.shape[0]):
        q[drive_idx[i]] = th[i]
        qd[drive_idx[i]] = thd[i]
        qdd[drive_idx[i]] = thdd[i]
    for i in range(nf):
        q[flex_idx[i]] = ph[i]
        qd[flex_idx[i]] = phd[i]
        qdd[flex_idx[i]] = 0.0
    fk(K, q, R, p, z)
    keep_frames(R, p, z, R0, p0, z0, nj)
    rnea_forward(K, qd, qdd, gravity, R, p, z, work)
    keep(work, fwd0, nj)
    rnea_backward(K, p, z, tau, work)
    for i in range(nf):
        tau0[i] = tau[flex_idx[i]]
    crba(K, R, p, z, A)
    for i in range(nf):
        for j in range(nf):
            L[i, o.a_ff + j] = A[flex_idx[i], flex_idx[j]]
        for cc in range(nc):
            L[i, o.a_ftheta + cc] = A[flex_idx[i], drive_idx[cols[cc]]]
    # A_ff a at the base point (rnea with q' = 0, q'' = [0, a], no gravity: qz, zero)
    for i in range(qz.shape[0]):
        qz[i] = 0.0
    for i in range(nf):
        qz[flex_idx[i]] = a[i]
    for i in range(nf):
        acc = 0.0
        for j in range(nf):
            acc += L[i, o.a_ff + j] * a[j]
        m0[i] = acc
    rnea_forward(K, zero, qz, gravity0, R, p, z, fwdz)  # its forward pass at the base point
    nfd = nf if exact else 0
    # velocity directions (no change of the kinematics)
    for d in range(nfd + nc):
        kq = flex_idx[d] if d < nfd else drive_idx[cols[d - nfd]]
        col = o.f_qd + d if d < nfd else o.f_thetad + d - nfd
        first, base = body_of[kq], qd[kq]
        qd[kq] = base + EPS
        keep(fwd0, work, first)
        rnea_forward_from(K, qd, qdd, gravity, R, p, z, work, first)
        rnea_backward(K, p, z, tau2, work)
        qd[kq] = base  # exactly (base + EPS - EPS may differ from it in the last bit)
        for i in range(nf):
            L[i, col] = (tau2[flex_idx[i]] - tau0[i]) / EPS
    # position directions (kinematics recomputed)
    for d in range(nfd + nc):
        kq = flex_idx[d] if d < nfd else drive_idx[cols[d - nfd]]
        cf = o.f_q + d if d < nfd else o.f_theta + d - nfd
        ch = o.h_q + d if d < nfd else o.h_theta + d - nfd
        first, base = body_of[kq], q[kq]
        q[kq] = base + EPS
        keep_frames(R0, p0, z0, R, p, z, first)
        fk_from(K, q, R, p, z, first)
        keep(fwd0, work, first)
        rnea_forward_from(K, qd, qdd, gravity, R, p, z, work, first)
        rnea_backward(K, p, z, tau2, work)
        keep(fwdz, work, first)
        rnea_forward_from(K, zero, qz, gravity0, R, p, z, work, first)
        rnea_backward(K, p, z, tau, work)
        q[kq] = base
        for i in range(nf):
            L[i, cf] = (tau2[flex_idx[i]] - tau0[i]) / EPS
            L[i, ch] = (tau[flex_idx[i]] - m0[i]) / EPS
