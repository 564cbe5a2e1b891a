"""Drive functions alpha^(i)(t) of eq. (6): prescribed angle, rate and acceleration of a drive.

The paper's fig. 4 shows the "standard course of the acceleration of a drive": an accelerating
phase followed by a braking phase that mirrors it, with no formula. The default reading is the
**cycloidal** law, a sine half-wave of acceleration and its mirror image:

    theta(t) = theta0 + Delta (tau - sin(2 pi tau) / (2 pi)),  tau = (t - t0) / T,
    theta''(t) = 2 pi Delta / T^2 sin(2 pi tau),

which starts and ends with zero velocity *and* zero acceleration. The usual alternatives:

* ``trapezoidal``: trapezoidal velocity (constant acceleration for T/4, coast, mirrored braking);
* ``bang_bang``: constant acceleration for T/2 then the mirrored constant braking;
* ``quintic``: the minimum-jerk polynomial 10 tau^3 - 15 tau^4 + 6 tau^5;
* ``constant``: the drive holds its angle;
* ``table``: (t, angle) samples, interpolated by a C2 cubic spline with zero end slopes
  (clamped: the drive starts and ends at rest), for measured or externally planned motions;
* ``spin_up``: Kane, Ryan and Banerjee's (1987) ramp of the rate to a constant ``speed``, which
  then holds (the drive does not stop).

All return arrays (theta, theta', theta'') on a time grid; outside [t0, t0 + T] the drive rests.
"""

from __future__ import annotations

import math

import numpy as np

from flexarm_ros.description.motion import DriveSpec, Motion
from flexarm_ros.errors import ConfigError


def _profile(law: str, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised law s(tau), s'(tau), s''(tau) on tau in [0, 1], s(0) = 0, s(1) = 1."""
    if law == "cycloidal":
        w = 2.0 * math.pi
        return tau - np.sin(w * tau) / w, 1.0 - np.cos(w * tau), w * np.sin(w * tau)
    if law == "quintic":
        return (10 * tau**3 - 15 * tau**4 + 6 * tau**5, 30 * tau**2 - 60 * tau**3 + 30 * tau**4,
                60 * tau - 180 * tau**2 + 120 * tau**3)
    if law == "bang_bang":
        a = 4.0
        first = tau < 0.5
        s = np.where(first, 0.5 * a * tau**2, 1.0 - 0.5 * a * (1.0 - tau) ** 2)
        v = np.where(first, a * tau, a * (1.0 - tau))
        acc = np.where(first, a, -a)
        return s, v, acc
    if law == "trapezoidal":
        ta = 0.25  # accelerating fraction of the motion
        vmax = 1.0 / (1.0 - ta)
        a = vmax / ta
        s = np.where(tau < ta, 0.5 * a * tau**2,
                     np.where(tau <= 1 - ta, 0.5 * a * ta**2 + vmax * (tau - ta),
                              1.0 - 0.5 * a * (1.0 - tau) ** 2))
        v = np.where(tau < ta, a * tau, np.where(tau <= 1 - ta, vmax, a * (1.0 - tau)))
        acc = np.where(tau < ta, a, np.where(tau <= 1 - ta, 0.0, -a))
        return s, v, acc
    raise ValueError(f"drive law {law!r} is not one of cycloidal, quintic, bang_bang, trapezoidal")


def _spin_up(start: float, speed: float, t0: float, T: float, t: np.ndarray,
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Kane, Ryan and Banerjee's spin-up: rate Omega(t) = (Omega_s / T)(t - (T / 2 pi)
    sin(2 pi t / T)) for 0 <= t - t0 <= T, then Omega_s; angle and acceleration by integration
    and differentiation (theta(t0 + T) = start + Omega_s T / 2)."""
    tau = np.clip(t - t0, 0.0, T)
    w = 2.0 * math.pi / T
    theta = start + speed / T * (0.5 * tau**2 + (np.cos(w * tau) - 1.0) / w**2)
    rate = speed / T * (tau - np.sin(w * tau) / w)
    acc = np.where((t >= t0) & (t <= t0 + T), speed / T * (1.0 - np.cos(w * tau)), 0.0)
    after = np.maximum(t - t0 - T, 0.0)
    return theta + speed * after, np.where(t > t0 + T, speed, rate), acc


def evaluate_drive(spec: DriveSpec, t: np.ndarray, duration: float | None = None,
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """theta, theta', theta'' (rad, rad/s, rad/s^2) of one drive on the times ``t`` (s);
    ``duration`` is used when the spec gives none (the motion's t_k)."""
    t = np.asarray(t, dtype=float)
    if spec.law == "constant":
        return np.full_like(t, spec.start), np.zeros_like(t), np.zeros_like(t)
    if spec.law == "table":
        ts = np.array([s[0] for s in spec.samples])
        ys = np.array([s[1] for s in spec.samples])
        from scipy.interpolate import CubicSpline  # here: `flexarm simulate` need not load scipy

        spline = CubicSpline(ts, ys, bc_type="clamped")
        tc = np.clip(t, ts[0], ts[-1])
        inside = (t >= ts[0]) & (t <= ts[-1])
        return spline(tc), np.where(inside, spline(tc, 1), 0.0), np.where(inside, spline(tc, 2), 0.0)
    T = float(spec.duration if spec.duration is not None else duration)
    if spec.law == "spin_up":
        return _spin_up(spec.start, float(spec.speed), spec.t0, T, t)
    delta = float(spec.end) - spec.start
    tau = np.clip((t - spec.t0) / T, 0.0, 1.0)
    s, v, a = _profile(spec.law, tau)
    moving = ((t >= spec.t0) & (t <= spec.t0 + T)).astype(float)
    return spec.start + delta * s, delta / T * v * moving, delta / T**2 * a * moving


def drive_arrays(motion: Motion, t: np.ndarray, drives: tuple[str, ...] | None = None,
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drive angles, rates and accelerations of the drives ``drives`` (URDF joint names, e.g.
    ``model.drive_names``; default: the motion's drives in its order), each of shape
    (len(t), len(drives)), columns in that order."""
    drives = tuple(motion.drives) if drives is None else tuple(drives)
    missing = [d for d in drives if d not in motion.drives]
    if missing:
        raise ConfigError(f"motion.drives: missing {missing}; the robot's drives are {list(drives)}")
    cols = [evaluate_drive(motion.drives[d], t, motion.duration) for d in drives]
    return tuple(np.stack([c[k] for c in cols], axis=1) for k in range(3))  # type: ignore[return-value]
