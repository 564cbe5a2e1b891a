"""The Newmark / HHT-alpha integration of eq. (5) with the drives prescribed (kinematic input,
eq. 6), compiled: :func:`integrate` advances the flexible coordinates phi and returns the drive
moments M as a by-product.

It takes the model as :class:`~flexarm_ros.model.kernels.KernelModel` and
:class:`~flexarm_ros.model.kernels.Coordinates`, its constants as :class:`NewmarkSettings`, the
drive histories as :class:`Drives` and writes the run into :class:`Response`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from flexarm_ros.model.articulated import (
    ArticulatedData,
    articulated_accelerations,
    articulated_data,
    articulated_inertias,
    articulated_reset,
    articulated_solve,
)
from flexarm_ros.model.jit import JIT, njit
from flexarm_ros.model.kernels import (
    ChainData,
    Coordinates,
    KernelModel,
    chain_data,
    fk,
    points_into,
    rnea_backward,
    rnea_forward,
)

# Status codes of integrate()
OK, NOT_CONVERGED, NOT_FINITE = 0, 1, 2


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


class Drives(NamedTuple):
    """The prescribed drive histories of eq. (6), (steps + 1, nd) each, columns in the order of
    ``Coordinates.drive_index``: angles theta (rad; m for a prismatic drive), rates and
    accelerations."""

    theta: np.ndarray
    theta_d: np.ndarray
    theta_dd: np.ndarray


class Response(NamedTuple):
    """What :func:`integrate` writes, one row per step: the flexible coordinates phi, their
    rates and accelerations (steps + 1, nf), the drive moments M (steps + 1, nd; N m or N) and
    the Newton iterations of each step (steps + 1,); with the drive moments also ``points``
    (steps + 1, npt, 3): the positions in {0} of the points ``point_offsets`` (npt, 3) fixed in
    the bodies ``point_bodies`` (at least npt,) at the simulated state (the nonlinear
    kinematics of eq. 2 the drive moments are computed at: P for free, without a kinematics
    pass of its own; npt = points.shape[1], 0: none)."""

    phi: np.ndarray
    phi_d: np.ndarray
    phi_dd: np.ndarray
    moments: np.ndarray
    iterations: np.ndarray
    point_bodies: np.ndarray
    point_offsets: np.ndarray
    points: np.ndarray


class _Buffers(NamedTuple):
    """Work arrays of one :func:`integrate`: the chain's (:class:`ChainData`) and the
    articulated-body solve's (:class:`ArticulatedData`); the Newton system's diagonal k, right-hand
    side r and solution x (nq,, indexed like q), the correction delta; f of the last step (f_old)
    and of the current iterate (f_it), all (nf,); the iterate's phi, phi' (ph, phd) and phi''
    (a_new), (1, nf) (rows like those of :class:`Response`, read by the same kernels);
    is_flex (nq,) marks the flexible coordinates."""

    chain: ChainData
    art: ArticulatedData
    k: np.ndarray
    r: np.ndarray
    x: np.ndarray
    delta: np.ndarray
    f_old: np.ndarray
    f_it: np.ndarray
    ph: np.ndarray
    phd: np.ndarray
    a_new: np.ndarray
    is_flex: np.ndarray


@njit(**JIT)
def _buffers(nj: int, coords: Coordinates) -> _Buffers:
    """Fresh :class:`_Buffers` for a chain of nj bodies."""
    nf = coords.flex_index.shape[0]
    nq = nf + coords.drive_index.shape[0]
    is_flex = np.zeros(nq, dtype=np.bool_)
    for i in range(nf):
        is_flex[coords.flex_index[i]] = True
    return _Buffers(chain_data(nj, nq), articulated_data(nj), np.zeros(nq), np.zeros(nq),
                    np.zeros(nq), np.empty(nf), np.empty(nf), np.empty(nf), np.empty((1, nf)),
                    np.empty((1, nf)), np.empty((1, nf)), is_flex)


@njit(**JIT)
def _load_drives(k: int, drives: Drives, drive_idx: np.ndarray, q: np.ndarray, qd: np.ndarray,
                 qdd: np.ndarray) -> None:
    """q, q', q'' (eq. 4 order) of the drives: their values of step k."""
    theta, theta_d, theta_dd = drives.theta, drives.theta_d, drives.theta_dd
    for i in range(drive_idx.shape[0]):
        q[drive_idx[i]] = theta[k, i]
        qd[drive_idx[i]] = theta_d[k, i]
        qdd[drive_idx[i]] = theta_dd[k, i]


@njit(**JIT)
def _load_flex(row: int, ph: np.ndarray, phd: np.ndarray, a: np.ndarray, with_a: bool,
               undeformed: bool, flex_idx: np.ndarray, q: np.ndarray, qd: np.ndarray,
               qdd: np.ndarray) -> None:
    """q, q', q'' of the flexible coordinates: row ``row`` of ph, phd, a (phi, phi', phi'';
    phi'' = 0 unless ``with_a``); ``undeformed`` puts phi = phi' = 0."""
    for i in range(flex_idx.shape[0]):
        q[flex_idx[i]] = 0.0 if undeformed else ph[row, i]
        qd[flex_idx[i]] = 0.0 if undeformed else phd[row, i]
        qdd[flex_idx[i]] = a[row, i] if with_a else 0.0


@njit(**JIT)
def _inverse_dynamics(K: KernelModel, gravity: np.ndarray, linear: bool, c: ChainData) -> None:
    """c.tau = the RNEA at c.q, c.qd, c.qdd (the linear variant without B q': q' = 0), with the
    kinematics c.R, p, z at that configuration. (:func:`_advance` calls the same three kernels
    itself, so that no arrays are counted per step.)"""
    fk(K, c.q, c.R, c.p, c.z)
    rnea_forward(K, c.zero if linear else c.qd, c.qdd, gravity, c.R, c.p, c.z, c.work)
    rnea_backward(K, c.p, c.z, c.tau, c.work)


@njit(**JIT)
def _moments_row(k: int, drive_idx: np.ndarray, tau: np.ndarray, moments: np.ndarray) -> None:
    """Row k of the drive moments: the RNEA's tau at the drives."""
    for i in range(drive_idx.shape[0]):
        moments[k, i] = tau[drive_idx[i]]


@njit(**JIT)
def _start(K: KernelModel, coords: Coordinates, gravity: np.ndarray, settings: NewmarkSettings,
           drives: Drives, phi0: np.ndarray, phid0: np.ndarray, out: Response,
           b: _Buffers) -> bool:
    """Step 0: phi, phi' from phi0, phid0, the initial accelerations from A_ff phi''_0 = -f_0
    and f_0 into b.f_old (and the drive moments), the Newton matrix's diagonal k of the later
    steps into b.k; False if A_ff is not positive definite."""
    flex_idx, c_f, d_f = coords.flex_index, coords.stiffness, coords.damping
    nf = flex_idx.shape[0]
    for i in range(nf):
        out.phi[0, i] = phi0[i]
        out.phi_d[0, i] = phid0[i]
    c = b.chain
    _load_drives(0, drives, coords.drive_index, c.q, c.qd, c.qdd)
    _load_flex(0, out.phi, out.phi_d, out.phi_dd, False, settings.linear, flex_idx, c.q, c.qd,
               c.qdd)
    _inverse_dynamics(K, gravity, settings.linear, c)
    for i in range(nf):
        b.f_old[i] = c.tau[flex_idx[i]] + c_f[i] * out.phi[0, i] + d_f[i] * out.phi_d[0, i]
        b.r[flex_idx[i]] = -b.f_old[i]
        b.k[flex_idx[i]] = 0.0
    if not articulated_solve(K, c.R, c.p, c.z, b.is_flex, b.k, b.r, b.x, b.art):
        return False
    for i in range(nf):
        out.phi_dd[0, i] = b.x[flex_idx[i]]
    gamma_n, beta_n, h = 0.5 - settings.hht_alpha, 0.25 * (1.0 - settings.hht_alpha) ** 2, settings.h
    for i in range(nf):  # the Newton matrix's diagonal of the later steps (see _advance)
        b.k[flex_idx[i]] = (1.0 + settings.hht_alpha) * (gamma_n * h * d_f[i]
                                                        + beta_n * h * h * c_f[i])
    out.iterations[0] = 0
    if settings.with_moments:
        _load_flex(0, out.phi, out.phi_d, out.phi_dd, True, False, flex_idx, c.q, c.qd, c.qdd)
        _inverse_dynamics(K, gravity, False, c)
        _moments_row(0, coords.drive_index, c.tau, out.moments)
        points_into(c.R, c.p, out.point_bodies, out.point_offsets, out.points, 0)
    return True


@njit(**JIT)
def _predict(k: int, phi_dd: np.ndarray, a_new: np.ndarray) -> None:
    """The predictor of step k -> k + 1: phi'' extrapolated linearly (a_new row 0)."""
    for i in range(a_new.shape[1]):
        a_new[0, i] = 2.0 * phi_dd[k, i] - phi_dd[k - 1, i] if k > 0 else phi_dd[k, i]


@njit(**JIT)
def _newmark_state(k: int, h: float, beta_n: float, gamma_n: float, out: Response,
                   a_new: np.ndarray, ph: np.ndarray, phd: np.ndarray) -> None:
    """phi, phi' of step k + 1 (rows 0 of ph, phd) by the Newmark rule from step k and the
    iterate phi''_{k+1} = a_new row 0."""
    phi, phi_d, phi_dd = out.phi, out.phi_d, out.phi_dd
    for i in range(a_new.shape[1]):
        ph[0, i] = (phi[k, i] + h * phi_d[k, i]
                    + h * h * ((0.5 - beta_n) * phi_dd[k, i] + beta_n * a_new[0, i]))
        phd[0, i] = phi_d[k, i] + h * ((1.0 - gamma_n) * phi_dd[k, i] + gamma_n * a_new[0, i])


@njit(**JIT)
def _residual(coords: Coordinates, hht_alpha: float, tau: np.ndarray, b: _Buffers) -> None:
    """The right-hand side b.r = k a - ((1 + alpha_H) f - alpha_H f_k) of the Newton step at the
    iterate (f from the RNEA's tau), and f at the iterate into b.f_it."""
    flex_idx, c_f, d_f = coords.flex_index, coords.stiffness, coords.damping
    r, f_old, f_it, ph, phd, a_new, kd = b.r, b.f_old, b.f_it, b.ph, b.phd, b.a_new, b.k
    for i in range(flex_idx.shape[0]):
        fi = tau[flex_idx[i]] + c_f[i] * ph[0, i] + d_f[i] * phd[0, i]
        r[flex_idx[i]] = kd[flex_idx[i]] * a_new[0, i] - ((1.0 + hht_alpha) * fi - hht_alpha * f_old[i])
        f_it[i] = fi  # f at this iterate, for the next step's f_old


@njit(**JIT)
def _correct(flex_idx: np.ndarray, scale: float, b: _Buffers) -> float:
    """The Newton update: delta = x - a_new, a_new = x; returns the largest position
    correction scale |delta| (scale = beta_N h^2)."""
    x, delta, a_new = b.x, b.delta, b.a_new
    corr = 0.0
    for i in range(flex_idx.shape[0]):
        delta[i] = x[flex_idx[i]] - a_new[0, i]
        a_new[0, i] = x[flex_idx[i]]
        corr = max(corr, abs(delta[i]) * scale)
    return corr


@njit(**JIT)
def _accept(k: int, coords: Coordinates, h: float, beta_n: float, gamma_n: float,
            out: Response, b: _Buffers) -> bool:
    """Accept step k + 1 into row k + 1 of ``out``; f_{k+1} = f at the last iterate + the exact
    change of C phi + D phi' into b.f_old. False if phi is not finite or beyond 1e3 rad."""
    c_f, d_f = coords.stiffness, coords.damping
    phi, phi_d, phi_dd = out.phi, out.phi_d, out.phi_dd
    delta, f_old, f_it, a_new = b.delta, b.f_old, b.f_it, b.a_new
    finite = True
    for i in range(c_f.shape[0]):
        d_a = delta[i]
        phi_dd[k + 1, i] = a_new[0, i]
        phi[k + 1, i] = (
            phi[k, i] + h * phi_d[k, i] + h * h * ((0.5 - beta_n) * phi_dd[k, i] + beta_n * a_new[0, i])
        )
        phi_d[k + 1, i] = phi_d[k, i] + h * ((1.0 - gamma_n) * phi_dd[k, i] + gamma_n * a_new[0, i])
        f_old[i] = f_it[i] + c_f[i] * beta_n * h * h * d_a + d_f[i] * gamma_n * h * d_a
        if not math.isfinite(phi[k + 1, i]) or abs(phi[k + 1, i]) > 1e3:
            finite = False
    return finite


@njit(**JIT)
def integrate(K: KernelModel, coords: Coordinates, gravity: np.ndarray, settings: NewmarkSettings,
              drives: Drives, phi0: np.ndarray, phid0: np.ndarray, out: Response) -> tuple[int, int]:
    """Newmark / HHT-alpha integration of eq. (5) with the drives prescribed (eq. 6).

    Unknowns are the flexible coordinates phi, from phi0, phid0; the drive values theta(t_k)
    with their rates come from the drive functions (``drives``). Per step the HHT-alpha
    equilibrium (alpha_H = ``settings.hht_alpha``)

        A_ff phi''_{k+1} + (1 + alpha_H) f_{k+1} - alpha_H f_k = 0,
        f = [B q' + G]_f + A_f,theta theta'' + C phi + D phi',

    is solved by Newton iterations with the tangent A_ff + gamma_N h (1 + alpha_H) D +
    beta_N h^2 (1 + alpha_H) C (configuration-dependent parts of f are left out of the tangent:
    they are small against C). alpha_H = 0 is the trapezoidal Newmark rule (beta_N = 1/4,
    gamma_N = 1/2); for alpha_H < 0, beta_N = (1 - alpha_H)^2 / 4, gamma_N = 1/2 - alpha_H. The
    predictor extrapolates phi'' linearly; the iteration stops when the position correction
    beta_N h^2 |d phi''| <= tolerance; f_k of the next step is the last iterate's, updated exactly
    in its linear part C phi + D phi'. The Newton matrix S = A_ff + diag(k) is never formed:
    each iteration solves S phi''_new = k phi'' - ((1 + alpha_H) f - alpha_H f_k) (the same
    Newton step, without the product A_ff phi'') by the articulated-body recursion
    (:func:`~flexarm_ros.model.articulated.articulated_solve`, O(n) where composite bodies and
    Cholesky were O(n^2) and O(n^3); equal to them to rounding).

    ``settings.linear`` selects the linear variant (eq. 3): A and the forcing are evaluated at the
    undeformed configuration phi = 0 with the velocity-product terms B q' dropped, so the
    equations are linear in phi (and miss the centrifugal stiffening/deflection, as the paper
    notes).

    Writes ``out``: phi, phi_d, phi_dd, (if ``settings.with_moments``) the drive moments from the
    full nonlinear inverse dynamics at the simulated state and the points at it (P, with the
    kinematics of that pass), and the Newton iterations per step;
    returns (status, step index): status OK, NOT_CONVERGED or NOT_FINITE.
    """
    b = _buffers(K.qidx.shape[0], coords)
    if not _start(K, coords, gravity, settings, drives, phi0, phid0, out, b):
        return NOT_FINITE, 0
    return _advance(K, coords, gravity, settings, drives, 0, drives.theta.shape[0] - 1, out, b)


@njit(**JIT)
def _advance(K: KernelModel, coords: Coordinates, gravity: np.ndarray, settings: NewmarkSettings,
             drives: Drives, k0: int, k1: int, out: Response, b: _Buffers) -> tuple[int, int]:
    """Steps k0 -> k1 of :func:`integrate` (rows k0 + 1 .. k1 of ``out``); the state it carries
    from one step to the next is in ``out`` and ``b.f_old``. Returns (status, last row).

    Each step: Newton iterations on phi''_{k+1} from the predictor (the forces at the iterate
    by fk and the RNEA, the step by the articulated-body solve), then the step accepted and, with
    the drive moments, the inverse dynamics at the accepted state. The arrays are taken out of
    the tuples here, once per call, and every kernel of the step is called from this loop: a
    kernel holding arrays across a call of another costs numba's atomic reference counts of
    them per call (~480 atomic operations a step at n = 5 before)."""
    flex_idx, drive_idx = coords.flex_index, coords.drive_index
    c, w, free = b.chain, b.art, b.is_flex
    q, qd, qdd, tau, R, p, z, work = c.q, c.qd, c.qdd, c.tau, c.R, c.p, c.z, c.work
    kd, r, x, ph, phd, a_new = b.k, b.r, b.x, b.ph, b.phd, b.a_new
    phi, phi_d, phi_dd, iterations = out.phi, out.phi_d, out.phi_dd, out.iterations
    moments, bodies, offsets, points = out.moments, out.point_bodies, out.point_offsets, out.points
    h, hht_alpha, linear = settings.h, settings.hht_alpha, settings.linear
    tolerance, max_iterations = settings.tolerance, settings.max_iterations
    qd_f = c.zero if linear else qd  # the linear variant's forces without B q'
    beta_n = 0.25 * (1.0 - hht_alpha) ** 2
    gamma_n = 0.5 - hht_alpha
    for k in range(k0, k1):
        _predict(k, phi_dd, a_new)
        converged = False
        it = 0
        while it < max_iterations:
            it += 1
            _newmark_state(k, h, beta_n, gamma_n, out, a_new, ph, phd)
            # f at the iterate: [B q' + G]_f + A_f,theta theta'' (phi'' = 0), as _inverse_dynamics
            _load_drives(k + 1, drives, drive_idx, q, qd, qdd)
            _load_flex(0, ph, phd, a_new, False, linear, flex_idx, q, qd, qdd)
            fk(K, q, R, p, z)
            rnea_forward(K, qd_f, qdd, gravity, R, p, z, work)
            rnea_backward(K, p, z, tau, work)
            # Newton: S (a + delta) = S a - (A_ff a + (1 + alpha_H) f - alpha_H f_k) = k a - (...)
            # with S = A_ff + diag(k): the matrix-vector product A_ff a cancels; S x = r by the
            # articulated-body solve at the iterate's kinematics (articulated_solve's passes)
            _residual(coords, hht_alpha, tau, b)
            articulated_reset(K, free, w)
            if not articulated_inertias(K, R, p, z, free, kd, r, w):
                return NOT_FINITE, k + 1
            articulated_accelerations(K, p, z, free, x, w)
            corr = _correct(flex_idx, beta_n * h * h, b)
            if not math.isfinite(corr):
                return NOT_FINITE, k + 1
            if corr <= tolerance:
                converged = True
                break
        if not _accept(k, coords, h, beta_n, gamma_n, out, b):
            return NOT_FINITE, k + 1
        iterations[k + 1] = it
        if not converged:
            return NOT_CONVERGED, k + 1
        if settings.with_moments:  # the drive moments and points at the accepted state
            _load_flex(k + 1, phi, phi_d, phi_dd, True, False, flex_idx, q, qd, qdd)
            fk(K, q, R, p, z)
            rnea_forward(K, qd, qdd, gravity, R, p, z, work)
            rnea_backward(K, p, z, tau, work)
            _moments_row(k + 1, drive_idx, tau, moments)
            points_into(R, p, bodies, offsets, points, k + 1)  # points' rows decide (0: none)
    return OK, k1


@njit(**JIT)
def _begin(K: KernelModel, coords: Coordinates, gravity: np.ndarray, settings: NewmarkSettings,
           drives: Drives, phi0: np.ndarray, phid0: np.ndarray, out: Response,
           ) -> tuple[bool, _Buffers]:
    """Step 0 of :func:`integrate` and the buffers the later steps carry on with."""
    b = _buffers(K.qidx.shape[0], coords)
    return _start(K, coords, gravity, settings, drives, phi0, phid0, out, b), b


CHUNK_S = 0.1
"""Wall time aimed at per compiled call of :func:`integrate_in_chunks` (so a cancel waits
about that long; a call costs some microseconds more than the loop inside one)."""

MAX_CHUNK_STEPS = 1 << 16
"""Most steps per compiled call of :func:`integrate_in_chunks`."""


def integrate_in_chunks(K: KernelModel, coords: Coordinates, gravity: np.ndarray,
                        settings: NewmarkSettings, drives: Drives, phi0: np.ndarray,
                        phid0: np.ndarray, out: Response, between: Callable[[], None],
                        ) -> tuple[int, int]:
    """:func:`integrate` in compiled calls of about :data:`CHUNK_S` each, ``between()`` before
    each (a cancel check: it may raise to stop the run). The first call is one step; each
    next one is sized from the last one's wall time (at most 4 times more steps): a model whose
    one step takes longer (the paper arm at n = 200: 0.4 s on the shared machine) is checked at
    every step, the paper arm at n = 3 (67 us a step) about every 1500 steps. The same
    operations in the same order whatever the sizes: the result is
    bit-identical to :func:`integrate`'s."""
    ok, b = _begin(K, coords, gravity, settings, drives, phi0, phid0, out)
    if not ok:
        return NOT_FINITE, 0
    steps = drives.theta.shape[0] - 1
    k0, chunk = 0, 1
    while k0 < steps:
        between()
        k1 = min(k0 + chunk, steps)
        start = time.perf_counter()
        status, k = _advance(K, coords, gravity, settings, drives, k0, k1, out, b)
        if status != OK:
            return status, k
        elapsed = time.perf_counter() - start
        chunk = int(min(4 * chunk, MAX_CHUNK_STEPS,
                        max(1.0, chunk * CHUNK_S / max(elapsed, 1e-9))))
        k0 = k1
    return OK, steps
