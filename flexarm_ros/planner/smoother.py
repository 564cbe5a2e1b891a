"""Rest-to-rest drive profiles as chains of moving-average filters (Biagiotti & Melchiorri's
"smoothers"), the rigid arm's time-optimal motion at the drive limits, and its lower bound T*.

A step of height Delta passed through moving-average filters of time constants T_1..T_m (a box
of width T_i, unit area, each) is a rest-to-rest motion of duration sum T_i; it is Delta times
the distribution function of a sum of independent uniform variables U[0, T_i], so in closed form

    s(t)    = Delta / (m! prod T_i)       sum_S (-1)^|S| (t - T_S)_+^m,
    s^(k)(t) = Delta / ((m-k)! prod T_i)  sum_S (-1)^|S| (t - T_S)_+^(m-k),

over the subsets S of the filters, T_S = sum_{i in S} T_i (the k-th derivative of a truncated
power). With T_1 >= T_2 >= T_3 (L. Biagiotti, C. Melchiorri, *Trajectory Planning for Automatic
Machines and Robots*, Springer 2008, sect. 4.2.2; *FIR filters for online trajectory planning
with time- and frequency-domain specifications*, Control Eng. Practice 20 (2012) 1385-1399):

* |s'| <= Delta / T_1, |s''| <= Delta / (T_1 T_2), |s'''| <= Delta / (T_1 T_2 T_3), each reached;
  with three filters the acceleration is continuous and zero at both ends (the double-S /
  seven-segment jerk-limited profile), with four it is C1;
* a box of width T has transfer function (1 - e^{-sT}) / (sT), zero at s = i 2 pi k / T: a
  filter whose time constant is a multiple of the period of an (undamped) mode leaves that mode
  at rest after the motion -- the frequency-domain specification of the 2012 paper. For a
  damped mode (pole -sigma + i omega_d) the box leaves about zeta of the vibration; weighted
  e^{-sigma t} over a damped period it vanishes at the pole (:class:`Chain`), the residual
  of a mode being the input's Laplace transform at its pole.

The rigid arm's time-optimal rest-to-rest motion of a drive within |v| <= V, |a| <= A is the
bang-bang/trapezoid velocity profile, duration (e.g. Biagiotti & Melchiorri 2008, eq. 3.9)

    T* = Delta / V + V / A    if Delta >= V^2 / A,    else    T* = 2 sqrt(Delta / A);

it starts and ends with an acceleration jump. Every motion within the limits lasts at least T*
(also those that start and end with zero acceleration: the two filters (Delta / V, V / A) of the
trapezoid with a third of width T_3 -> 0 reach it). Of several drives moving together, the
slowest one's T* bounds the motion.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace

import numpy as np


def smoother(t: np.ndarray, delta: np.ndarray | float, time_constants: tuple[float, ...],
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s(t), s'(t), s''(t) of a step of ``delta`` (per column: (K, drives) for a (drives,)
    ``delta``) through moving-average filters of ``time_constants`` (s, each > 0, at least
    three so that the acceleration is continuous), starting at t = 0 (module docstring)."""
    T = tuple(float(x) for x in time_constants)
    if len(T) < 3 or not all(x > 0 and math.isfinite(x) for x in T):
        raise ValueError(f"time_constants: {T} must be at least three finite values > 0")
    m = len(T)
    t = np.asarray(t, dtype=float)
    out = [np.zeros_like(t) for _ in range(3)]
    for size in range(m + 1):
        for subset in itertools.combinations(T, size):
            x = np.maximum(t - sum(subset), 0.0)
            sign = -1.0 if size % 2 else 1.0
            for k in range(3):
                out[k] += sign * x ** (m - k) / math.factorial(m - k)
    scale = 1.0 / math.prod(T)
    d = np.asarray(delta, dtype=float)
    end = t >= sum(T) - 1e-12  # at rest at the end (the sum cancels only to rounding)
    s = np.where(end, 1.0, out[0] * scale)
    v = np.where(end, 0.0, out[1] * scale)
    a = np.where(end, 0.0, out[2] * scale)
    if d.ndim == 0:
        return d * s, d * v, d * a
    return s[:, None] * d, v[:, None] * d, a[:, None] * d


def time_optimal_duration(delta: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray,
                          ) -> float:
    """T*: the rigid arm's minimum duration of the rest-to-rest move ``delta`` (per drive) within
    the drive limits (bang-bang / trapezoid, module docstring), the slowest drive's."""
    d = np.abs(np.asarray(delta, dtype=float))
    V = np.asarray(velocity, dtype=float) * np.ones_like(d)
    A = np.asarray(acceleration, dtype=float) * np.ones_like(d)
    moving = d > 0
    d, V, A = d[moving], V[moving], A[moving]
    if not d.size:
        return 0.0
    trapezoid = d >= V**2 / A
    T = np.where(trapezoid, d / V + V / A, 2.0 * np.sqrt(d / np.where(trapezoid, 1.0, A)))
    return float(T.max())


def limit_constants(delta: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray,
                    ) -> tuple[float, float]:
    """(T_v, T_a): the two filters of the synchronised time-optimal profile (every drive moves
    along s(t) / Delta together): T_v = max Delta_i / V_i (the velocity limit, or the triangle's
    sqrt(Delta / A) when it is never reached), T_a = the smallest with Delta_i / (T_v T_a) <= A_i;
    T_v + T_a = T* when one drive is the slowest in both."""
    d = np.abs(np.asarray(delta, dtype=float))
    V = np.asarray(velocity, dtype=float) * np.ones_like(d)
    A = np.asarray(acceleration, dtype=float) * np.ones_like(d)
    c = float(np.max(d / A))  # T_v T_a >= c
    Tv = max(float(np.max(d / V)), math.sqrt(c))
    return Tv, c / Tv


def _exp_truncated_power(x: np.ndarray, n: int, width: float, decay: float) -> np.ndarray:
    """I_n(x) = int_0^width w(tau) (x - tau)_+^n / n! dtau with w(tau) = e^{-decay tau} / Z,
    Z = int_0^width e^{-decay tau} dtau (unit area): the exponentially weighted box applied to a
    truncated power, in closed form (with r = x - tau, the antiderivative of e^{decay r} r^n / n!
    is e^{decay r} sum_j (-1)^j r^(n-j) / ((n-j)! decay^(j+1)))."""
    x = np.asarray(x, dtype=float)
    if decay * width < 1e-9:  # the plain box
        f = lambda y: np.maximum(y, 0.0) ** (n + 1) / math.factorial(n + 1)
        return (f(x) - f(x - width)) / width
    Z = (1.0 - math.exp(-decay * width)) / decay

    def F(r: np.ndarray) -> np.ndarray:  # the antiderivative, times e^{-decay x}
        return np.exp(decay * (r - x)) * sum((-1) ** j * r ** (n - j) / (
            math.factorial(n - j) * decay ** (j + 1)) for j in range(n + 1))
    lo = np.maximum(x - width, 0.0)
    return np.where(x > 0, (F(np.maximum(x, 0.0)) - F(lo)) / Z, 0.0)


@dataclass(frozen=True)
class Chain:
    """A chain of moving-average filters (module docstring): the boxes ``uniforms`` (s) and,
    if ``mode`` > 0, one filter of width ``mode`` whose weight decays as e^{-decay t}: for a
    mode of damping sigma = zeta omega and damped period T_d = 2 pi / omega_d, a width k T_d
    with ``decay`` = sigma makes the filter's transfer function vanish at the mode's pole
    s = -sigma + i omega_d, int_0^{k T_d} e^{-sigma t} e^{-s t} dt = 0, so the damped mode is
    left at rest too (a plain box of the damped period leaves about zeta of the vibration).
    ``repeats`` = k > 1 repeats that one-period filter k times (a comb of k impulses of 1/k at
    0, T_d, .. (k-1) T_d convolved with it): the same zero, with weights that restart every
    period, so that their peak over their mean is that of one period (sigma T_d / (1 -
    e^{-sigma T_d})), not of k. With a mode filter, two boxes; without, at least three."""

    uniforms: tuple[float, ...]
    mode: float = 0.0
    decay: float = 0.0
    repeats: int = 1

    def __post_init__(self) -> None:
        T = tuple(float(x) for x in self.uniforms)
        object.__setattr__(self, "uniforms", T)
        need = 2 if self.mode > 0 else 3
        if len(T) != need and not (self.mode == 0 and len(T) >= 3):
            raise ValueError(f"Chain: {len(T)} boxes; give {need} with mode {self.mode}")
        if not all(x > 0 and math.isfinite(x) for x in T) or self.mode < 0 or self.decay < 0:
            raise ValueError(f"Chain: boxes {T} must be > 0, mode and decay >= 0")

    @property
    def duration(self) -> float:
        return float(sum(self.uniforms) + self.repeats * self.mode)

    def profile(self, t: np.ndarray, delta: np.ndarray | float,
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """s, s', s'' of a step of ``delta`` through the chain (as :func:`smoother`)."""
        if self.mode == 0:
            return smoother(t, delta, self.uniforms)
        t = np.asarray(t, dtype=float)
        out = [np.zeros_like(t) for _ in range(3)]
        for size in range(3):
            for subset in itertools.combinations(self.uniforms, size):
                sign = -1.0 if size % 2 else 1.0
                for j in range(self.repeats):
                    for k in range(3):
                        out[k] += sign * _exp_truncated_power(
                            t - sum(subset) - j * self.mode, 2 - k, self.mode, self.decay)
        scale = 1.0 / (math.prod(self.uniforms) * self.repeats)
        end = t >= self.duration - 1e-12
        s = np.where(end, 1.0, out[0] * scale)
        v = np.where(end, 0.0, out[1] * scale)
        a = np.where(end, 0.0, out[2] * scale)
        d = np.asarray(delta, dtype=float)
        if d.ndim == 0:
            return d * s, d * v, d * a
        return s[:, None] * d, v[:, None] * d, a[:, None] * d

    def peaks(self, samples: int = 4001) -> tuple[float, float]:
        """max |s'|, max |s''| of the unit step (on ``samples`` points)."""
        _, v, a = self.profile(np.linspace(0.0, self.duration, samples), 1.0)
        return float(np.abs(v).max()), float(np.abs(a).max())

    def summary(self) -> dict:
        return {"boxes_s": list(self.uniforms), "mode_filter_s": self.mode,
                "mode_decay_1_s": self.decay, "mode_repeats": self.repeats,
                "duration_s": self.duration}


def _within(chain: Chain, vmax: float, amax: float) -> bool:
    v, a = chain.peaks()
    return v <= vmax * (1 + 1e-9) and a <= amax * (1 + 1e-9)


def mode_matched_chain(delta: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray,
                       jerk_time: float, period: float, decay: float = 0.0,
                       max_multiple: int = 8) -> tuple[Chain, int]:
    """The shortest :class:`Chain` within the limits with a mode filter of k damped periods
    (``period``, ``decay`` = zeta omega; k <= ``max_multiple``) and two boxes: the jerk box at
    least ``jerk_time`` and a free one, the smallest (bisection on the sampled peaks) that keeps
    every drive within its limits; or the mode filter short and the boxes (T_v, T_a) of the
    limits, stretched. Returns the chain and the index of its free box (:func:`stretched_chain`)."""
    d = np.abs(np.asarray(delta, dtype=float))
    V = np.asarray(velocity, dtype=float) * np.ones_like(d)
    A = np.asarray(acceleration, dtype=float) * np.ones_like(d)
    moving = d > 0
    vmax, amax = float(np.min(V[moving] / d[moving])), float(np.min(A[moving] / d[moving]))
    best: tuple[Chain, int] | None = None
    for k in range(1, max_multiple + 1):
        for other, free in (((jerk_time,), 0), (limit_constants(d, V, A)[1:], 0)):
            if best is not None and k * period + jerk_time + sum(other) >= best[0].duration:
                continue  # the free box is at least jerk_time: no shorter chain here
            make = lambda x, other=other, k=k: Chain((x, *other), period, decay, k)
            hi = 1.0
            while not _within(make(hi), vmax, amax):
                hi *= 2.0
            lo = jerk_time
            if _within(make(lo), vmax, amax):
                hi = lo
            while hi - lo > 1e-9:  # s
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if _within(make(mid), vmax, amax) else (mid, hi)
            chain = make(hi)
            if best is None or chain.duration < best[0].duration - 1e-12:
                best = (chain, free)
    assert best is not None
    return best


def stretched_chain(chain: Chain, free: int, duration: float) -> Chain:
    """``chain`` with its box ``free`` lengthened so that it lasts ``duration``."""
    extra = duration - chain.duration
    if extra < -1e-12:
        raise ValueError(f"duration {duration} is shorter than the chain's {chain.duration} s")
    boxes = tuple(c + max(extra, 0.0) if i == free else c for i, c in enumerate(chain.uniforms))
    return replace(chain, uniforms=boxes)
