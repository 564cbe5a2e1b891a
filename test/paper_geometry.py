"""The paper's rigid arm from its geometry alone: an independent forward kinematics for tests.

Section 2 of the paper (docs/model.md): column 0.58 m, links 1.0, 2.5 and 0.6 m; theta2/theta3
raise the links about -y; the wrist is Rz(theta4z) Ry(theta4y) Rx(theta4x); link 4 along its x.
"""

from __future__ import annotations

import math

import numpy as np

COLUMN, LINK2, LINK3, LINK4 = 0.58, 1.0, 2.5, 0.6  # m


def _Ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _Rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def closed_form_P(theta: np.ndarray) -> np.ndarray:
    """P of the rigid paper arm at the drive angles ``theta`` (theta1, 2, 3, 4x, 4y, 4z)."""
    t1, t2, t3, _t4x, t4y, t4z = theta
    R2 = _Rz(t1) @ _Ry(-t2)
    R3 = R2 @ _Ry(-t3)
    ex = np.array([1.0, 0, 0])
    wrist = np.array([0, 0, COLUMN]) + R2 @ ex * LINK2 + R3 @ ex * LINK3
    R4 = R3 @ _Rz(t4z) @ _Ry(t4y)  # Rx(theta4x) turns link 4 about its own x axis
    return wrist + R4 @ ex * LINK4
