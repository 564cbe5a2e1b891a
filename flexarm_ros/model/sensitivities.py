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
from flexarm_ros.model.kernels import crba, fk, lu_factor, lu_solve, njit, rnea

JIT = kernels.JIT
EPS = 1e-7  # rad, rad/s: forward-difference step of the RNEA derivatives


@njit(**JIT)
def blocks(nf: int, nc: int) -> tuple[int, int, int, int, int, int, int, int, int]:
    """Column offsets of the blocks of one linearisation (an (nf, W) array, see
    :func:`_linearise`): F_q, F_q', H_q, A_ff (nf columns each), F_theta, F_theta', A_f,theta,
    H_theta (nc each), and the width W."""
    return (0, nf, 2 * nf, 3 * nf, 4 * nf, 4 * nf + nc, 4 * nf + 2 * nc, 4 * nf + 3 * nc,
            4 * nf + 4 * nc)


@njit(**JIT)
def _linearise(K, drive_idx, flex_idx, gravity, th, thd, thdd, ph, phd, a, cols, exact,
               R, p, z, q, qd, qdd, qz, tau, tau2, A, zero, tau0, m0, L):
    """At one state, into the blocks of L (:func:`blocks`): the derivatives of
    tau_f(q, q', [theta'', 0]) with respect to phi (F_q) and phi' (F_q') (both only if
    ``exact``), the corrected drives' angles (F_theta) and rates (F_theta'); A_ff and A_f,theta
    (corrected columns); and the derivatives of A_ff(q) a with respect to phi (H_q, if
    ``exact``) and the corrected drive angles (H_theta). Forward differences of the RNEA, step
    EPS, one RNEA per velocity direction, kinematics and two RNEA per position direction."""
    nf = flex_idx.shape[0]
    nc = cols.shape[0]
    o_fq, o_fqd, o_hq, o_aff, o_fth, o_fthd, o_afth, o_hth, _ = blocks(nf, nc)
    for i in range(drive_idx.shape[0]):
        q[drive_idx[i]] = th[i]
        qd[drive_idx[i]] = thd[i]
        qdd[drive_idx[i]] = thdd[i]
    for i in range(nf):
        q[flex_idx[i]] = ph[i]
        qd[flex_idx[i]] = phd[i]
        qdd[flex_idx[i]] = 0.0
    fk(K, q, R, p, z)
    rnea(K, q, qd, qdd, gravity, R, p, z, tau)
    for i in range(nf):
        tau0[i] = tau[flex_idx[i]]
    crba(K, R, p, z, A)
    for i in range(nf):
        for j in range(nf):
            L[i, o_aff + j] = A[flex_idx[i], flex_idx[j]]
        for c in range(nc):
            L[i, o_afth + c] = A[flex_idx[i], drive_idx[cols[c]]]
    # A_ff a at the base point (rnea with q' = 0, q'' = [0, a], no gravity: qz, zero)
    for i in range(qz.shape[0]):
        qz[i] = 0.0
    for i in range(nf):
        qz[flex_idx[i]] = a[i]
    for i in range(nf):
        acc = 0.0
        for j in range(nf):
            acc += L[i, o_aff + j] * a[j]
        m0[i] = acc
    nfd = nf if exact else 0
    # velocity directions (no change of the kinematics)
    for d in range(nfd + nc):
        k = flex_idx[d] if d < nfd else drive_idx[cols[d - nfd]]
        col = o_fqd + d if d < nfd else o_fthd + d - nfd
        qd[k] += EPS
        rnea(K, q, qd, qdd, gravity, R, p, z, tau2)
        qd[k] -= EPS
        for i in range(nf):
            L[i, col] = (tau2[flex_idx[i]] - tau0[i]) / EPS
    # position directions (kinematics recomputed)
    for d in range(nfd + nc):
        k = flex_idx[d] if d < nfd else drive_idx[cols[d - nfd]]
        cf = o_fq + d if d < nfd else o_fth + d - nfd
        ch = o_hq + d if d < nfd else o_hth + d - nfd
        q[k] += EPS
        fk(K, q, R, p, z)
        rnea(K, q, qd, qdd, gravity, R, p, z, tau2)
        rnea(K, q, zero, qz, 0.0 * gravity, R, p, z, tau)
        q[k] -= EPS
        for i in range(nf):
            L[i, cf] = (tau2[flex_idx[i]] - tau0[i]) / EPS
            L[i, ch] = (tau[flex_idx[i]] - m0[i]) / EPS


@njit(**JIT)
def point_sensitivities(K, drive_idx, flex_idx, c_f, d_f, gravity, h, alpha, exact, every,
                        theta, theta_d, theta_dd, phi, phi_d, phi_dd, cols, U, Phi0,
                        p_body, p_offset, upstream, flex_of, drive_of, dP):
    """Forward sensitivities of P along a converged simulation (see the module docstring).

    theta.. (K, nd) the drive inputs, phi, phi_d, phi_dd (K, nf) the simulated flexible state;
    cols (nc,) the drives whose inputs depend on the parameters; U (K, 3 nc, m): per step the
    d theta, d theta', d theta'' of those drives (rows d nc + c) per parameter; Phi0 (nf, m):
    d phi_0 / dx (the start's static equilibrium; phi'_0 = 0). ``every``: the step's
    linearisation (:func:`_linearise`) is evaluated at every ``every``-th step and at the last,
    and interpolated linearly in between (1: at every step, exact). upstream (nj,): the joints
    that move P's body; flex_of / drive_of (nj,): joint j's position in flex_idx / cols, or -1.
    Writes dP (K, 3, m). Returns False if a tangent is singular.

    Per step the propagation is two products of (nf, 2 nf + 3 nc) by (2 nf + 3 nc, m) matrices
    (the step's right-hand side and d f_k / dx) and one LU solve with m right-hand sides.
    """
    nf = flex_idx.shape[0]
    nd = drive_idx.shape[0]
    nq = nf + nd
    nc = cols.shape[0]
    m = U.shape[2]
    steps = theta.shape[0] - 1
    nj = K.qidx.shape[0]
    beta = 0.25 * (1.0 - alpha) ** 2
    gamma = 0.5 - alpha
    o_fq, o_fqd, o_hq, o_aff, o_fth, o_fthd, o_afth, o_hth, width = blocks(nf, nc)
    R, p, z = kernels.frame_buffers(nj)
    q = np.zeros(nq)
    qd = np.zeros(nq)
    qdd = np.zeros(nq)
    qz = np.zeros(nq)
    zero = np.zeros(nq)
    tau = np.zeros(nq)
    tau2 = np.zeros(nq)
    A = np.zeros((nq, nq))
    tau0 = np.zeros(nf)
    m0 = np.zeros(nf)
    L0 = np.zeros((nf, width))  # the linearisations at the nodes k0 <= k <= k1
    L1 = np.zeros((nf, width))
    Lk = np.zeros((nf, width))  # ... interpolated at step k
    nz = 2 * nf + 3 * nc
    G = np.zeros((nf, nz))  # d (step residual) / d [phi, phi', u]
    Fz = np.zeros((nf, nz))  # d f / d [phi, phi', u]
    Z = np.zeros((nz, m))  # [predicted Phi; predicted Phi'; U_k], then [Phi; Phi'; U_k]
    rhs = np.empty((nf, m))
    df = np.zeros((nf, m))  # d f_k / dx
    dfz = np.empty((nf, m))
    T = np.empty((nf, nf))
    piv = np.zeros(nf, dtype=np.int64)
    Phi = Phi0.copy()
    Phid = np.zeros((nf, m))
    Phidd = np.zeros((nf, m))
    Pk = np.empty(3)
    k0 = 0
    k1 = 0
    _linearise(K, drive_idx, flex_idx, gravity, theta[0], theta_d[0], theta_dd[0], phi[0],
               phi_d[0], phi_dd[0], cols, exact, R, p, z, q, qd, qdd, qz, tau, tau2, A, zero,
               tau0, m0, L1)
    for k in range(steps + 1):
        if k == k1:  # at a node: the next node's linearisation
            L0[:, :] = L1
            k0 = k
            k1 = min(k + every, steps)
            if k1 > k0:
                _linearise(K, drive_idx, flex_idx, gravity, theta[k1], theta_d[k1],
                           theta_dd[k1], phi[k1], phi_d[k1], phi_dd[k1], cols, exact, R, p, z,
                           q, qd, qdd, qz, tau, tau2, A, zero, tau0, m0, L1)
        w = (k - k0) / (k1 - k0) if k1 > k0 else 0.0
        for i in range(nf):
            for j in range(width):
                Lk[i, j] = (1.0 - w) * L0[i, j] + w * L1[i, j]
        # the step equation's derivatives: G = [H_q + s F_q + s C | s F_q' + s D |
        # H_theta + s F_theta | s F_theta' | s A_f,theta], s = 1 + alpha (1 at the start)
        s_f = 1.0 if k == 0 else 1.0 + alpha
        for i in range(nf):
            for j in range(nf):
                Fz[i, j] = Lk[i, o_fq + j]
                Fz[i, nf + j] = Lk[i, o_fqd + j]
            Fz[i, i] += c_f[i]
            Fz[i, nf + i] += d_f[i]
            for cc in range(nc):
                Fz[i, 2 * nf + cc] = Lk[i, o_fth + cc]
                Fz[i, 2 * nf + nc + cc] = Lk[i, o_fthd + cc]
                Fz[i, 2 * nf + 2 * nc + cc] = Lk[i, o_afth + cc]
            for j in range(nz):
                G[i, j] = s_f * Fz[i, j]
            for j in range(nf):
                G[i, j] += Lk[i, o_hq + j]
            for cc in range(nc):
                G[i, 2 * nf + cc] += Lk[i, o_hth + cc]
        # Z = [Y; Yd; U_k]: the Newmark predictor's part of Phi, Phi' at step k
        for i in range(nf):
            for c in range(m):
                if k == 0:  # phi_0 moves with Phi0, phi'_0 = 0
                    Z[i, c] = Phi[i, c]
                    Z[nf + i, c] = 0.0
                else:
                    Z[i, c] = Phi[i, c] + h * Phid[i, c] + h * h * (0.5 - beta) * Phidd[i, c]
                    Z[nf + i, c] = Phid[i, c] + h * (1.0 - gamma) * Phidd[i, c]
        for r in range(3 * nc):
            for c in range(m):
                Z[2 * nf + r, c] = U[k, r, c]
        # T Phi''_k = -(G Z - alpha df_{k-1}), T = A_ff (+ beta h^2 G_q + gamma h G_q')
        np.dot(G, Z, rhs)
        for i in range(nf):
            for c in range(m):
                rhs[i, c] = (alpha * df[i, c] if k > 0 else 0.0) - rhs[i, c]
            for j in range(nf):
                T[i, j] = Lk[i, o_aff + j]
                if k > 0:
                    T[i, j] += beta * h * h * G[i, j] + gamma * h * G[i, nf + j]
        if not lu_factor(T, piv):
            return False
        lu_solve(T, piv, rhs)
        for i in range(nf):
            for c in range(m):
                Phidd[i, c] = rhs[i, c]
                if k > 0:
                    Phi[i, c] = Z[i, c] + beta * h * h * rhs[i, c]
                    Phid[i, c] = Z[nf + i, c] + gamma * h * rhs[i, c]
                Z[i, c] = Phi[i, c]
                Z[nf + i, c] = Phid[i, c]
        # f_k's sensitivity for the next step: Fz [Phi; Phi'; U_k]
        np.dot(Fz, Z, dfz)
        df[:, :] = dfz
        # dP/dx = sum over the joints upstream of P of z_j x (P - p_j) dq_j, at step k
        for i in range(nd):
            q[drive_idx[i]] = theta[k, i]
        for i in range(nf):
            q[flex_idx[i]] = phi[k, i]
        fk(K, q, R, p, z)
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
                dq = Phi[fidx, c] if fidx >= 0 else U[k, didx, c]
                dP[k, 0, c] += cx * dq
                dP[k, 1, c] += cy * dq
                dP[k, 2, c] += cz * dq
        if not math.isfinite(dP[k, 0, 0]):
            return False
    return True


def newmark_accelerations(phi_d: np.ndarray, a0: np.ndarray, h: float, alpha: float) -> np.ndarray:
    """The flexible accelerations a_k of a Newmark run from its velocities, inverting
    phi'_{k+1} = phi'_k + h ((1 - gamma) a_k + gamma a_{k+1}) (gamma = 1/2 - alpha), from a_0
    (for a simulation that did not keep its accelerations)."""
    gamma = 0.5 - alpha
    a = np.empty_like(phi_d)
    a[0] = a0
    for k in range(phi_d.shape[0] - 1):
        a[k + 1] = ((phi_d[k + 1] - phi_d[k]) / h - (1.0 - gamma) * a[k]) / gamma
    return a


def trajectory_sensitivities(model, sim, cols: np.ndarray, U: np.ndarray, Phi0: np.ndarray,
                             *, exact: bool = True, every: int = 1) -> np.ndarray:
    """dP/dx (K, 3, m) along the simulation ``sim`` (of :func:`~flexarm_ros.model.simulate.
    simulate_drives`, nonlinear variant) for parameters x that move the drives ``cols`` by
    U (K, 3, nc, m) = d(theta, theta', theta'')/dx and the start's flexible state by Phi0 (nf, m).
    ``every``: the linearisation of the step is evaluated at every ``every``-th step and
    interpolated linearly in between (1: at every step: the exact derivative of the discrete
    map; larger: cheaper, see :func:`point_sensitivities`)."""
    cfg = model.config
    if sim.variant != "nonlinear":
        raise ValueError("sensitivities: only the nonlinear variant (use finite differences)")
    alpha = cfg.integrator.hht_alpha if cfg.integrator.method == "hht" else 0.0
    h = float(sim.t[1] - sim.t[0])
    f = model.flex_index
    phi_dd = sim.phi_dd
    if phi_dd is None:
        from flexarm_ros.model.dynamics import inverse_dynamics, mass_matrix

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
    steps, _, nc, m = U.shape
    dP = np.zeros((steps, 3, m))
    ok = point_sensitivities(
        model.kernel, model.drive_index, f, model.stiffness, model.damping, model.gravity, h,
        alpha, exact, max(1, int(every)), sim.theta, sim.theta_d, sim.theta_dd, sim.phi,
        sim.phi_d, np.ascontiguousarray(phi_dd), np.asarray(cols, dtype=np.int64),
        np.ascontiguousarray(U).reshape(steps, 3 * nc, m), np.ascontiguousarray(Phi0),
        model.p_body, model.p_offset, upstream, flex_of, drive_of, dP)
    if not ok:
        raise RuntimeError("sensitivities: a step's tangent is singular or the result not finite")
    return dP
