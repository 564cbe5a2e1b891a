"""Simulation of the arm under kinematic input (eqs. 5-6): the public entry point of the model.

:func:`simulate` runs a :class:`~flexarm_ros.description.motion.Motion`; :func:`simulate_drives` runs drive
angles given as arrays (what the planner and the simulator node use). Both start from the static
equilibrium under gravity and integrate the flexible coordinates with Newmark / HHT-alpha.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from flexarm_ros import cancel
from flexarm_ros.description.motion import Motion
from flexarm_ros.model import newmark
from flexarm_ros.model.drives import drive_arrays
from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.model.statics import static_equilibrium
from flexarm_ros.model.trajectory_points import (
    deformed_points,
    tip_deflection,
    trajectory_points,
)


class SimulationError(RuntimeError):
    """The integration failed: Newton did not converge or the state stopped being finite."""


@dataclass(frozen=True)
class Simulation:
    """Time histories of one run, one row per time step (SI units, radians).

    t (K,); theta, theta_d, theta_dd (K, 6) drive angles/rates/accelerations (eq. 6);
    phi, phi_d (K, nf) flexible coordinates; moments (K, 6) drive moments M (eq. 5);
    P, P_rigid (K, 3) end point and the rigid arm's end point at the same drive angles, in {0};
    tip_deflection (K, 3) end of the first flexible link (the paper's link 3) minus its rigid
    position, in its undeformed frame (for link 3: x along the link, y horizontal, z up-normal:
    gravity sag is negative z).
    Drive columns are ordered as ``drive_names`` (the paper arm: DRIVES).
    """

    t: np.ndarray
    theta: np.ndarray
    theta_d: np.ndarray
    theta_dd: np.ndarray
    phi: np.ndarray
    phi_d: np.ndarray
    moments: np.ndarray
    P: np.ndarray
    P_rigid: np.ndarray | None  # None: not computed (simulate_drives(..., only_P=True))
    tip_deflection: np.ndarray | None
    iterations: np.ndarray
    variant: str
    wall_time: float
    flex_names: tuple[str, ...] = field(default=())
    drive_names: tuple[str, ...] = field(default=())
    phi_dd: np.ndarray | None = None  # (K, nf): the integrator's flexible accelerations

    @property
    def radius(self) -> np.ndarray:
        """r_P: radius of the projection of P on the X0-Y0 plane (eq. 7 for the real arm)."""
        return np.hypot(self.P[:, 0], self.P[:, 1])

    @property
    def radius_rigid(self) -> np.ndarray:
        """r_P^0 of eq. (7) at the simulated drive angles."""
        return np.hypot(self.P_rigid[:, 0], self.P_rigid[:, 1])

    def moments_at(self, t: np.ndarray) -> np.ndarray:
        """The drive moments M (eq. 5) at the instants ``t`` (s), linearly interpolated
        between the steps, (len(t), drives): the feedforward efforts a trajectory sampled at
        ``t`` publishes for the motion this simulation executed."""
        return np.column_stack([np.interp(t, self.t, c) for c in self.moments.T])


def time_grid(t_end: float, step: float) -> np.ndarray:
    """Uniform grid 0, h, ..., t_end (the last step shortened to land on t_end is avoided by
    rounding the number of steps: h is adjusted to t_end / round(t_end / step))."""
    steps = max(1, int(round(t_end / step)))
    return np.linspace(0.0, t_end, steps + 1)


def simulate_drives(model: RfeModel, t: np.ndarray, theta: np.ndarray, theta_d: np.ndarray,
                    theta_dd: np.ndarray, *, variant: str | None = None,
                    phi0: np.ndarray | None = None, phid0: np.ndarray | None = None,
                    moments: bool = True, only_P: bool = False) -> Simulation:
    """Integrate eq. (5) for prescribed drive histories on the uniform grid ``t``.

    theta, theta_d, theta_dd: (K, nd) arrays, columns ordered as ``model.drive_names``.
    The flexible coordinates start from ``phi0`` (default: static equilibrium at theta[0]) at rest.
    ``moments=False`` skips the drive moments (left zero), which an optimiser does not need;
    ``only_P=True`` computes of the points only P itself (``P_rigid`` and ``tip_deflection``
    are None): what the compensation objective reads, at half the forward kinematics.
    """
    start = time.perf_counter()
    cfg = model.config
    variant = variant or cfg.flexible.variant
    if variant not in ("linear", "nonlinear"):
        raise ValueError(f"variant: {variant!r} is not 'linear' or 'nonlinear'")
    linear = variant == "linear"
    t = np.ascontiguousarray(t, dtype=float)
    arrays = [np.ascontiguousarray(a, dtype=float) for a in (theta, theta_d, theta_dd)]
    K = t.shape[0]
    nd = len(model.drive_names)
    for name, a in zip(("theta", "theta_d", "theta_dd"), arrays):
        if a.shape != (K, nd):
            raise ValueError(f"{name}: shape {a.shape} must be ({K}, {nd}), drives "
                             f"{list(model.drive_names)}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: contains NaN or inf")
    h = float(t[1] - t[0]) if K > 1 else cfg.integrator.step
    if K > 1 and not np.allclose(np.diff(t), h, rtol=1e-9, atol=1e-12):
        raise ValueError("t: the time grid must be uniform (Newmark with a constant step)")
    nf = len(model.flex_index)
    if phi0 is None:
        phi0 = static_equilibrium(model, arrays[0][0], linear=linear)
    phid0 = np.zeros(nf) if phid0 is None else np.asarray(phid0, float)
    phi = np.zeros((K, nf))
    phi_d = np.zeros((K, nf))
    phi_dd = np.zeros((K, nf))
    with_moments = moments
    moments = np.zeros((K, nd))
    iterations = np.zeros(K, dtype=np.int64)
    hht_alpha = cfg.integrator.hht_alpha if cfg.integrator.method == "hht" else 0.0
    bodies, offsets = _point_set(model, only_P)
    # the nonlinear variant's points come with the drive moments, from the same kinematics
    recorded = bool(nf) and with_moments and not linear
    X = np.zeros((K, bodies.size, 3)) if recorded else np.zeros((K, 0, 3))
    if nf:
        settings = newmark.NewmarkSettings(h, hht_alpha, cfg.integrator.tolerance,
                                           cfg.integrator.max_iterations, linear, with_moments)
        run = (model.kernel, model.coordinates, model.gravity, settings, newmark.Drives(*arrays),
               np.asarray(phi0, float), phid0,
               newmark.Response(phi, phi_d, phi_dd, moments, iterations, bodies, offsets, X))
        # a cancellable request (a node's worker): chunks of steps, its check between them
        status, k = (newmark.integrate_in_chunks(*run, cancel.check_cancel) if cancel.hooked()
                     else newmark.integrate(*run))
        if status != newmark.OK:
            what = ("Newton iterations did not converge" if status == newmark.NOT_CONVERGED
                    else "the state became non-finite or exploded")
            raise SimulationError(
                f"integration failed at t = {t[k]:.4f} s (step {k}): {what}; reduce "
                f"integrator.step (now {h:g} s), use integrator.method: hht, or check the motion"
            )
    elif with_moments:  # rigid arm (n = 0): no state to integrate, only inverse dynamics
        from flexarm_ros.model.dynamics import inverse_dynamics
        q = np.zeros(model.nq)
        qd = np.zeros(model.nq)
        qdd = np.zeros(model.nq)
        for k in range(K):
            if k % 256 == 0:  # a cancellable request stops here
                cancel.check_cancel()
            q[model.drive_index], qd[model.drive_index] = arrays[0][k], arrays[1][k]
            qdd[model.drive_index] = arrays[2][k]
            moments[k] = inverse_dynamics(model, q, qd, qdd)[model.drive_index]
    if only_P:
        if not recorded:
            X = np.empty((K, 1, 3))
            deformed_points(model.kernel, model.coordinates, arrays[0], phi, bodies, offsets,
                            linear, X)
        P, P_rigid, tip = X[:, 0], None, None
    else:
        P, P_rigid, tip = _points(model, arrays[0], phi, linear, X if recorded else None)
    return Simulation(t=t, theta=arrays[0], theta_d=arrays[1], theta_dd=arrays[2], phi=phi,
                      phi_d=phi_d, moments=moments, P=P, P_rigid=P_rigid, tip_deflection=tip,
                      iterations=iterations, variant=variant,
                      wall_time=time.perf_counter() - start, flex_names=model.flex_names,
                      drive_names=model.drive_names, phi_dd=phi_dd)


def _point_set(model: RfeModel, only_P: bool) -> tuple[np.ndarray, np.ndarray]:
    """The bodies (npt,) and offsets (npt, 3) of the points a simulation records: P, and unless
    ``only_P`` the end of the first flexible link (for the tip deflection)."""
    fls = [] if only_P else model.flexible_links[:1]
    bodies = np.array([model.p_body] + [f.tip_body for f in fls], dtype=np.int64)
    offsets = np.array([model.p_offset] + [f.tip_offset for f in fls], dtype=float).reshape(-1, 3)
    return bodies, offsets


def _points(model: RfeModel, theta: np.ndarray, phi: np.ndarray, linear: bool,
            X: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """P, the rigid arm's P and the deflection of the first flexible link's end (in its
    undeformed frame) along a simulated trajectory; ``X`` (K, 2 or 1, 3): those deformed
    points as the integrator recorded them (:func:`_point_set`), None: computed here."""
    K = theta.shape[0]
    fls = model.flexible_links[:1]
    bodies, offsets = _point_set(model, False)
    refs = [model.frames[f.frame] for f in fls]
    given = X is not None
    X = X if given else np.empty((K, len(bodies), 3))
    X_rigid = np.empty((K, len(bodies), 3))
    R_rigid = np.empty((K, len(refs), 3, 3))
    trajectory_points(model.kernel, model.coordinates, theta, phi, bodies, offsets,
                      np.array([max(f.body, 0) for f in refs], dtype=np.int64), linear, X, X_rigid,
                      R_rigid, given)
    P, P_rigid = X[:, 0].copy(), X_rigid[:, 0].copy()
    if not refs:
        return P, P_rigid, np.zeros((K, 3))
    # the end of the link minus its rigid position, in the link's undeformed frame
    f = refs[0]
    tip = np.empty((K, 3))
    tip_deflection(R_rigid, np.ascontiguousarray(f.rotation, dtype=float), f.body < 0, X,
                   X_rigid, tip)
    return P, P_rigid, tip


def model_for(model: RfeModel, motion: Motion) -> RfeModel:
    """The model that executes ``motion``: ``model``, or its variant with the motion's own
    payload if it carries one (:meth:`RfeModel.with_payload`; a payload is changeable per
    motion; the simulator and the planner must agree on it)."""
    return model.with_payload(motion.payload)


def simulate(model: RfeModel, motion: Motion, *, t_end: float | None = None,
             step: float | None = None, variant: str | None = None) -> Simulation:
    """Simulate ``motion`` for ``t_end`` (default ``motion.simulated_time``) seconds; a motion
    that carries its own payload runs on the model's variant with it (:func:`model_for`)."""
    model = model_for(model, motion)
    t = time_grid(t_end or motion.simulated_time, step or model.config.integrator.step)
    theta, theta_d, theta_dd = drive_arrays(motion, t, model.drive_names)
    return simulate_drives(model, t, theta, theta_d, theta_dd, variant=variant)
