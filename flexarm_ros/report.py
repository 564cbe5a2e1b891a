"""``flexarm report BAG``: figures and a text summary of a recorded simulator run.

Reads a simulator bag (:mod:`flexarm_ros.recorder.reader`), and plots

* ``drive_angles.png``: commanded drive angles (the executed trajectories, placed at the start
  stamps the simulator reported) against the simulated ones (``/joint_states``);
* ``P_path.png``: P (``~/end_effector_pose``) against the rigid arm (``~/reference_pose``),
  projected on X0-Y0, and the radial error r_P - r_P^0 over time;
* ``deflection.png``: the deflection of the end of link 3 (``~/tip_deflection``).

The data drawn are returned too (:class:`Report`), so that tests can compare them with the bag.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexarm_ros.config import DRIVES
from flexarm_ros.recorder.bag import BagError
from flexarm_ros.recorder.reader import bag_topics, decode, read_bag


@dataclass
class Report:
    """What was plotted (figure -> curve label -> (x, y)) and the text summary."""

    curves: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = field(default_factory=dict)
    text: str = ""
    files: list[Path] = field(default_factory=list)


def _stamp(header) -> float:
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


def _find(topics: dict[str, str], suffix: str, msg_type: str) -> str:
    hits = [t for t, ty in topics.items() if t.endswith(suffix) and ty == msg_type]
    if not hits:
        raise BagError(f"bag has no {msg_type} topic ending in {suffix!r} (topics: "
                       f"{sorted(topics)}); is it a simulator bag?")
    return hits[0]


def load_run(bag: str | Path) -> dict:
    """The simulator run in a bag as arrays (SI units, times in s of the messages' stamps)."""
    topics = bag_topics(bag)
    js = _find(topics, "/joint_states", "sensor_msgs/msg/JointState")
    pose = _find(topics, "/end_effector_pose", "geometry_msgs/msg/PoseStamped")
    ref = _find(topics, "/reference_pose", "geometry_msgs/msg/PoseStamped")
    tip = _find(topics, "/tip_deflection", "geometry_msgs/msg/Vector3Stamped")
    summary_topics = [t for t in topics if t.endswith("/tracking_summary")]
    traj_topics = [t for t, ty in topics.items() if ty == "trajectory_msgs/msg/JointTrajectory"
                   and not t.endswith("nominal_trajectory")]
    run: dict = {"joint_t": [], "joint_pos": [], "P_t": [], "P": [], "R_t": [], "R": [],
                 "tip_t": [], "tip": [], "summaries": [], "trajectories": []}
    seen: set[bytes] = set()
    for m in read_bag(bag, [js, pose, ref, tip, *summary_topics, *traj_topics]):
        msg = decode(m)
        if m.topic == js:
            index = {n: i for i, n in enumerate(msg.name)}
            run["joint_t"].append(_stamp(msg.header))
            run["joint_pos"].append([msg.position[index[d]] for d in DRIVES])
        elif m.topic in (pose, ref):
            key = "P" if m.topic == pose else "R"
            run[key + "_t"].append(_stamp(msg.header))
            p = msg.pose.position
            run[key].append([p.x, p.y, p.z])
        elif m.topic == tip:
            run["tip_t"].append(_stamp(msg.header))
            run["tip"].append([msg.vector.x, msg.vector.y, msg.vector.z])
        elif m.topic in summary_topics:
            run["summaries"].append(json.loads(msg.data))
        elif m.data not in seen:  # a trajectory (each sample once, even if received twice)
            seen.add(m.data)
            run["trajectories"].append(msg)
    if not run["joint_t"]:
        raise BagError(f"bag {str(bag)!r} has no JointState messages on {js}")
    for key in ("joint_t", "joint_pos", "P_t", "P", "R_t", "R", "tip_t", "tip"):
        run[key] = np.asarray(run[key], dtype=float)
    return run


def _commanded(run: dict) -> list[tuple[np.ndarray, np.ndarray]]:
    """Executed trajectories on the bag's time axis: the k-th valid trajectory message is the
    simulator's trajectory k, placed at the start stamp its summary reports."""
    from flexarm_ros.nodes.convert import msg_to_trajectory

    valid = []
    for msg in run["trajectories"]:
        try:
            valid.append(msg_to_trajectory(msg))
        except ValueError:
            continue  # rejected by the simulator as well
    out = []
    for s in run["summaries"]:
        k = int(s["trajectory"]) - 1
        if 0 <= k < len(valid):
            out.append((s["start_stamp_s"] + valid[k].t, valid[k].positions))
    return out


def write_report(bag: str | Path, out_dir: str | Path) -> Report:
    """Write the three figures and ``summary.txt`` for ``bag`` into ``out_dir``."""
    from flexarm_ros.plots import plt

    run = load_run(bag)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report = Report()

    def save(fig, name: str) -> None:
        report.curves[name] = {
            line.get_label(): (np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float))
            for ax in fig.axes for line in ax.get_lines()}
        for ax in fig.axes:
            ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        report.files.append(out / name)

    t0 = run["joint_t"][0]
    fig, axes = plt.subplots(2, 3, figsize=(14, 6.5), sharex=True)
    commanded = _commanded(run)
    for j, (ax, d) in enumerate(zip(axes.ravel(), DRIVES)):
        ax.plot(run["joint_t"] - t0, np.degrees(run["joint_pos"][:, j]), "C0", label=f"{d} simulated")
        for k, (tc, pc) in enumerate(commanded):
            ax.plot(tc - t0, np.degrees(pc[:, j]), "k--", lw=1, label=f"{d} commanded {k + 1}")
        ax.set(title=d, ylabel="deg")
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    save(fig, "drive_angles.png")

    fig, ax = plt.subplots(1, 2, figsize=(12, 4.8))
    ax[0].plot(run["R"][:, 0], run["R"][:, 1], "k--", label="rigid arm")
    ax[0].plot(run["P"][:, 0], run["P"][:, 1], "C0", label="P")
    ax[0].set(xlabel="X0 [m]", ylabel="Y0 [m]", title="P projected on X0-Y0")
    ax[0].axis("equal")
    ax[0].legend()
    radial = np.hypot(run["P"][:, 0], run["P"][:, 1]) - np.hypot(run["R"][:, 0], run["R"][:, 1])
    ax[1].plot(run["P_t"] - t0, 1e3 * radial, label="r_P - r_P0 [mm]")
    ax[1].set(xlabel="t [s]", ylabel="mm", title="radial error of P (eq. 7)")
    save(fig, "P_path.png")

    fig, ax = plt.subplots(figsize=(8, 4))
    for k, lab in enumerate(("x (along link)", "y (horizontal)", "z (normal, up)")):
        ax.plot(run["tip_t"] - t0, 1e3 * run["tip"][:, k], label=lab)
    ax.set(xlabel="t [s]", ylabel="mm", title="deflection of the end of the flexible link")
    ax.legend()
    save(fig, "deflection.png")

    err3 = np.linalg.norm(run["P"] - run["R"], axis=1) if len(run["R"]) == len(run["P"]) else None
    lines = [f"bag: {bag}",
             f"{len(run['joint_t'])} joint states over {run['joint_t'][-1] - t0:.2f} s, "
             f"{len(commanded)} executed trajectories",
             f"max |r_P - r_P0| = {1e3 * np.abs(radial).max():.2f} mm, RMS "
             f"{1e3 * np.sqrt(np.mean(radial**2)):.2f} mm"
             + ("" if err3 is None else f", max 3D error of P {1e3 * err3.max():.2f} mm"),
             f"max tip deflection {1e3 * np.linalg.norm(run['tip'], axis=1).max():.2f} mm"]
    for s in run["summaries"]:
        res = s.get("peak_residual_deflection_m")
        lines.append(f"trajectory {s['trajectory']} ({s['status']}): max radial error "
                     f"{1e3 * s['max_radial_error_m']:.2f} mm, peak residual deflection "
                     + ("-" if res is None else f"{1e3 * res:.3f} mm"))
    report.text = "\n".join(lines)
    (out / "summary.txt").write_text(report.text + "\n")
    report.files.append(out / "summary.txt")
    return report
