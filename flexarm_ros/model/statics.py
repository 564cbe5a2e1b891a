"""Static equilibrium of the flexible coordinates under gravity (initial state of eq. 5).

At rest with the drives held at theta, eq. (5) reduces to C phi + G_f(theta, phi) = 0. Starting a
simulation undeformed would release the whole gravity sag (~0.2 m at the paper's data) as a
vibration, so every simulation starts from this equilibrium.
"""

from __future__ import annotations

import numpy as np

from flexarm_ros.model.dynamics import gravity_forces
from flexarm_ros.model.rfe import RfeModel


class EquilibriumError(RuntimeError):
    """The Newton iteration for the static equilibrium did not converge."""


def static_equilibrium(model: RfeModel, theta: np.ndarray, *, linear: bool | None = None,
                       tol: float = 1e-12, max_iter: int = 50) -> np.ndarray:
    """phi solving C phi + G_f(theta, phi) = 0 for the drive angles ``theta`` (rad, eq. 4 drives).

    Newton's method with a finite-difference tangent C + dG_f/dphi (the geometric stiffness of
    gravity). The linear variant (eq. 3) evaluates G_f at phi = 0: one linear solve.
    """
    linear = model.config.flexible.variant == "linear" if linear is None else linear
    nf = len(model.flex_index)
    if nf == 0:
        return np.zeros(0)
    q = np.zeros(model.nq)
    q[model.drive_index] = theta
    f = model.flex_index
    C = model.stiffness

    def residual(phi: np.ndarray) -> np.ndarray:
        q[f] = 0.0 if linear else phi
        return C * phi + gravity_forces(model, q)[f]

    phi = np.zeros(nf)
    r = residual(phi)
    if linear:
        return -r / C
    for _ in range(max_iter):
        J = np.diag(C)
        h = 1e-7
        for k in range(nf):
            e = phi.copy()
            e[k] += h
            J[:, k] = (residual(e) - r) / h
        step = np.linalg.solve(J, -r)
        phi = phi + step
        r = residual(phi)
        if np.max(np.abs(step)) < tol or np.max(np.abs(r)) < tol * np.max(C):
            return phi
    raise EquilibriumError(
        f"static equilibrium not found in {max_iter} Newton steps (residual {np.max(np.abs(r)):.3g}"
        " N m); the link may be too soft to carry its load: check E, the section and link 4's mass"
    )
