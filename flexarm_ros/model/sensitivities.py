"""Forward sensitivities of a simulation with respect to parameters of the drive functions.

The planner's corrections (eq. 9) enter the simulation only through the prescribed drive angles,
rates and accelerations u_k = (theta_k, theta'_k, theta''_k) of eq. (6), linearly: du_k/dx is
known (the spline basis). Differentiating the converged HHT-alpha step of
:func:`flexarm_ros.model.kernels.integrate`,

    R_{k+1} = A_ff(q_{k+1}) a_{k+1} + (1 + alpha) f_{k+1} - alpha f_k = 0,
    f = tau_f(q, q', [theta'', 0]) + C phi + D phi',
    phi_{k+1} = phi_k + h phi'_k + h^2 ((1/2 - beta) a_k + beta a_{k+1}),
    phi'_{k+1} = phi'_k + h ((1 - gamma) a_k + gamma a_{k+1}),

with respect to x gives one linear system per step for Phi''_{k+1} = d a_{k+1} / dx,

    T (Phi''_{k+1}) = -(dR/dstate_k . dstate_k/dx + dR/du_{k+1} du_{k+1}/dx - alpha df_k/dx),
    T = A_ff + beta h^2 (G_q + (1 + alpha) C) + gamma h (G_q' + (1 + alpha) D),

whose matrix T is factorised once per step and back-substituted for all parameters at once
(forward sensitivities; Phi and Phi' then follow from the Newmark relations). G_q, G_q' are the
configuration- and velocity-dependent parts of the tangent (geometric stiffness of gravity and of
the motion, gyroscopic terms), which the integrator's Newton iteration leaves out; here they are
included (``exact=True``) by forward differences of the recursive Newton-Euler algorithm per
coordinate (step 1e-7), or left out like the integrator does (``exact=False``: cheaper, the
derivative of a slightly different map). The derivatives with respect to the drive inputs
(dtau_f/dtheta, dtau_f/dtheta' by the same differences; dtau_f/dtheta'' = A_f,theta exactly from
the mass matrix) are always included.

The output is dP/dx along the trajectory (nonlinear variant: P = P(theta, phi); each joint j
that moves P's body contributes z_j x (P - p_j) dq_j, or z_j dq_j if prismatic), the quantity
the planner's residuals are made of. Verified against central differences of whole simulations
(test_planner.py, test_sensitivity_jacobian_matches_central_differences_of_whole_simulations).
"""

from __future__ import annotations

import math

import numpy as np

from flexarm_ros.model import kernels
from flexarm_ros.model.kernels import crba, fk, njit, rnea

JIT = kernels.JIT
EPS = 1e-7  # rad, rad/s: forward-difference step of the RNEA derivatives


@njit(**JIT)
def _load(q, qd, qdd, drive_idx, flex_idx, th, thd, thdd, ph, phd, a):
    for i in range(drive_idx.shape[0]):
        q[drive_idx[i]] = th[i]
        qd[drive_idx[i]] = thd[i]
        qdd[drive_idx[i]] = thdd[i]
    for i in range(flex_idx.shape[0]):
        q[flex_idx[i]] = ph[i]
        qd[flex_idx[i]] = phd[i]
        qdd[flex_idx[i]] = a[i]


@njit(**JIT)
def _lu_factor(M, piv) -> bool:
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
def _lu_solve(M, piv, B) -> None:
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
def _linearise(K, drive_idx, flex_idx, gravity, th, thd, thdd, ph, phd, a, cols, exact,
               R, p, z, q, qd, qdd, tau, tau2, A, zero,
               Fq, Fqd, Fth, Fthd, Aff, Afth, Hq, Hth, tau0):
    """At one state: tau0 = tau_f(q, q', [theta'', 0]); its derivatives with respect to phi (Fq),
    phi' (Fqd) (only if ``exact``), the corrected drives' angles (Fth) and rates (Fthd); A_ff,
    A_f,theta (corrected columns); and the derivatives of A_ff(q) a with respect to phi (Hq,
    if ``exact``) and the corrected drive angles (Hth)."""
    nf = flex_idx.shape[0]
    nc = cols.shape[0]
    za = np.zeros(nf)
    _load(q, qd, qdd, drive_idx, flex_idx, th, thd, thdd, ph, phd, za)
    fk(K, q, R, p, z)
    rnea(K, q, qd, qdd, gravity, R, p, z, tau)
    for i in range(nf):
        tau0[i] = tau[flex_idx[i]]
    crba(K, R, p, z, A)
    for i in range(nf):
        for j in range(nf):
            Aff[i, j] = A[flex_idx[i], flex_idx[j]]
        for c in range(nc):
            Afth[i, c] = A[flex_idx[i], drive_idx[cols[c]]]
    # A_ff a at the base point: rnea with q' = 0, q'' = [0, a], no gravity
    qz = np.zeros(q.shape[0])
    for i in range(nf):
        qz[flex_idx[i]] = a[i]
    m0 = np.empty(nf)
    for i in range(nf):
        acc = 0.0
        for j in range(nf):
            acc += Aff[i, j] * a[j]
        m0[i] = acc
    # velocity directions (no change of the kinematics)
    if exact:
        for j in range(nf):
            k = flex_idx[j]
            qd[k] += EPS
            rnea(K, q, qd, qdd, gravity, R, p, z, tau2)
            qd[k] -= EPS
            for i in range(nf):
                Fqd[i, j] = (tau2[flex_idx[i]] - tau0[i]) / EPS
    for c in range(nc):
        k = drive_idx[cols[c]]
        qd[k] += EPS
        rnea(K, q, qd, qdd, gravity, R, p, z, tau2)
        qd[k] -= EPS
        for i in range(nf):
            Fthd[i, c] = (tau2[flex_idx[i]] - tau0[i]) / EPS
    # position directions (kinematics recomputed)
    ndir = (nf if exact else 0) + nc
    for d in range(ndir):
        k = flex_idx[d] if d < (nf if exact else 0) else drive_idx[cols[d - (nf if exact else 0)]]
        q[k] += EPS
        fk(K, q, R, p, z)
        rnea(K, q, qd, qdd, gravity, R, p, z, tau2)
        rnea(K, q, zero, qz, 0.0 * gravity, R, p, z, tau)
        q[k] -= EPS
        if d < (nf if exact else 0):
            for i in range(nf):
                Fq[i, d] = (tau2[flex_idx[i]] - tau0[i]) / EPS
                Hq[i, d] = (tau[flex_idx[i]] - m0[i]) / EPS
        else:
            c = d - (nf if exact else 0)
            for i in range(nf):
                Fth[i, c] = (tau2[flex_idx[i]] - tau0[i]) / EPS
                Hth[i, c] = (tau[flex_idx[i]] - m0[i]) / EPS
    fk(K, q, R, p, z)  # leave the kinematics of the base point


@njit(**JIT)
def point_sensitivities(K, drive_idx, flex_idx, c_f, d_f, gravity, h, alpha, exact, refresh,
                        theta, theta_d, theta_dd, phi, phi_d, phi_dd, cols, U, Phi0,
                        p_body, p_offset, upstream, flex_of, drive_of, dP):
    """Forward sensitivities of P along a converged simulation (see the module docstring).

    theta.. (K, nd) the drive inputs, phi, phi_d, phi_dd (K, nf) the simulated flexible state;
    cols (nc,) the drives whose inputs depend on the parameters; U (3, K, nc, m): d theta,
    d theta', d theta'' of those drives per parameter; Phi0 (nf, m): d phi_0 / dx (the start's
    static equilibrium; phi'_0 = 0). upstream (nj,): the joints that move P's body; flex_of /
    drive_of (nj,): joint j's position in flex_idx / cols, or -1. Writes dP (K, 3, m). Returns
    False if a tangent is singular.
    """
    nf = flex_idx.shape[0]
    nd = drive_idx.shape[0]
    nq = nf + nd
    nc = cols.shape[0]
    m = U.shape[3]
    steps = theta.shape[0] - 1
    nj = K.qidx.shape[0]
    beta = 0.25 * (1.0 - alpha) ** 2
    gamma = 0.5 - alpha
    R = np.empty((nj, 3, 3))
    p = np.empty((nj, 3))
    z = np.empty((nj, 3))
    q = np.zeros(nq)
    qd = np.zeros(nq)
    qdd = np.zeros(nq)
    zero = np.zeros(nq)
    tau = np.zeros(nq)
    tau2 = np.zeros(nq)
    A = np.zeros((nq, nq))
    Fq = np.zeros((nf, nf))
    Fqd = np.zeros((nf, nf))
    Fth = np.zeros((nf, nc))
    Fthd = np.zeros((nf, nc))
    Aff = np.zeros((nf, nf))
    Afth = np.zeros((nf, nc))
    Hq = np.zeros((nf, nf))
    Hth = np.zeros((nf, nc))
    tau0 = np.zeros(nf)
    T = np.empty((nf, nf))
    piv = np.zeros(nf, dtype=np.int64)
    rhs = np.empty((nf, m))
    Phi = Phi0.copy()
    Phid = np.zeros((nf, m))
    Phidd = np.zeros((nf, m))
    df = np.zeros((nf, m))  # d f_k / dx
    Y = np.empty((nf, m))
    Yd = np.empty((nf, m))
    Pk = np.empty(3)

    Gq = np.empty((nf, nf))
    Gqd = np.empty((nf, nf))
    Gu = np.empty((nf, 3 * nc))
    for k in range(steps + 1):
        full = exact and k % refresh == 0
        _linearise(K, drive_idx, flex_idx, gravity, theta[k], theta_d[k], theta_dd[k], phi[k],
                   phi_d[k], phi_dd[k], cols, full, R, p, z, q, qd, qdd,
                   tau, tau2, A, zero, Fq, Fqd, Fth, Fthd, Aff, Afth, Hq, Hth, tau0)
        # the input terms of the step equation: (H + s F)_theta, s F_theta', s A_f,theta
        s_f = 1.0 if k == 0 else 1.0 + alpha
        for i in range(nf):
            for cc in range(nc):
                Gu[i, cc] = Hth[i, cc] + s_f * Fth[i, cc]
                Gu[i, nc + cc] = s_f * Fthd[i, cc]
                Gu[i, 2 * nc + cc] = s_f * Afth[i, cc]
            for j in range(nf):
                Gq[i, j] = Hq[i, j] + s_f * Fq[i, j]
                Gqd[i, j] = s_f * Fqd[i, j]
            Gq[i, i] += s_f * c_f[i]
            Gqd[i, i] += s_f * d_f[i]
        if k == 0:
            # A_ff a_0 = -f_0 at the start state (phi_0 moves with Phi0, phi'_0 = 0)
            for i in range(nf):
                for c in range(m):
                    Y[i, c] = Phi[i, c]
                    Yd[i, c] = 0.0
                for j in range(nf):
                    T[i, j] = Aff[i, j]
        else:
            for i in range(nf):
                for c in range(m):
                    Y[i, c] = Phi[i, c] + h * Phid[i, c] + h * h * (0.5 - beta) * Phidd[i, c]
                    Yd[i, c] = Phid[i, c] + h * (1.0 - gamma) * Phidd[i, c]
                for j in range(nf):
                    T[i, j] = Aff[i, j] + beta * h * h * Gq[i, j] + gamma * h * Gqd[i, j]
        # rhs = -(G_q Y + G_q' Yd + G_u u - alpha df_{k-1})
        for i in range(nf):
            for c in range(m):
                rhs[i, c] = alpha * df[i, c] if k > 0 else 0.0
            for j in range(nf):
                g, gd = Gq[i, j], Gqd[i, j]
                for c in range(m):
                    rhs[i, c] -= g * Y[j, c] + gd * Yd[j, c]
            for cc in range(3 * nc):
                g = Gu[i, cc]
                d = cc // nc
                col = cc % nc
                for c in range(m):
                    rhs[i, c] -= g * U[d, k, col, c]
        if not _lu_factor(T, piv):
            return False
        _lu_solve(T, piv, rhs)
        for i in range(nf):
            for c in range(m):
                Phidd[i, c] = rhs[i, c]
                if k > 0:
                    Phi[i, c] = Y[i, c] + beta * h * h * rhs[i, c]
                    Phid[i, c] = Yd[i, c] + gamma * h * rhs[i, c]
        # f_k's sensitivity for the next step: (F_q + C) Phi + (F_q' + D) Phi' + F_u u
        for i in range(nf):
            for c in range(m):
                df[i, c] = c_f[i] * Phi[i, c] + d_f[i] * Phid[i, c]
            for j in range(nf):
                g, gd = Fq[i, j], Fqd[i, j]
                for c in range(m):
                    df[i, c] += g * Phi[j, c] + gd * Phid[j, c]
            for cc in range(nc):
                g0, g1, g2 = Fth[i, cc], Fthd[i, cc], Afth[i, cc]
                for c in range(m):
                    df[i, c] += g0 * U[0, k, cc, c] + g1 * U[1, k, cc, c] + g2 * U[2, k, cc, c]
        # dP/dx = sum over the joints upstream of P of z_j x (P - p_j) dq_j
        kernels.point(R, p, p_body, p_offset, Pk)
        for c in range(m):
            for r in range(3):
                dP[k, r, c] = 0.0
        for j in range(nj):
            if not upstream[j]:
                continue
            fidx, didx = flex_of[j], drive_of[j]
            if fidx < 0 and didx < 0:
                continue
            if K.prismatic[j]:  # translation along z_j
                cx, cy, cz = z[j, 0], z[j, 1], z[j, 2]
            else:  # rotation about z_j through p_j
                cx, cy, cz = kernels._cross(z[j, 0], z[j, 1], z[j, 2], Pk[0] - p[j, 0],
                                            Pk[1] - p[j, 1], Pk[2] - p[j, 2])
            for c in range(m):
                dq = Phi[fidx, c] if fidx >= 0 else U[0, k, didx, c]
                dP[k, 0, c] += cx * dq
                dP[k, 1, c] += cy * dq
                dP[k, 2, c] += cz * dq
        if not math.isfinite(dP[k, 0, 0]):
            return False
    return True


def newmark_accelerations(phi_d: np.ndarray, a0: np.ndarray, h: float, alpha: float) -> np.ndarray:
    """The flexible accelerations a_k of a Newmark run from its velocities, inverting
    phi'_{k+1} = phi'_k + h ((1 - gamma) a_k + gamma a_{k+1}) (gamma = 1/2 - alpha), from a_0."""
    gamma = 0.5 - alpha
    a = np.empty_like(phi_d)
    a[0] = a0
    for k in range(phi_d.shape[0] - 1):
        a[k + 1] = ((phi_d[k + 1] - phi_d[k]) / h - (1.0 - gamma) * a[k]) / gamma
    return a


def trajectory_sensitivities(model, sim, cols: np.ndarray, U: np.ndarray, Phi0: np.ndarray,
                             *, exact: bool = True, refresh: int = 1) -> np.ndarray:
    """dP/dx (K, 3, m) along the simulation ``sim`` (of :func:`~flexarm_ros.model.simulate.
    simulate_drives`, nonlinear variant) for parameters x that move the drives ``cols`` by
    U (3, K, nc, m) = d(theta, theta', theta'')/dx and the start's flexible state by Phi0 (nf, m).
    ``refresh``: the configuration-dependent tangent terms (``exact``) are re-evaluated every
    ``refresh`` steps and held in between (1: every step)."""
    from flexarm_ros.model.dynamics import inverse_dynamics, mass_matrix

    cfg = model.config
    if sim.variant != "nonlinear":
        raise ValueError("sensitivities: only the nonlinear variant (use finite differences)")
    alpha = cfg.integrator.hht_alpha if cfg.integrator.method == "hht" else 0.0
    h = float(sim.t[1] - sim.t[0])
    f = model.flex_index
    q = np.zeros(model.nq)
    qd = np.zeros(model.nq)
    qdd = np.zeros(model.nq)
    q[model.drive_index], qd[model.drive_index] = sim.theta[0], sim.theta_d[0]
    qdd[model.drive_index] = sim.theta_dd[0]
    q[f], qd[f] = sim.phi[0], sim.phi_d[0]
    f0 = inverse_dynamics(model, q, qd, qdd)[f] + model.stiffness * sim.phi[0] \
        + model.damping * sim.phi_d[0]
    a0 = np.linalg.solve(mass_matrix(model, q)[np.ix_(f, f)], -f0)
    phi_dd = newmark_accelerations(sim.phi_d, a0, h, alpha)
    qidx = np.asarray(model.kernel.qidx)
    nj = qidx.size
    upstream = np.zeros(nj, dtype=np.bool_)  # the joints that move P's body: its ancestors
    j = model.p_body
    while j >= 0:
        upstream[j] = True
        j = int(model.kernel.parent[j])
    flex_of = np.full(nj, -1, dtype=np.int64)
    drive_of = np.full(nj, -1, dtype=np.int64)
    for j, qi in enumerate(qidx):
        if qi in f:
            flex_of[j] = int(np.flatnonzero(f == qi)[0])
        for c, col in enumerate(cols):
            if model.drive_index[col] == qi:
                drive_of[j] = c
    dP = np.zeros((len(sim.t), 3, U.shape[3]))
    ok = point_sensitivities(
        model.kernel, model.drive_index, f, model.stiffness, model.damping, model.gravity, h,
        alpha, exact, max(1, int(refresh)), sim.theta, sim.theta_d, sim.theta_dd, sim.phi, sim.phi_d, phi_dd,
        np.asarray(cols, dtype=np.int64), np.ascontiguousarray(U), np.ascontiguousarray(Phi0),
        model.p_body, model.p_offset, upstream, flex_of, drive_of, dP)
    if not ok:
        raise RuntimeError("sensitivities: a step's tangent is singular or the result not finite")
    return dP
