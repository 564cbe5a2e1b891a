"""Recorded runs: what ``flexarm learn`` and ``flexarm identify`` read, from a simulator bag or a
run directory, as (trajectory commanded, :class:`~flexarm_ros.execution.plant.Measurement`).

* A **bag** of the simulator node (:mod:`flexarm_ros.recorder.reader`): every trajectory that
  ran to completion (its ``~/tracking_summary`` with status ``completed``), with the
  ``/joint_states`` (drive positions, rates, efforts) and ``~/end_effector_pose`` samples from
  its start stamp to the end of its hold, times relative to that start.
* A **run directory** (``flexarm simulate --plant FILE --trajectory CSV --record DIR``):
  ``trajectory.csv`` (:meth:`JointTrajectory.to_csv`'s columns) and ``measurement.csv``
  (:func:`write_measurement`'s).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from flexarm_ros.errors import ConfigError
from flexarm_ros.execution.plant import Measurement
from flexarm_ros.identify import RecordedRun
from flexarm_ros.trajectory import JointTrajectory


def _table(path: Path) -> tuple[list[str], np.ndarray]:
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
        return rows[0], np.array(rows[1:], dtype=float)
    except (OSError, IndexError, ValueError) as exc:
        raise ConfigError(f"{path}: not a readable CSV table of numbers ({exc})") from exc


def write_measurement(m: Measurement, path: str | Path) -> None:
    """t, drive positions, rates and efforts, P (SI units), one row per sample."""
    header = (["t_s"] + [f"{d}_pos_rad" for d in m.drive_names] + [f"{d}_vel_rad_s" for d in
              m.drive_names] + [f"{d}_effort_Nm" for d in m.drive_names] + ["P_x_m", "P_y_m", "P_z_m"])
    rows = np.column_stack([m.t, m.theta, m.theta_d, m.efforts, m.P])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(np.round(rows, 12).tolist())


def read_measurement(path: str | Path) -> Measurement:
    header, a = _table(Path(path))
    names = tuple(h[:-len("_pos_rad")] for h in header if h.endswith("_pos_rad"))
    try:
        col = lambda suffix: a[:, [header.index(f"{d}_{suffix}") for d in names]]
        P = a[:, [header.index(f"P_{c}_m") for c in "xyz"]]
        return Measurement(a[:, 0], col("pos_rad"), col("vel_rad_s"), col("effort_Nm"), P, names)
    except (ValueError, IndexError) as exc:
        raise ConfigError(f"{path}: not a measurement CSV (t_s, <joint>_pos_rad, "
                          "<joint>_vel_rad_s, <joint>_effort_Nm, P_x_m, P_y_m, P_z_m)") from exc


def write_run(directory: str | Path, traj: JointTrajectory, m: Measurement,
              info: dict | None = None) -> Path:
    """A run directory: ``trajectory.csv``, ``measurement.csv`` and ``run.json`` (``info``)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    traj.to_csv(d / "trajectory.csv")
    write_measurement(m, d / "measurement.csv")
    (d / "run.json").write_text(json.dumps(info or {}, indent=2))
    return d


def read_runs(source: str | Path, drives: tuple[str, ...]) -> list[RecordedRun]:
    """The runs in a run directory (one) or a simulator bag (every completed trajectory), for
    a robot with the drives ``drives``."""
    p = Path(source)
    if p.is_dir() and (p / "measurement.csv").is_file():
        traj = JointTrajectory.from_csv(p / "trajectory.csv")
        return [RecordedRun(traj.reordered(drives), read_measurement(p / "measurement.csv"))]
    return bag_runs(p, drives)


def _stamp(header) -> float:
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


def bag_runs(bag: str | Path, drives: tuple[str, ...]) -> list[RecordedRun]:
    """Every completed trajectory of a simulator bag with its measurements (module docstring)."""
    from flexarm_ros.execution.validation import msg_to_trajectory
    from flexarm_ros.recorder.reader import bag_topics, decode, read_bag

    topics = bag_topics(bag)
    js = [t for t, ty in topics.items() if ty == "sensor_msgs/msg/JointState"]
    pose = [t for t, ty in topics.items() if t.endswith("/end_effector_pose")]
    summaries = [t for t in topics if t.endswith("/tracking_summary")]
    trajs = [t for t, ty in topics.items() if ty == "trajectory_msgs/msg/JointTrajectory"
             and not t.endswith("nominal_trajectory")]
    if not js or not pose or not summaries:
        raise ConfigError(f"{bag}: not a simulator bag (needs /joint_states, ~/end_effector_pose "
                          "and ~/tracking_summary)")
    joint_t, joint, pose_t, P, done, valid, seen = [], [], [], [], {}, [], set()
    for m in read_bag(bag, [js[0], pose[0], *summaries, *trajs]):
        msg = decode(m)
        if m.topic == js[0]:
            index = {n: i for i, n in enumerate(msg.name)}
            try:
                cols = [index[d] for d in drives]
            except KeyError as exc:
                raise ConfigError(f"{bag}: /joint_states lacks the drive {exc} of the robot") from None
            joint_t.append(_stamp(msg.header))
            joint.append([[msg.position[i] for i in cols], [msg.velocity[i] for i in cols],
                          [msg.effort[i] for i in cols]])
        elif m.topic == pose[0]:
            pose_t.append(_stamp(msg.header))
            p = msg.pose.position
            P.append([p.x, p.y, p.z])
        elif m.topic in summaries:
            s = json.loads(msg.data)
            if s.get("status") == "completed" and "start_stamp_s" in s:
                done[int(s["trajectory"])] = s
        elif m.data not in seen:  # each trajectory sample once, even if received twice
            seen.add(m.data)
            try:
                valid.append(msg_to_trajectory(msg, joint_names=drives))
            except ValueError:
                continue  # rejected by the simulator as well: not numbered
    joint_t, joint = np.asarray(joint_t), np.asarray(joint, dtype=float)
    pose_t, P = np.asarray(pose_t), np.asarray(P, dtype=float)
    runs = []
    for number, s in sorted(done.items()):
        traj = valid[number - 1] if 0 < number <= len(valid) else None
        if (traj is None or len(traj.t) != s.get("points", len(traj.t))
                or abs(traj.duration - s["duration_s"]) > 1e-6):
            raise ConfigError(f"{bag}: trajectory {number} of the summaries is not the "
                              f"{number}th valid trajectory recorded (the simulator rejected "
                              "one this reader accepts, e.g. by its limits); give a run directory "
                              "or a bag of accepted trajectories only")
        start, end = s["start_stamp_s"], s["start_stamp_s"] + s["executed_s"]
        keep = (joint_t >= start - 1e-9) & (joint_t <= end + 1e-9)
        at = lambda a, t=joint_t[keep]: np.column_stack([np.interp(t, pose_t, c) for c in a.T])
        m = Measurement(joint_t[keep] - start, joint[keep, 0], joint[keep, 1], joint[keep, 2],
                        at(P), drives)
        runs.append(RecordedRun(traj, m))
    if not runs:
        raise ConfigError(f"{bag}: no completed trajectory recorded")
    return runs
