"""Static equilibrium of the flexible coordinates under gravity (initial state of eq. 5).

At rest with the drives held at theta, eq. (5) reduces to C phi + G_f(theta, phi) = 0. Starting a
simulation undeformed would release the whole gravity sag (~0.2 m at the paper's data) as a
vibration, so every simulation starts from this equilibrium.
"""

from __future__ import annotations

import math

import numpy as np

from flexarm_ros.model.jit import JIT, njit
from flexarm_ros.model.kernels import Coordinates, KernelModel, fk, frame_buffers, rnea
from flexarm_ros.model.linalg import lu_factor, lu_solve
from flexarm_ros.model.rfe import RfeModel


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
def solve_equilibrium(K: KernelModel, coords: Coordinates, gravity: np.ndarray,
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


class EquilibriumError(RuntimeError):
    """The Newton iteration for the static equilibrium did not converge."""


def static_equilibrium(model: RfeModel, theta: np.ndarray, *, linear: bool | None = None,
                       tol: float = 1e-12, max_iter: int = 50) -> np.ndarray:
    """phi solving C phi + G_f(theta, phi) = 0 for the drive angles ``theta`` (rad, eq. 4 drives).

    Newton's method with a finite-difference tangent C + dG_f/dphi (the geometric stiffness of
    gravity), compiled (:func:`solve_equilibrium`: the planner asks
    for hundreds of equilibria). The linear variant (eq. 3) evaluates G_f at phi = 0: one
    linear solve.
    """
    linear = model.config.flexible.variant == "linear" if linear is None else linear
    nf = len(model.flex_index)
    if nf == 0:
        return np.zeros(0)
    phi = np.zeros(nf)
    steps, residual = solve_equilibrium(
        model.kernel, model.coordinates, model.gravity, np.ascontiguousarray(theta, dtype=float),
        bool(linear), float(tol), int(max_iter), phi)
    if steps < 0:
        raise EquilibriumError(
            f"static equilibrium not found in {max_iter} Newton steps (residual {residual:.3g}"
            " N m); the link may be too soft to carry its load: check E, the section and link "
            "4's mass")
    return phi
