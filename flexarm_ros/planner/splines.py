"""The splines of the drive corrections (eq. 9, fig. 7): the paper's natural cubic spline through
the decisive values, and the rest-to-rest quintic spline, as basis matrices over a time grid.
"""

from __future__ import annotations

import numpy as np

BOUNDARIES = ("natural", "rest")
"""The spline end conditions: the paper's natural cubic, or the rest-to-rest quintic."""


class NaturalCubicSpline:
    """The interpolating cubic spline with zero second derivative at both ends (the paper's
    spline, fig. 7), for values of shape (len(nodes), m): the C2 piecewise cubic whose second
    derivatives M at the nodes solve the tridiagonal system of continuity of the slope,
    h_{i-1} M_{i-1} + 2 (h_{i-1} + h_i) M_i + h_i M_{i+1} = 6 (s_i - s_{i-1}), M_0 = M_n = 0
    (s: the chords' slopes). Written out in numpy because ``scipy.interpolate`` alone costs
    about 0.3 s of every planner start; outside the nodes it extends its end cubics, as scipy's
    ``CubicSpline(..., bc_type="natural")`` does (the test compares the two)."""

    def __init__(self, nodes: np.ndarray, values: np.ndarray) -> None:
        x = np.asarray(nodes, dtype=float)
        y = np.asarray(values, dtype=float)
        if x.ndim != 1 or x.size < 2 or np.any(np.diff(x) <= 0):
            raise ValueError("nodes: at least two, strictly increasing")
        if y.shape[0] != x.size:
            raise ValueError(f"values: {y.shape[0]} rows for {x.size} nodes")
        h = np.diff(x)
        chord = np.diff(y, axis=0) / h.reshape(-1, *([1] * (y.ndim - 1)))
        M = np.zeros_like(y)
        if x.size > 2:
            T = (np.diag(2.0 * (h[:-1] + h[1:])) + np.diag(h[1:-1], 1) + np.diag(h[1:-1], -1))
            M[1:-1] = np.linalg.solve(T, 6.0 * (chord[1:] - chord[:-1]))
        self.x, self.y, self.h, self.M = x, y, h, M

    def __call__(self, t: np.ndarray | float, nu: int = 0) -> np.ndarray:
        """The spline (``nu`` = 0), its first or second derivative at ``t``."""
        t = np.asarray(t, dtype=float)
        i = np.clip(np.searchsorted(self.x, t, side="right") - 1, 0, self.x.size - 2)
        shape = t.shape + (1,) * (self.y.ndim - 1)
        h = self.h[i].reshape(shape)
        a = (self.x[i + 1].reshape(shape) - t.reshape(shape)) / h  # 1 at node i, 0 at node i+1
        b = 1.0 - a
        y0, y1, m0, m1 = self.y[i], self.y[i + 1], self.M[i], self.M[i + 1]
        if nu == 0:
            return a * y0 + b * y1 + h * h / 6.0 * ((a**3 - a) * m0 + (b**3 - b) * m1)
        if nu == 1:
            return (y1 - y0) / h + h / 6.0 * ((1.0 - 3.0 * a * a) * m0 + (3.0 * b * b - 1.0) * m1)
        if nu == 2:
            return a * m0 + b * m1
        raise ValueError(f"nu: {nu} is not 0, 1 or 2")


def spline_basis(nodes: np.ndarray, t: np.ndarray, boundary: str, blend: float = 0.0,
                 ) -> np.ndarray:
    """Basis of the correction spline Delta alpha (eq. 9, fig. 7) through values at ``nodes``,
    evaluated on the times ``t``: an array B of shape (3, len(t), len(nodes)) with
    Delta alpha^(d)(t) = B[d] @ values for d = 0, 1, 2 (value, rate, acceleration).

    ``natural``: the paper's cubic spline with free end slopes (second derivative zero at the
    ends; the rate jumps at the ends). ``rest``: the quintic spline with zero rate **and**
    acceleration at both ends (C4 inside), so the corrected drive starts and stops with bounded
    jerk and no jump of velocity or acceleration. ``blend`` > 0 (natural only) brings the
    natural spline to rest at both ends: over the first and the last ``blend`` seconds it is
    replaced by the quintic polynomial that joins its value, rate and acceleration there to
    zero rate and acceleration at the end (the start keeps its value, zero at a pinned t0).
    Outside [nodes[0], nodes[-1]] the correction holds its end value. Interpolation is linear in
    the values, so B is computed once per grid: the corrections, and their derivatives with
    respect to the decisive values, are matrix products.
    """
    nodes = np.asarray(nodes, dtype=float)
    t = np.asarray(t, dtype=float)
    eye = np.eye(nodes.size)
    if boundary == "natural":
        spline = NaturalCubicSpline(nodes, eye)
    elif boundary == "rest":
        from scipy.interpolate import make_interp_spline  # ~0.3 s to import: only where used

        rest = [(1, np.zeros(nodes.size)), (2, np.zeros(nodes.size))]  # zero rate, acceleration
        spline = make_interp_spline(nodes, eye, k=5, bc_type=(rest, rest))
    else:
        raise ValueError(f"boundary: {boundary!r} is not one of {list(BOUNDARIES)}")
    tc = np.clip(t, nodes[0], nodes[-1])
    inside = ((t >= nodes[0]) & (t <= nodes[-1]))[:, None]
    B = np.stack([spline(tc), np.where(inside, spline(tc, 1), 0.0),
                  np.where(inside, spline(tc, 2), 0.0)])
    if blend > 0:
        t0, t1 = nodes[0], nodes[-1]
        for a, b, at_start in ((t0, t0 + blend, True), (t1 - blend, t1, False)):
            seg = (tc >= a) & (tc <= b)
            if not seg.any():
                continue
            inner = b if at_start else a
            state = np.stack([spline(inner, d) for d in range(3)])  # (3, n) at the inner end
            end = np.stack([spline(a if at_start else b), np.zeros(nodes.size),
                            np.zeros(nodes.size)])
            s0, s1 = (end, state) if at_start else (state, end)
            B[:, seg] = _quintic_hermite((tc[seg] - a) / blend, blend, s0, s1)
            B[1:, seg & ~inside[:, 0]] = 0.0
    return B


def _quintic_hermite(s: np.ndarray, h: float, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Value, rate, acceleration (3, len(s), n) of the quintic on [0, h] (s = time / h) with the
    value, rate and acceleration ``start`` (3, n) at s = 0 and ``end`` at s = 1 (the polynomial
    of :func:`flexarm_ros.trajectory.sample`)."""
    s = s[:, None]
    p0, v0, a0 = start[0], h * start[1], h * h * start[2]
    p1, v1, a1 = end[0], h * end[1], h * h * end[2]
    dp = p1 - p0
    c3 = 10 * dp - 6 * v0 - 4 * v1 - 1.5 * a0 + 0.5 * a1
    c4 = -15 * dp + 8 * v0 + 7 * v1 + 1.5 * a0 - a1
    c5 = 6 * dp - 3 * v0 - 3 * v1 - 0.5 * a0 + 0.5 * a1
    pos = p0 + s * (v0 + s * (0.5 * a0 + s * (c3 + s * (c4 + s * c5))))
    vel = (v0 + s * (a0 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))) / h
    acc = (a0 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))) / h**2
    return np.stack([pos, vel, acc])
