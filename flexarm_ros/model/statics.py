"""Static equilibrium of the flexible coordinates under gravity (initial state of eq. 5).

At rest with the drives held at theta, eq. (5) reduces to C phi + G_f(theta, phi) = 0. Starting a
simulation undeformed would release the whole gravity sag (~0.2 m at the paper's data) as a
vibration, so every simulation starts from this equilibrium.
"""

from __future__ import annotations

import numpy as np

from flexarm_ros.model import kernels
from flexarm_ros.model.rfe import RfeModel


class EquilibriumError(RuntimeError):
    """The Newton iteration for the static equilibrium did not converge."""


def static_equilibrium(model: RfeModel, theta: np.ndarray, *, linear: bool | None = None,
                       tol: float = 1e-12, max_iter: int = 50) -> np.ndarray:
    """phi solving C phi + G_f(theta, phi) = 0 for the drive angles ``theta`` (rad, eq. 4 drives).

    Newton's method with a finite-difference tangent C + dG_f/dphi (the geometric stiffness of
    gravity), compiled (:func:`flexarm_ros.model.kernels.static_equilibrium`: the planner asks
    for hundreds of equilibria). The linear variant (eq. 3) evaluates G_f at phi = 0: one
    linear solve.
    """
    linear = model.config.flexible.variant == "linear" if linear is None else linear
    nf = len(model.flex_index)
    if nf == 0:
        return np.zeros(0)
    phi = np.zeros(nf)
    steps, residual = kernels.static_equilibrium(
        model.kernel, model.coordinates, model.gravity, np.ascontiguousarray(theta, dtype=float),
        bool(linear), float(tol), int(max_iter), phi)
    if steps < 0:
        raise EquilibriumError(
            f"static equilibrium not found in {max_iter} Newton steps (residual {residual:.3g}"
            " N m); the link may be too soft to carry its load: check E, the section and link "
            "4's mass")
    return phi
