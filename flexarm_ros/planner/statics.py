"""Static pre-compensation: drive offsets that put P, sagging under gravity, on the rigid path."""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from flexarm_ros.config import DRIVES
from flexarm_ros.model.dynamics import points
from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.model.statics import static_equilibrium


def static_compensation(model: RfeModel, theta: np.ndarray, drives: list[str]) -> np.ndarray:
    """Offsets (rad) of ``drives`` such that, at rest in static equilibrium, P lies where the
    rigid arm's P is at the drive angles ``theta``: radius and height of P are matched (drives 2
    and 3 raise the arm; one drive matches them in the least-squares sense)."""
    cols = [DRIVES.index(d) for d in drives]
    q = np.zeros(model.nq)
    q[model.drive_index] = theta
    target = points(model, q)["P"]

    def residual(offsets: np.ndarray) -> np.ndarray:
        th = np.array(theta, float)
        th[cols] += offsets
        q = np.zeros(model.nq)
        q[model.drive_index] = th
        q[model.flex_index] = static_equilibrium(model, th)
        P = points(model, q)["P"]
        return np.array([np.hypot(P[0], P[1]) - np.hypot(target[0], target[1]), P[2] - target[2]])

    return least_squares(residual, np.zeros(len(cols)), xtol=1e-12, ftol=1e-14).x
