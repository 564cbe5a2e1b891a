"""The limits check (:func:`~flexarm_ros.execution.validation.check_limits`) at the entry points
that hold a model: a motion before it is simulated or planned, a simulation's drive moments, a
planned trajectory. Each raises ConfigError (one line: what, joint, time, value, bound, unit)."""

from __future__ import annotations

import numpy as np

from flexarm_ros.execution.validation import plan_limits, within_limits
from flexarm_ros.model.drives import drive_arrays
from flexarm_ros.trajectory import JointTrajectory, Limits


def within_joint_limits(model, traj: JointTrajectory, what: str,
                        configured: Limits | None = None) -> None:
    """Refuse a trajectory that leaves the robot's drive limits (``model.limits``: the URDF's
    position, velocity and effort limits) and the ``configured`` velocity/acceleration limits
    of a plan."""
    within_limits(traj, plan_limits(model.limits, configured), what)


def nominal_samples(model, motion, rate: float = 100.0) -> JointTrajectory:
    """The motion's drives sampled at ``rate`` over its duration, as a trajectory."""
    t = np.linspace(0.0, motion.duration, max(2, int(round(motion.duration * rate)) + 1))
    pos, vel, acc = drive_arrays(motion, t, model.drive_names)
    return JointTrajectory(t, pos, vel, acc, np.zeros_like(pos), model.drive_names)


def simulated_drives(sim) -> JointTrajectory:
    """The drives of a simulation as a trajectory, its drive moments M (eq. 5) as the efforts."""
    return JointTrajectory(sim.t, sim.theta, sim.theta_d, sim.theta_dd, sim.moments,
                           sim.drive_names)
