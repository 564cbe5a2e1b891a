"""Input shaping baseline: ZV and ZVD shapers built from the arm's first vibration mode.

The classical alternative to the optimisation: convolve the nominal drive commands with a train of
impulses timed and scaled so that the vibration they excite in one mode (frequency omega, damping
zeta) cancels (Singer & Seering 1990). With K = exp(-zeta pi / sqrt(1 - zeta^2)) and the damped
half period T/2 = pi / (omega sqrt(1 - zeta^2)):

* ZV:  amplitudes [1, K] / (1 + K) at [0, T/2];
* ZVD: amplitudes [1, 2K, K^2] / (1 + K)^2 at [0, T/2, T] (robust to frequency errors).

The shaped motion lasts T/2 (ZV) or T (ZVD) longer than the nominal one.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from flexarm_ros.description.motion import Motion
from flexarm_ros.model.drives import drive_arrays
from flexarm_ros.model.dynamics import gravity_forces, mass_matrix
from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.model.simulate import model_for
from flexarm_ros.model.statics import static_equilibrium
from flexarm_ros.planner.problem import step_converged
from flexarm_ros.planner.settings import PAPER, PlanSettings
from flexarm_ros.trajectory import JointTrajectory, sample_times


def shaper(kind: str, omega: float, zeta: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Impulse times (s) and amplitudes of a ``"zv"`` or ``"zvd"`` shaper for one mode."""
    if not omega > 0 or not 0 <= zeta < 1:
        raise ValueError(f"shaper: omega {omega!r} must be > 0 and zeta {zeta!r} in [0, 1)")
    wd = omega * np.sqrt(1.0 - zeta**2)
    K = np.exp(-zeta * np.pi / np.sqrt(1.0 - zeta**2))
    half = np.pi / wd
    if kind == "zv":
        return np.array([0.0, half]), np.array([1.0, K]) / (1.0 + K)
    if kind == "zvd":
        return np.array([0.0, half, 2 * half]), np.array([1.0, 2 * K, K**2]) / (1.0 + K) ** 2
    raise ValueError(f"shaper kind {kind!r} is not 'zv' or 'zvd'")


def first_mode(model: RfeModel, theta: np.ndarray) -> tuple[float, float]:
    """Frequency (rad/s) and damping ratio of the lowest mode of the flexible coordinates about
    the static equilibrium at drive angles ``theta``: eigenvalues of (C + K_g, A_ff) with the
    geometric stiffness K_g of gravity by finite differences; zeta = beta omega / 2 for the
    stiffness-proportional sde damping d = beta c."""
    f = model.flex_index
    q = np.zeros(model.nq)
    q[model.drive_index] = theta
    q[f] = static_equilibrium(model, theta)
    A = mass_matrix(model, q)[np.ix_(f, f)]
    g0 = gravity_forces(model, q)[f]
    Kg = np.zeros((len(f), len(f)))
    for k in range(len(f)):
        e = q.copy()
        e[f[k]] += 1e-7
        Kg[:, k] = (gravity_forces(model, e)[f] - g0) / 1e-7
    Kt = np.diag(model.stiffness) + 0.5 * (Kg + Kg.T)
    # the generalised symmetric problem Kt v = w^2 A v as a standard one: A = L L^T,
    # L^-1 Kt L^-T u = w^2 u (numpy; scipy.linalg's import would cost the planner's start-up)
    L_inv = np.linalg.inv(np.linalg.cholesky(A))
    w2 = np.linalg.eigvalsh(L_inv @ Kt @ L_inv.T)
    omega = float(np.sqrt(np.min(w2)))
    return omega, model.config.flexible.damping * omega / 2.0


def shape(t: np.ndarray, signal: np.ndarray, times: np.ndarray, amplitudes: np.ndarray) -> np.ndarray:
    """Convolve a signal sampled on the uniform grid ``t`` (held at its first/last value outside)
    with an impulse train: sum_i A_i signal(t - t_i). Works on angles, rates and accelerations
    alike (rates and accelerations are zero before the start, so hold their ends at zero)."""
    out = np.zeros_like(signal)
    for ti, ai in zip(times, amplitudes):
        out += ai * np.stack([np.interp(t - ti, t, signal[:, j]) for j in range(signal.shape[1])],
                             axis=1)
    return out


def shaped_trajectory(model: RfeModel, motion: Motion, kind: str, settings: PlanSettings = PAPER,
                      ) -> tuple[JointTrajectory, PlanSettings, float, dict]:
    """The nominal motion input-shaped (``"zv"``/``"zvd"``) for the arm's first mode at the start
    pose: its trajectory (the shaped drive functions, exact, sampled at ``sample_rate``), the
    settings to score it with (the residual window stretched to cover the shaper's extra
    duration), the time its motion ends, and the shaper."""
    model = model_for(model, motion)  # the motion's own payload, as the simulator runs it
    names = tuple(model.drive_names)
    omega, zeta = first_mode(model, drive_arrays(motion, np.zeros(1), names)[0][0])
    times, amps = shaper(kind, omega, zeta)
    extra = float(times[-1])
    s = replace(settings, residual_time=max(settings.residual_time, extra))
    ta = s.approach_time
    end = ta + motion.duration + extra
    t = sample_times(end, s.sample_rate)
    arrays = [sum(a * d for a, d in zip(amps, dd)) for dd in
              zip(*[drive_arrays(motion, t - ta - ti, names) for ti in times])]
    info = {"kind": kind, "mode_frequency_hz": omega / (2 * np.pi), "mode_damping": zeta,
            "impulse_times_s": times.tolist(), "impulse_amplitudes": amps.tolist()}
    return JointTrajectory(t, *arrays, np.zeros_like(arrays[0]), names), s, end, info


def shaped_baseline(model: RfeModel, motion: Motion, kind: str,
                    settings: PlanSettings = PAPER) -> dict:
    """The input-shaped nominal motion (:func:`shaped_trajectory`) scored like a plan with
    ``settings``, executed with a step-converged integrator."""
    model = model_for(model, motion)  # built once: shaped_trajectory then uses it as it is
    traj, s, end, info = shaped_trajectory(model, motion, kind, settings)
    m, _ = step_converged(model, motion, s, traj, motion_end=end)
    return {**info, "objective": m["objective"], "metrics": m}
