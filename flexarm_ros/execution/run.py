"""One trajectory executed on the RFE model: interpolation, simulation, the state at any instant,
and the tracking metrics. No ROS.

What ``joint_trajectory_controller``'s ``Trajectory`` (trajectory.cpp) and its ``update`` do for a
real arm, done ahead of time for the model: the drives follow the trajectory (``sample()``:
quintic Hermite between the points, as the controller interpolates), then stay at its last point
for the hold; eq. (5) is integrated over the whole run at once (:func:`simulate_run`), and
:class:`Execution` tabulates the result so that the state at any instant is a linear
interpolation between integrator steps (:meth:`Execution.state`). :meth:`Execution.summary` gives
the tracking figures of eqs. (7)-(8) of the paper: the radial and 3D error of P against the rigid
arm (at the commanded angles, and along a reference path such as the nominal trajectory), the
residual deflection during the hold and the peak drive moments.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from flexarm_ros.execution.metrics import RESIDUAL_KEYS, path_metrics, residual_metrics, trapezoid
from flexarm_ros.model import Simulation, simulate_drives
from flexarm_ros.model.simulate import time_grid
from flexarm_ros.trajectory import JointTrajectory, commanded


@dataclass(frozen=True)
class ArmState:
    """The arm's state at one instant (SI units, drives in the model's ``drive_names`` order):
    drive angles, rates, accelerations and moments, flexible coordinates and rates, P, P of the
    rigid arm, and the tip deflection of the first flexible link (the paper's link 3)."""

    theta: np.ndarray
    theta_d: np.ndarray
    theta_dd: np.ndarray
    moments: np.ndarray
    phi: np.ndarray
    phi_d: np.ndarray
    P: np.ndarray
    P_rigid: np.ndarray
    tip: np.ndarray


def simulate_run(model: Any, traj: JointTrajectory, hold_time: float,
                 start: ArmState | None = None) -> Simulation:
    """Integrate eq. (5) over the trajectory plus ``hold_time`` s at its last point. The flexible
    coordinates start from ``start`` (the state the arm is in), or from the static equilibrium
    at the first point when ``start`` is None (the arm has not moved yet)."""
    t = time_grid(traj.duration + hold_time, model.config.integrator.step)
    pos, vel, acc = commanded(traj.reordered(model.drive_names), t)
    if start is None:
        return simulate_drives(model, t, pos, vel, acc)
    return simulate_drives(model, t, pos, vel, acc, phi0=start.phi, phid0=start.phi_d)


def reference_path(model: Any, reference: JointTrajectory, t: np.ndarray) -> np.ndarray:
    """P of the rigid arm at the ``reference`` angles on the grid ``t`` (held after its end):
    the desired path r_P^0 of eqs. (7)-(8) when the reference is the nominal trajectory."""
    pos, vel, acc = commanded(reference.reordered(model.drive_names), t)
    return simulate_drives(model, t, pos, vel, acc, moments=False).P_rigid


def resting_state(model: Any, theta: np.ndarray) -> ArmState:
    """The arm at rest at ``theta`` in static equilibrium (a two-step simulation)."""
    h = model.config.integrator.step
    still = np.tile(theta, (2, 1))
    zero = np.zeros_like(still)
    sim = simulate_drives(model, np.array([0.0, h]), still, zero, zero)
    still_traj = JointTrajectory(sim.t, still, zero, zero, zero, tuple(model.drive_names))
    return Execution(0, still_traj, sim).state(0.0)


def simulated_steps(model: Any, duration: float, hold_time: float) -> int:
    """Integrator steps of a run of ``duration`` + ``hold_time`` s (what a run costs)."""
    return int(round((duration + hold_time) / model.config.integrator.step)) + 1


class Execution:
    """One accepted trajectory and its simulation (trajectory + hold), tabulated."""

    FIELDS = ("theta", "theta_d", "theta_dd", "moments", "phi", "phi_d", "P", "P_rigid",
              "tip_deflection")

    def __init__(self, number: int, traj: JointTrajectory, sim: Simulation,
                 path: np.ndarray | None = None,
                 rest: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Tabulate ``sim`` for fast interpolation; ``path``: the nominal P path on ``sim.t``
        (or None); ``rest``: where the arm settles at the final angles
        (:func:`~flexarm_ros.execution.metrics.rest_state`; None: no residual metrics)."""
        self.number, self.traj, self.sim, self.path, self.rest = number, traj, sim, path, rest
        self.duration = traj.duration
        self.end = float(sim.t[-1])
        self.h = float(sim.t[1] - sim.t[0])
        blocks = [np.asarray(getattr(sim, f), dtype=float).reshape(len(sim.t), -1)
                  for f in self.FIELDS]
        self._table = np.hstack(blocks)
        edges = np.cumsum([0] + [b.shape[1] for b in blocks])
        self._slices = [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]

    def state(self, tau: float) -> ArmState:
        """The state at ``tau`` s after the start (clamped to the run), linear between
        integrator steps."""
        x = min(max(tau, 0.0), self.end) / self.h
        i = min(int(x), len(self._table) - 2)
        w = x - i
        row = (1.0 - w) * self._table[i] + w * self._table[i + 1]
        return ArmState(*(row[s] for s in self._slices))

    def summary(self, status: str, executed: float) -> dict[str, Any]:
        """The tracking figures of what was executed (``executed`` s from the start), in the
        vocabulary of :mod:`flexarm_ros.execution.metrics`: the path metrics over the
        trajectory's duration against the rigid arm at the commanded angles
        (``vs_rigid_arm``) and against the nominal path (``vs_nominal_path``, None without
        one), the residual metrics over the hold about where the arm settles (None before the
        hold), the peak tip deflection and drive moments."""
        sim = self.sim
        t = sim.t
        motion = t <= min(self.duration, executed) + 1e-12
        hold = (t > self.duration + 1e-12) & (t <= executed + 1e-12)
        weights = trapezoid(t[motion]) / max(self.duration, 1e-300)

        def against(reference: np.ndarray | None) -> dict[str, float] | None:
            if reference is None or motion.sum() < 2:
                return None
            return path_metrics(sim.P[motion], reference[motion], weights)
        residual = (residual_metrics(sim.P[hold], sim.tip_deflection[hold], self.rest)
                    if hold.any() and self.rest is not None else dict.fromkeys(RESIDUAL_KEYS))
        done = t <= executed + 1e-12
        return {
            "trajectory": self.number,
            "status": status,
            "duration_s": self.duration,
            "executed_s": min(executed, self.end),
            "hold_time_s": self.end - self.duration,
            "points": len(self.traj.t),
            "vs_rigid_arm": against(sim.P_rigid),
            "vs_nominal_path": against(self.path),
            **residual,
            "max_tip_deflection_m": float(np.linalg.norm(sim.tip_deflection[done], axis=1).max()),
            "max_abs_moment_Nm": dict(zip(sim.drive_names,
                                          np.abs(sim.moments[done]).max(axis=0).tolist())),
            "simulation_wall_time_s": sim.wall_time,
        }
