"""The time laws and the arc geometry of tasks in space (:mod:`flexarm_ros.planner.tasks`): s(t)
on the path parameter within the limits, and the circle of a Pilz CIRC."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexarm_ros.errors import ConfigError

PROFILES = ("trapezoidal", "cycloidal")


class TaskError(ConfigError):
    """A task is malformed, unreachable or violates its limits; the message names the field."""


# --------------------------------------------------------------------------------------------
# Time law on the path parameter
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TimeLaw:
    """s(t) from 0 to ``length`` in ``duration`` seconds, at rest at both ends.

    trapezoidal: acceleration ``accel`` for ``t_acc``, cruise, braking -accel for ``t_acc``;
    cycloidal: s = L (tau - sin(2 pi tau) / 2 pi), tau = t / T (peak rate 2L/T, peak
    acceleration 2 pi L / T^2).
    """

    profile: str
    length: float
    duration: float
    t_acc: float = 0.0
    accel: float = 0.0

    @property
    def peak_rate(self) -> float:
        if self.profile == "cycloidal":
            return 2.0 * self.length / self.duration
        return self.accel * self.t_acc

    @property
    def peak_acceleration(self) -> float:
        if self.profile == "cycloidal":
            return 2.0 * math.pi * self.length / self.duration**2
        return self.accel

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """s, s', s'' at the times ``t`` (held at 0 before and at ``length`` after)."""
        t = np.clip(np.asarray(t, float), 0.0, self.duration)
        L, T = self.length, self.duration
        if self.profile == "cycloidal":
            w = 2.0 * math.pi / T
            return (L * (t / T - np.sin(w * t) / (2 * math.pi)), L / T * (1 - np.cos(w * t)),
                    L / T * w * np.sin(w * t) * (t < T))
        a, ta = self.accel, self.t_acc
        v = a * ta
        acc = t < ta
        dec = t > T - ta
        s = np.where(acc, 0.5 * a * t**2,
                     np.where(dec, L - 0.5 * a * (T - t) ** 2, 0.5 * a * ta**2 + v * (t - ta)))
        sd = np.where(acc, a * t, np.where(dec, a * (T - t), v))
        sdd = np.where(acc, a, np.where(dec & (t < T), -a, 0.0))
        return s, sd, sdd

    def stretched(self, k: float) -> TimeLaw:
        """The same law k times slower: rates / k, accelerations / k^2."""
        return TimeLaw(self.profile, self.length, self.duration * k, self.t_acc * k,
                       self.accel / k**2)


def time_law(length: float, profile: str, max_rate: float = math.inf,
             max_acceleration: float = math.inf, duration: float | None = None,
             where: str = "task") -> TimeLaw:
    """The time law of ``profile`` over ``length`` within the limits; with ``duration`` of that
    duration (refused if it breaks a limit), else the fastest one the limits allow."""
    if profile not in PROFILES:
        raise TaskError(f"{where}.profile: {profile!r} is not one of {list(PROFILES)}")
    L = float(length)
    if duration is None:
        if not (math.isfinite(max_rate) and math.isfinite(max_acceleration)):
            raise TaskError(f"{where}: give a duration or both velocity and acceleration limits")
        if profile == "cycloidal":
            T = max(2.0 * L / max_rate, math.sqrt(2.0 * math.pi * L / max_acceleration))
            return TimeLaw("cycloidal", L, T)
        v = min(max_rate, math.sqrt(max_acceleration * L))  # triangle if the line is short
        ta = v / max_acceleration
        return TimeLaw("trapezoidal", L, L / v + ta, ta, max_acceleration)
    T = float(duration)
    law = (TimeLaw("cycloidal", L, T) if profile == "cycloidal"
           else TimeLaw("trapezoidal", L, T, T / 4, L / (T / 4 * (T - T / 4))))
    rate, acc = law.peak_rate, law.peak_acceleration
    if rate > max_rate * (1 + 1e-12) or acc > max_acceleration * (1 + 1e-12):
        need = max(T * rate / max_rate, T * math.sqrt(acc / max_acceleration))
        raise TaskError(
            f"{where}.duration: {T:g} s needs a path rate {rate:.4g} and acceleration {acc:.4g}, "
            f"beyond the limits ({max_rate:.4g}, {max_acceleration:.4g}); give >= {need:.4g} s")
    return law


# --------------------------------------------------------------------------------------------
# Geometry of the path of P
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Arc:
    """The circle through the start with centre ``center``, radius ``radius``, in the plane of the
    unit vectors e1 (centre -> start) and e2 (direction of motion at the start), swept by
    ``angle`` (rad)."""

    center: np.ndarray
    radius: float
    e1: np.ndarray
    e2: np.ndarray
    angle: float

    def point(self, u: np.ndarray) -> np.ndarray:
        phi = np.asarray(u, float)[:, None] / self.radius
        return self.center + self.radius * (np.cos(phi) * self.e1 + np.sin(phi) * self.e2)


def circle(start: np.ndarray, goal: np.ndarray, *, interim: np.ndarray | None = None,
           center: np.ndarray | None = None, where: str = "CIRC") -> Arc:
    """The arc from ``start`` to ``goal`` through ``interim``, or about ``center`` (shorter way)."""
    if np.linalg.norm(goal - start) < 1e-6:
        raise TaskError(f"{where}.goal: equals the start; a CIRC needs a distinct goal")
    if interim is not None:
        a, b = interim - start, goal - start
        n = np.cross(a, b)
        if np.linalg.norm(n) < 1e-6 * np.linalg.norm(a) * np.linalg.norm(b) or min(
                np.linalg.norm(a), np.linalg.norm(goal - interim)) < 1e-6:
            raise TaskError(f"{where}.interim: start, interim and goal are collinear (or "
                            "coincide); they define no circle -- move the interim point off the line")
        # circumcentre of the triangle start, interim, goal
        c = start + (np.dot(a, a) * np.cross(b, n) + np.dot(b, b) * np.cross(n, a)) / (
            2 * np.dot(n, n))
        r = float(np.linalg.norm(start - c))
        e1 = (start - c) / r
        e2 = np.cross(n / np.linalg.norm(n), e1)  # towards the interim point from the start
        def ang(p: np.ndarray) -> float:
            v = (p - c) / r
            return math.atan2(float(v @ e2), float(v @ e1)) % (2 * math.pi)
        angle = ang(goal)
        if ang(interim) > angle:  # then the arc through the interim point goes the other way
            e2, angle = -e2, 2 * math.pi - angle
        return Arc(c, r, e1, e2, angle)
    r1, r2 = float(np.linalg.norm(start - center)), float(np.linalg.norm(goal - center))
    if abs(r1 - r2) > 1e-4:
        raise TaskError(f"{where}.center: start and goal are {r1:.6g} m and {r2:.6g} m from it; "
                        "they must be equidistant (within 0.1 mm)")
    e1 = (start - center) / r1
    v = goal - center - ((goal - center) @ e1) * e1
    if np.linalg.norm(v) < 1e-6 * r1:
        raise TaskError(f"{where}.center: start, centre and goal are collinear; the plane of the "
                        "arc is undefined -- use an interim point")
    e2 = v / np.linalg.norm(v)
    angle = math.atan2(float((goal - center) @ e2), float((goal - center) @ e1))
    return Arc(np.asarray(center, float), r1, e1, e2, angle)
