"""The sampled joint trajectory the planner produces and the ROS nodes publish and execute.

One representation for all consumers (CSV, ``trajectory_msgs/JointTrajectory``, the simulator):
times strictly increasing from 0, and for each drive of the robot (``joint_names``: its URDF joint
names, in the model's drive order ``RfeModel.drive_names``) positions (rad; m for a prismatic
drive), velocities, accelerations and feedforward efforts (drive moments M of eq. 5, N m; N).
It starts and ends at rest.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np


class TrajectoryError(ValueError):
    """A trajectory is malformed or violates a limit; the message names the joint and sample."""


@dataclass(frozen=True)
class Limits:
    """Drive velocity and acceleration limits (rad/s, rad/s^2; m/s, m/s^2 for a prismatic
    drive): one value for every drive (a 1-tuple, e.g. :meth:`uniform`) or one per drive in the
    model's drive order. ``inf`` means unlimited."""

    velocity: tuple[float, ...] = (np.inf,)
    acceleration: tuple[float, ...] = (np.inf,)

    @staticmethod
    def uniform(velocity: float = np.inf, acceleration: float = np.inf) -> Limits:
        """The same limits for every drive, whatever the robot."""
        return Limits((velocity,), (acceleration,))

    @property
    def unlimited(self) -> bool:
        """True if no drive has a finite limit."""
        return all(np.isinf(v) for v in self.velocity + self.acceleration)

    def per_drive(self, names: tuple[str, ...] | list[str]) -> tuple[np.ndarray, np.ndarray]:
        """Velocity and acceleration limits as arrays of one value per drive of ``names``
        (a single value applies to all); raises :class:`TrajectoryError` if a per-drive tuple
        has another length."""
        out = []
        for kind, lim in (("velocity", self.velocity), ("acceleration", self.acceleration)):
            a = np.asarray(lim, dtype=float)
            if a.shape not in ((1,), (len(names),)):
                raise TrajectoryError(f"limits.{kind}: {len(a)} values; give one, or one per "
                                      f"drive {list(names)}")
            out.append(np.broadcast_to(a, (len(names),)))
        return out[0], out[1]


@dataclass(frozen=True)
class JointTrajectory:
    """Samples of the drives ``joint_names`` (URDF joint names); arrays of shape (K,) for ``t``
    and (K, len(joint_names)) for the rest, columns in ``joint_names`` order."""

    t: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    efforts: np.ndarray
    joint_names: tuple[str, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "joint_names", tuple(self.joint_names))
        validate(self)

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def sampled(self, rate_hz: float) -> JointTrajectory:
        """Samples on :func:`sample_times` at ``rate_hz``, interpolated with :func:`sample` (what
        joint_trajectory_controller would command at those instants)."""
        t = sample_times(self.duration, rate_hz)
        return JointTrajectory(t, *sample(self, t), joint_names=self.joint_names)

    def reordered(self, names: tuple[str, ...] | list[str]) -> JointTrajectory:
        """The same samples with the columns in the order of ``names``, which must name every
        joint of the trajectory once (e.g. the model's ``drive_names``)."""
        names = tuple(names)
        if names == self.joint_names:
            return self
        if sorted(names) != sorted(self.joint_names):
            raise TrajectoryError(f"joint_names: {list(self.joint_names)} must name each drive "
                                  f"of the robot once: {list(names)}")
        k = [self.joint_names.index(n) for n in names]
        return JointTrajectory(self.t, self.positions[:, k], self.velocities[:, k],
                               self.accelerations[:, k], self.efforts[:, k], names)

    def to_csv(self, path: str | Path) -> None:
        """time, then position, velocity, acceleration and effort of every joint (SI units):
        :meth:`csv_text` written to ``path``."""
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        with open(path, "w", newline="") as fh:
            fh.write(self.csv_text())

    def csv_text(self) -> str:
        """The text of :meth:`to_csv`'s file (made where the trajectory is planned: a batch's
        worker formats it, its driver only writes it)."""
        header = ["t_s"]
        for kind, unit in (("pos", "rad"), ("vel", "rad_s"), ("acc", "rad_s2"), ("effort", "Nm")):
            header += [f"{j}_{kind}_{unit}" for j in self.joint_names]
        rows = np.column_stack([self.t, self.positions, self.velocities, self.accelerations,
                                self.efforts])
        out = io.StringIO(newline="")
        w = csv.writer(out)
        w.writerow(header)
        w.writerows(np.round(rows, 12).tolist())
        return out.getvalue()

    @staticmethod
    def from_csv(path: str | Path) -> JointTrajectory:
        """The trajectory :meth:`to_csv` wrote (``trajectory.csv`` of ``flexarm plan``), checked
        as every trajectory is; a file of another layout raises :class:`TrajectoryError`
        naming what is wrong."""
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
        if not rows or not rows[0] or rows[0][0] != "t_s" or (len(rows[0]) - 1) % 4:
            raise TrajectoryError(f"{path}: not a trajectory CSV of flexarm plan (header t_s, "
                                  "then <joint>_pos/_vel/_acc/_effort columns)")
        nj = (len(rows[0]) - 1) // 4
        names = [h.removesuffix("_pos_rad") for h in rows[0][1:1 + nj]]
        try:
            data = np.array(rows[1:], dtype=float).reshape(-1, 1 + 4 * nj)
        except ValueError as exc:
            raise TrajectoryError(f"{path}: every row needs {1 + 4 * nj} numbers ({exc})") from None
        cols = [data[:, 1 + i * nj:1 + (i + 1) * nj] for i in range(4)]
        return JointTrajectory(data[:, 0], *cols, joint_names=tuple(names))


def sample_times(duration: float, rate_hz: float) -> np.ndarray:
    """The sampling instants of a published trajectory: 0, 1/rate, ... up to ``duration``, plus
    ``duration`` itself when it falls between two (the last point is where the motion ends)."""
    if not rate_hz > 0:
        raise TrajectoryError(f"rate_hz: {rate_hz!r} must be > 0")
    n = int(np.floor(duration * rate_hz + 1e-9))
    t = np.arange(n + 1) / rate_hz
    return np.append(t, duration) if duration - t[-1] > 1e-9 else t


def validate(traj: JointTrajectory, limits: Limits | None = None, *, rest_tol: float = 1e-9) -> None:
    """Raise :class:`TrajectoryError` unless the trajectory is well formed: consistent shapes,
    finite values, strictly increasing times from 0, and (with ``limits``) within the limits."""
    t = np.asarray(traj.t)
    k = t.shape[0]
    nj = len(traj.joint_names)
    if not nj or len(set(traj.joint_names)) != nj:
        raise TrajectoryError(f"joint_names: {list(traj.joint_names)} must be distinct drive names")
    if k < 2:
        raise TrajectoryError(f"t: {k} sample(s); a trajectory needs at least 2")
    for name in ("positions", "velocities", "accelerations", "efforts"):
        a = getattr(traj, name)
        if np.shape(a) != (k, nj):
            raise TrajectoryError(f"{name}: shape {np.shape(a)} must be ({k}, {nj})")
        bad = np.argwhere(~np.isfinite(a))
        if bad.size:
            i, j = bad[0]
            raise TrajectoryError(f"{name}[{i}] of joint {traj.joint_names[j]}: not finite")
    if not np.all(np.isfinite(t)) or t[0] != 0.0 or np.any(np.diff(t) <= 0):
        raise TrajectoryError("t: times must be finite, start at 0 and increase strictly")
    if limits is not None:
        for name, lim in zip(("velocities", "accelerations"), limits.per_drive(traj.joint_names)):
            excess = np.abs(getattr(traj, name)) - lim[None, :]
            if np.any(excess > 1e-9):
                i, j = np.unravel_index(np.argmax(excess), excess.shape)
                raise TrajectoryError(
                    f"{name} of joint {traj.joint_names[j]} at t = {t[i]:.3f} s: "
                    f"{getattr(traj, name)[i, j]:.4g} exceeds the limit {lim[j]:.4g}")


def commanded(traj: JointTrajectory, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drive positions, rates and accelerations a trajectory controller commands at the times
    ``t`` when it executes ``traj`` from t = 0: the interpolation of :func:`sample` (quintic
    Hermite, as joint_trajectory_controller), then at rest at the last point after the end (the
    hold). The one definition of "executing a trajectory" for the planner's scoring and the
    simulator."""
    pos, vel, acc, _ = sample(traj, t)
    after = np.asarray(t) > traj.duration + 1e-12
    vel[after] = 0.0
    acc[after] = 0.0
    return pos, vel, acc


def checked_times(t: np.ndarray, per_segment: int) -> np.ndarray:
    """The sample times ``t`` and ``per_segment`` - 1 evenly spaced instants between each two:
    where a limits check samples the quintic between the points (:func:`sample`)."""
    s = np.arange(per_segment) / per_segment
    return np.r_[(t[:-1, None] + s[None, :] * np.diff(t)[:, None]).ravel(), t[-1]]


def sample(traj: JointTrajectory, t: np.ndarray) -> tuple[np.ndarray, ...]:
    """Positions, velocities, accelerations, efforts at times ``t`` (held constant outside).

    Between samples the positions follow the quintic Hermite polynomial matching position,
    velocity and acceleration at both ends (what joint_trajectory_controller does when all three
    are given), so the returned velocities and accelerations are its exact derivatives; efforts
    are interpolated linearly.
    """
    t = np.clip(np.asarray(t, dtype=float), traj.t[0], traj.t[-1])
    i = np.clip(np.searchsorted(traj.t, t, side="right") - 1, 0, len(traj.t) - 2)
    h = (traj.t[i + 1] - traj.t[i])[:, None]
    s = ((t - traj.t[i]) / (traj.t[i + 1] - traj.t[i]))[:, None]
    p0, p1 = traj.positions[i], traj.positions[i + 1]
    v0, v1 = h * traj.velocities[i], h * traj.velocities[i + 1]
    a0, a1 = h**2 * traj.accelerations[i], h**2 * traj.accelerations[i + 1]
    dp = p1 - p0
    c = [p0, v0, 0.5 * a0,
         10 * dp - 6 * v0 - 4 * v1 - 1.5 * a0 + 0.5 * a1,
         -15 * dp + 8 * v0 + 7 * v1 + 1.5 * a0 - a1,
         6 * dp - 3 * v0 - 3 * v1 - 0.5 * a0 + 0.5 * a1]
    pos = c[0] + s * (c[1] + s * (c[2] + s * (c[3] + s * (c[4] + s * c[5]))))
    vel = (c[1] + s * (2 * c[2] + s * (3 * c[3] + s * (4 * c[4] + s * 5 * c[5])))) / h
    acc = (2 * c[2] + s * (6 * c[3] + s * (12 * c[4] + s * 20 * c[5]))) / h**2
    eff = (1 - s) * traj.efforts[i] + s * traj.efforts[i + 1]
    return pos, vel, acc, eff
