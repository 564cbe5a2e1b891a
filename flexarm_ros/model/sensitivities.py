"""Forward sensitivities of a simulation with respect to parameters of the drive functions.

The planner's corrections (eq. 9) enter the simulation only through the prescribed drive angles,
rates and accelerations u_k = (theta_k, theta'_k, theta''_k) of eq. (6), linearly: du_k/dx is
known (the spline basis). Differentiating the converged HHT-alpha step of
:func:`flexarm_ros.model.newmark.integrate`,

    R_{k+1} = A_ff(q_{k+1}) a_{k+1} + (1 + alpha) f_{k+1} - alpha f_k = 0,
    f = tau_f(q, q', [theta'', 0]) + C phi + D phi',
    phi_{k+1} = phi_k + h phi'_k + h^2 ((1/2 - beta) a_k + beta a_{k+1}),
    phi'_{k+1} = phi'_k + h ((1 - gamma) a_k + gamma a_{k+1}),

with respect to x gives one linear system per step for Phi''_{k+1} = d a_{k+1} / dx,

    T (Phi''_{k+1}) = -(dR/dstate_k . dstate_k/dx + dR/du_{k+1} du_{k+1}/dx - alpha df_k/dx),
    T = A_ff + beta h^2 (G_q + (1 + alpha) C) + gamma h (G_q' + (1 + alpha) D),

whose matrix T is factorised once per step and back-substituted for all parameters at once
(forward sensitivities; Phi and Phi' then follow from the Newmark relations). The right-hand
side is one product with the state X_k = [Phi; Phi'; Phi'']_k of the step before (the
predictor's Y, Y' and alpha df_k are linear in it: the matrix A, nf x 3 nf) and one with the
inputs of the two steps (B, nf x 6 nc): the sensitivities carry X alone. Everything but the
recursion itself (the linearisations, T's factorisation, P's lever arms) depends on the
simulated state of its step alone: :func:`step_matrices` computes it for a range of steps,
:func:`propagate` runs the recursion through them, in two threads where a CPU is free. G_q, G_q' are the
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
import threading
from typing import NamedTuple

import numpy as np

from flexarm_ros.cancel import check_cancel
from flexarm_ros.model.jit import JIT, njit
from flexarm_ros.model.kernels import Coordinates, KernelModel, cross, fk, point
from flexarm_ros.model.linalg import lu_factor, lu_solve
from flexarm_ros.model.linearisation import Offsets, Scratch, blocks, linearise, scratch
from flexarm_ros.model.pipeline import pass_threads, pipeline

CHUNK_STEPS = 128  # steps per range of a pass (rounded to nodes): see trajectory_sensitivities
RING_SLOTS = 3  # ranges whose matrices are kept at once by a pass in two threads


class SensitivitySettings(NamedTuple):
    """Constants of a pass: the step h (s) and HHT alpha of the simulation (0: trapezoidal
    Newmark), whether the tangent includes G_q, G_q' (``exact``) and the spacing ``every`` of
    the linearisation nodes (steps; 1: at every step)."""

    h: float
    alpha: float
    exact: bool
    every: int


class Run(NamedTuple):
    """The converged simulation being differentiated, (K, nd) and (K, nf) arrays: the drive
    inputs theta, theta', theta'' (eq. 6) and the flexible state phi, phi', phi''."""

    theta: np.ndarray
    theta_d: np.ndarray
    theta_dd: np.ndarray
    phi: np.ndarray
    phi_d: np.ndarray
    phi_dd: np.ndarray


class PointLevers(NamedTuple):
    """Where the parameters act and where P is: ``cols`` (nc,) the corrected drives (positions
    in the drive list); ``upstream`` (nj,) the joints that move P's body (its ancestors);
    ``flex_of`` / ``drive_of`` (nj,) joint j's position in the flexible coordinates / in
    ``cols``, or -1; P is ``p_offset`` (3,) in body ``p_body``."""

    cols: np.ndarray
    upstream: np.ndarray
    flex_of: np.ndarray
    drive_of: np.ndarray
    p_body: int
    p_offset: np.ndarray


class Workspace(NamedTuple):
    """The preallocated matrices of a pass (as Pinocchio's ``Data`` holds ``dtau_dq``,
    ``dtau_dv``, ``M``), written by :func:`step_matrices` and read by :func:`propagate`, for a
    number of steps (one range or a ring of ranges): A (steps, nf, 3 nf) and B (steps, nf,
    6 nc) the step's right-hand side on the state before it and on the inputs of both steps
    (:func:`_step_blocks`), T (steps, nf, nf) the LU-factorised tangents with their pivots piv
    (steps, nf), C (steps, 3, nf + nc) P's lever arms; L (nodes, nf, width) the
    linearisations at the nodes (:class:`Offsets`)."""

    A: np.ndarray
    B: np.ndarray
    T: np.ndarray
    piv: np.ndarray
    C: np.ndarray
    L: np.ndarray


class StateSensitivity(NamedTuple):
    """What the recursion carries from one step to the next: X (3 nf, m) = [Phi; Phi'; Phi'']
    = d (phi, phi', phi'') / dx at the last step done."""

    X: np.ndarray


@njit(**JIT)
def _forces(coords: Coordinates, o: Offsets, Lk: np.ndarray, Fk: np.ndarray) -> None:
    """Fk (nf, 2 nf + 3 nc) = d f / d [phi, phi', theta, theta', theta''] at a step, f =
    tau_f + C phi + D phi' (module docstring), from its linearisation Lk:
    [F_q + C | F_q' + D | F_theta | F_theta' | A_f,theta]."""
    c_f, d_f = coords.stiffness, coords.damping
    nf = Lk.shape[0]
    nc = (Lk.shape[1] - 4 * nf) // 4
    for i in range(nf):
        for j in range(nf):
            Fk[i, j] = Lk[i, o.f_q + j]
            Fk[i, nf + j] = Lk[i, o.f_qd + j]
        Fk[i, i] += c_f[i]
        Fk[i, nf + i] += d_f[i]
        for cc in range(nc):
            Fk[i, 2 * nf + cc] = Lk[i, o.f_theta + cc]
            Fk[i, 2 * nf + nc + cc] = Lk[i, o.f_thetad + cc]
            Fk[i, 2 * nf + 2 * nc + cc] = Lk[i, o.a_ftheta + cc]


@njit(**JIT)
def _step_blocks(alpha: float, h: float, k: int, o: Offsets, Lk: np.ndarray, Fk: np.ndarray,
                 Fprev: np.ndarray, Ak: np.ndarray, Bk: np.ndarray, Tk: np.ndarray) -> None:
    """The matrices of step k from its linearisation Lk, its Fk (:func:`_forces`) and the step
    before's Fprev (k > 0). With G = s Fk + [H_q | 0 | H_theta | 0 | 0] (s = 1 + alpha, 1 at
    the start; the derivative of the step residual), split as [G_q | G_q' | G_u]:

        right-hand side = alpha df_{k-1} - G [Y; Y'; u_k] = Ak X_{k-1} + Bk [u_{k-1}; u_k],
        Ak = [alpha F_q,prev - G_q | alpha F_q',prev - h G_q - G_q' | -c1 G_q - c2 G_q'],
        Bk = [alpha F_u,prev | -G_u],

    Y = Phi + h Phi' + c1 Phi'', Y' = Phi' + c2 Phi'' the Newmark predictor (c1 = h^2 (1/2 -
    beta), c2 = h (1 - gamma)); at the start (k = 0; Phi' = Phi'' = 0 and no df before) Ak =
    [-G_q | 0 | 0], Bk = [0 | -G_u]. Tk (not yet factorised) = A_ff + beta h^2 G_q +
    gamma h G_q' (A_ff at the start)."""
    nf = Lk.shape[0]
    nc = (Lk.shape[1] - 4 * nf) // 4
    beta = 0.25 * (1.0 - alpha) ** 2
    gamma = 0.5 - alpha
    c1 = h * h * (0.5 - beta)
    c2 = h * (1.0 - gamma)
    s_f = 1.0 if k == 0 else 1.0 + alpha
    a_p = 0.0 if k == 0 else alpha
    for i in range(nf):
        for j in range(nf):
            gq = s_f * Fk[i, j] + Lk[i, o.h_q + j]
            gqd = s_f * Fk[i, nf + j]
            if k == 0:
                Ak[i, j] = -gq
                Ak[i, nf + j] = 0.0
                Ak[i, 2 * nf + j] = 0.0
            else:
                Ak[i, j] = a_p * Fprev[i, j] - gq
                Ak[i, nf + j] = a_p * Fprev[i, nf + j] - h * gq - gqd
                Ak[i, 2 * nf + j] = -c1 * gq - c2 * gqd
            Tk[i, j] = Lk[i, o.a_ff + j]
            if k > 0:
                Tk[i, j] += beta * h * h * gq + gamma * h * gqd
        for r in range(3 * nc):
            gu = s_f * Fk[i, 2 * nf + r]
            if r < nc:
                gu += Lk[i, o.h_theta + r]
            Bk[i, r] = 0.0 if k == 0 else a_p * Fprev[i, 2 * nf + r]
            Bk[i, 3 * nc + r] = -gu


@njit(**JIT)
def _interpolated(L: np.ndarray, k: int, every: int, steps: int, Lk: np.ndarray) -> None:
    """Lk = the linearisation at step k, interpolated linearly between its nodes in L (see
    :func:`step_matrices`)."""
    k0 = min((k // every) * every, steps)
    k1 = min(k0 + every, steps)
    w = (k - k0) / (k1 - k0) if k1 > k0 else 0.0
    L0, L1 = L[k0 // every], L[(k1 + every - 1) // every]
    for i in range(Lk.shape[0]):
        for j in range(Lk.shape[1]):
            Lk[i, j] = (1.0 - w) * L0[i, j] + w * L1[i, j]


@njit(**JIT)
def _lever_arms(K: KernelModel, coords: Coordinates, run: Run, k: int, levers: PointLevers,
                s: Scratch, Pk: np.ndarray, Ck: np.ndarray) -> None:
    """Ck (3, nf + nc): dP = Ck [dphi; dtheta] at step k, the sum over the joints upstream of
    P of z_j x (P - p_j) dq_j (z_j dq_j if prismatic)."""
    drive_idx, flex_idx = coords.drive_index, coords.flex_index
    R, p, z, q = s.chain.R, s.chain.p, s.chain.z, s.chain.q
    nf = flex_idx.shape[0]
    for i in range(drive_idx.shape[0]):
        q[drive_idx[i]] = run.theta[k, i]
    for i in range(nf):
        q[flex_idx[i]] = run.phi[k, i]
    fk(K, q, R, p, z)
    point(R, p, levers.p_body, levers.p_offset, Pk)
    for r in range(3):
        for i in range(Ck.shape[1]):
            Ck[r, i] = 0.0
    for j in range(K.qidx.shape[0]):
        if not levers.upstream[j]:
            continue
        fidx, didx = levers.flex_of[j], levers.drive_of[j]
        if fidx < 0 and didx < 0:
            continue
        if K.prismatic[j]:  # translation along z_j
            cx, cy, cz = z[j, 0], z[j, 1], z[j, 2]
        else:  # rotation about z_j through p_j
            cx, cy, cz = cross(z[j, 0], z[j, 1], z[j, 2], Pk[0] - p[j, 0], Pk[1] - p[j, 1],
                               Pk[2] - p[j, 2])
        i = fidx if fidx >= 0 else nf + didx
        Ck[0, i] += cx
        Ck[1, i] += cy
        Ck[2, i] += cz


@njit(**JIT)
def step_matrices(K: KernelModel, coords: Coordinates, gravity: np.ndarray,
                  settings: SensitivitySettings, run: Run, levers: PointLevers, k_start: int,
                  k_stop: int, base: int, ws: Workspace) -> bool:
    """The matrices of the sensitivity recursion at the steps k_start <= k < k_stop of a
    converged simulation ``run`` (see the module docstring), each step independent of the
    others.

    ``settings.every``: the step's linearisation
    (:func:`~flexarm_ros.model.linearisation.linearise`) is evaluated at the nodes
    k = 0, every, 2 every, .. and at the last step and interpolated linearly in between (1: at
    every step, exact); they are kept in ws.L (nodes, nf, W), node i at step
    min(i every, K - 1): the one at k_start must be there already unless k_start = 0 (a pass
    computes its ranges in order, k_start a node; the step before k_start is interpolated
    again, for its d f / dx). Writes, per step k: A[k], B[k] (:func:`_step_blocks`), T[k]
    (nf, nf) = A_ff + beta h^2 G_q + gamma h G_q' (A_ff at the start), LU-factorised in place
    with its pivots piv[k]; and C[k] (3, nf + nc): P's lever arms (:func:`_lever_arms`).
    Step k is written at index k - base of the workspace's arrays (for the range alone, or for
    all steps). Returns False if a tangent is singular."""
    nf = coords.flex_index.shape[0]
    nq = nf + coords.drive_index.shape[0]
    nc = levers.cols.shape[0]
    steps = run.theta.shape[0] - 1
    every, L = settings.every, ws.L
    o = blocks(nf, nc)
    s = scratch(K, gravity, nq, nf)
    Lk = np.zeros((nf, o.width))  # the linearisation interpolated at step k
    Fk = np.zeros((nf, 2 * nf + 3 * nc))  # d f / dx's matrix at step k and the step before
    Fprev = np.zeros((nf, 2 * nf + 3 * nc))
    Pk = np.empty(3)
    if k_start > 0:
        _interpolated(L, k_start - 1, every, steps, Lk)
        _forces(coords, o, Lk, Fprev)
    k0 = min((k_start // every) * every, steps)
    k1 = min(k0 + every, steps)
    if k_start == 0:
        linearise(K, coords, gravity, run, 0, levers.cols, settings.exact, s, L[0])
    if k1 > k0:
        linearise(K, coords, gravity, run, k1, levers.cols, settings.exact, s,
                   L[(k1 + every - 1) // every])
    for k in range(k_start, k_stop):
        if k == k1 and k1 < steps:  # past a node: the next one's linearisation
            k0 = k1
            k1 = min(k0 + every, steps)
            linearise(K, coords, gravity, run, k1, levers.cols, settings.exact, s,
                       L[(k1 + every - 1) // every])
        w = (k - k0) / (k1 - k0) if k1 > k0 else 0.0
        L0, L1 = L[k0 // every], L[(k1 + every - 1) // every]
        for i in range(nf):
            for j in range(o.width):
                Lk[i, j] = (1.0 - w) * L0[i, j] + w * L1[i, j]
        b = k - base
        _forces(coords, o, Lk, Fk)
        _step_blocks(settings.alpha, settings.h, k, o, Lk, Fk, Fprev, ws.A[b], ws.B[b], ws.T[b])
        Fprev, Fk = Fk, Fprev
        if not lu_factor(ws.T[b], ws.piv[b]):
            return False
        _lever_arms(K, coords, run, k, levers, s, Pk, ws.C[b])
    return True


@njit(**JIT)
def propagate(settings: SensitivitySettings, ws: Workspace, base: int, U: np.ndarray,
              k_start: int, k_stop: int, carry: StateSensitivity, dP: np.ndarray) -> bool:
    """Forward sensitivities of P along the steps k_start <= k < k_stop, with the matrices of
    :func:`step_matrices` for those steps (step k at index k - base of ``ws``).

    U (K, 3 nc, m): per step the d theta, d theta', d theta'' of the corrected drives (rows
    d nc + c) per parameter. ``carry``, the state carried from one range of steps to the next:
    X = [Phi; Phid; Phidd] (3 nf, m) = d (phi, phi', phi'') / dx at step k_start - 1 (at the
    start: Phi = d phi_0 / dx, the start's static equilibrium, phi'_0 = 0, Phidd 0). Writes dP
    (K, 3, m) at those steps; returns False if the result is not finite.

    Per step: the right-hand side A X_{k-1} + B [U_{k-1}; U_k] (two BLAS products, nf x 3 nf
    and nf x 6 nc by m: the inputs of consecutive steps are consecutive rows of U), one LU
    solve with m right-hand sides, T Phi''_k = rhs, and the Newmark update of Phi, Phi'."""
    X = carry.X
    h, alpha = settings.h, settings.alpha
    nf = ws.T.shape[1]
    nc = ws.C.shape[2] - nf
    m = U.shape[2]
    beta = 0.25 * (1.0 - alpha) ** 2
    gamma = 0.5 - alpha
    c1 = h * h * (0.5 - beta)
    c2 = h * (1.0 - gamma)
    nu = 3 * nc
    U2 = U.reshape(U.shape[0] * nu, m)  # the inputs of steps k - 1 and k: rows (k - 1) nu ..
    rhs = np.empty((nf, m))
    du = np.empty((nf, m))
    for k in range(k_start, k_stop):
        b = k - base
        np.dot(ws.A[b], X, rhs)
        if k == 0:  # the inputs of the start alone (B's second half)
            for i in range(nf):
                for c in range(m):
                    acc = 0.0
                    for r in range(nu):
                        acc += ws.B[b, i, nu + r] * U[0, r, c]
                    rhs[i, c] += acc
        else:
            np.dot(ws.B[b], U2[(k - 1) * nu:(k + 1) * nu], du)
            for i in range(nf):
                for c in range(m):
                    rhs[i, c] += du[i, c]
        lu_solve(ws.T[b], ws.piv[b], rhs)
        for i in range(nf):
            for c in range(m):
                if k > 0:  # the Newmark predictor and its correction by Phi''_k
                    y = X[i, c] + h * X[nf + i, c] + c1 * X[2 * nf + i, c]
                    yd = X[nf + i, c] + c2 * X[2 * nf + i, c]
                    X[i, c] = y + beta * h * h * rhs[i, c]
                    X[nf + i, c] = yd + gamma * h * rhs[i, c]
                X[2 * nf + i, c] = rhs[i, c]
        for r in range(3):
            for c in range(m):
                acc = 0.0
                for i in range(nf):
                    acc += ws.C[b, r, i] * X[i, c]
                for cc in range(nc):
                    acc += ws.C[b, r, nf + cc] * U[k, cc, c]
                dP[k, r, c] = acc
        if not math.isfinite(dP[k, 0, 0]):
            return False
    return True


_SPARE: list[tuple[tuple[int, int, int, int], Workspace]] = []
_SPARE_LOCK = threading.Lock()
_SPARE_KEPT = 4  # workspaces kept for reuse (one per pass running at once)


def _workspace(samples: int, nf: int, nc: int, nodes: int) -> Workspace:
    """The :class:`Workspace` of a pass (A, B, T, piv, C for ``samples`` steps, L for
    ``nodes`` linearisations): a spare one of that size if there is one (:func:`_give_back`),
    else new arrays. First touching ~10 MB of fresh memory (n = 5, 901 steps) costs as much as
    computing the matrices; the passes of a search reuse it. A workspace belongs to one pass
    at a time: taken out of the spares under the lock, given back when the pass is done."""
    key = (samples, nf, nc, nodes)
    with _SPARE_LOCK:
        for i, (k, _) in enumerate(_SPARE):
            if k == key:
                return _SPARE.pop(i)[1]
    return Workspace(A=np.empty((samples, nf, 3 * nf)), B=np.empty((samples, nf, 6 * nc)),
                     T=np.empty((samples, nf, nf)), piv=np.zeros((samples, nf), dtype=np.int64),
                     C=np.empty((samples, 3, nf + nc)),
                     L=np.zeros((nodes, nf, blocks(nf, nc).width)))


def _give_back(ws: Workspace) -> None:
    """Keep a pass's workspace for the next pass (the most recent few, whatever their size)."""
    samples, nf = ws.piv.shape
    key = (samples, nf, ws.C.shape[2] - nf, ws.L.shape[0])
    with _SPARE_LOCK:
        _SPARE.append((key, ws))
        del _SPARE[:-_SPARE_KEPT]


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


def point_levers(model, cols: np.ndarray) -> PointLevers:
    """The :class:`PointLevers` of ``model`` for corrections of the drives ``cols`` (positions
    looked up by coordinate: a search asks for them at every pass)."""
    qidx = [int(i) for i in model.kernel.qidx]
    parent = [int(i) for i in model.kernel.parent]
    nj = len(qidx)
    upstream = np.zeros(nj, dtype=np.bool_)  # the joints that move P's body: its ancestors
    j = model.p_body
    while j >= 0:
        upstream[j] = True
        j = parent[j]
    flex_pos = {int(qi): i for i, qi in enumerate(model.flex_index)}
    drive_pos = {}
    for c, col in enumerate(cols):
        drive_pos[int(model.drive_index[col])] = c  # the last of repeated columns, as before
    flex_of = np.array([flex_pos.get(qi, -1) for qi in qidx], dtype=np.int64)
    drive_of = np.array([drive_pos.get(qi, -1) for qi in qidx], dtype=np.int64)
    return PointLevers(np.asarray(cols, dtype=np.int64), upstream, flex_of, drive_of,
                       model.p_body, model.p_offset)


def _accelerations(model, sim, h: float, alpha: float) -> np.ndarray:
    """The simulation's flexible accelerations phi'': its own, or (a simulation that did not
    keep them) from its velocities and the start's equations of motion (eq. 5)."""
    if sim.phi_dd is not None:
        return np.ascontiguousarray(sim.phi_dd)
    from flexarm_ros.model.dynamics import inverse_dynamics, mass_matrix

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
    return np.ascontiguousarray(newmark_accelerations(sim.phi_d, a0, h, alpha))


def trajectory_sensitivities(model, sim, cols: np.ndarray, U: np.ndarray, Phi0: np.ndarray,
                             *, exact: bool = True, every: int = 1,
                             threads: int | None = None) -> np.ndarray:
    """dP/dx (K, 3, m) along the simulation ``sim`` (of :func:`~flexarm_ros.model.simulate.
    simulate_drives`, nonlinear variant) for parameters x that move the drives ``cols`` by
    U (K, 3, nc, m) = d(theta, theta', theta'')/dx and the start's flexible state by Phi0 (nf, m).
    ``every``: the linearisation of the step is evaluated at every ``every``-th step and
    interpolated linearly in between (1: at every step: the exact derivative of the discrete
    map; larger: cheaper, see :func:`step_matrices`).

    The pass runs over ranges of ~:data:`CHUNK_STEPS` steps (starting at nodes): for each, the
    steps' matrices (:func:`step_matrices`: linearisations, factorised tangents, P's lever
    arms; independent of the other steps), then the recursion through them (:func:`propagate`).
    ``threads`` = 2 (default: :func:`~flexarm_ros.model.pipeline.pass_threads`, where a CPU is
    idle) computes the matrices in a second thread ahead of the recursion (both kernels release
    the GIL; the thread lives as long as the pass); 1: one range after the other in this
    thread, the range's matrices still in the cache when they are used. The result does not
    depend on it (the same operations in the same order)."""
    cfg = model.config
    if sim.variant != "nonlinear":
        raise ValueError("sensitivities: only the nonlinear variant (use finite differences)")
    alpha = cfg.integrator.hht_alpha if cfg.integrator.method == "hht" else 0.0
    h = float(sim.t[1] - sim.t[0])
    run = Run(sim.theta, sim.theta_d, sim.theta_dd, sim.phi, sim.phi_d,
              _accelerations(model, sim, h, alpha))
    levers = point_levers(model, cols)
    samples, _, nc, m = U.shape
    nf = model.flex_index.size
    every = max(1, int(every))
    settings = SensitivitySettings(h, float(alpha), bool(exact), every)
    threads = pass_threads() if threads is None else max(1, int(threads))
    U = np.ascontiguousarray(U).reshape(samples, 3 * nc, m)
    X = np.zeros((3 * nf, m))
    X[:nf] = Phi0
    carry = StateSensitivity(X)
    dP = np.empty((samples, 3, m))
    # ranges of steps that start at nodes: the matrices of one range (independent of the
    # other steps) while the sensitivities run through the previous one
    chunk = every * max(1, round(CHUNK_STEPS / every))
    ranges = [(a, min(a + chunk, samples)) for a in range(0, samples, chunk)]
    # the matrices of a few ranges at a time (in the cache when they are used): one range in
    # one thread, RING_SLOTS with two (the other thread runs ahead, as far as they reach)
    slots = 1 if threads < 2 else RING_SLOTS
    ws = _workspace(min(samples, slots * chunk), nf, nc, (samples - 1 + every - 1) // every + 1)
    ws.L.fill(0.0)  # the blocks a linearisation with exact=False leaves out

    def base(r: tuple[int, int]) -> int:  # the index of step 0 in the range's slot
        return r[0] - (r[0] // chunk % slots) * chunk

    def matrices(r: tuple[int, int]) -> bool:
        return step_matrices(model.kernel, model.coordinates, model.gravity, settings, run,
                             levers, r[0], r[1], base(r), ws)

    def sensitivities(r: tuple[int, int]) -> bool:
        check_cancel()  # a cancelled request stops here (flexarm_ros.cancel; this thread's)
        return propagate(settings, ws, base(r), U, r[0], r[1], carry, dP)

    ok = pipeline(matrices, sensitivities, ranges, threads, slots)
    if not ok:
        raise RuntimeError("sensitivities: a step's tangent is singular or the result not finite")
    _give_back(ws)
    return dP
