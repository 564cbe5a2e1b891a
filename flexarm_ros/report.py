"""``flexarm report BAG``: figures and a text summary of a recorded simulator run.

Reads a simulator bag (:mod:`flexarm_ros.recorder.reader`), and plots

* ``drive_angles.png``: commanded drive angles (the executed trajectories, placed at the start
  stamps the simulator reported) against the simulated ones (``/joint_states``);
* ``P_path.png``: P (``~/end_effector_pose``) against the rigid arm (``~/reference_pose``),
  projected on X0-Y0, and the radial error r_P - r_P^0 over time;
* ``deflection.png``: the deflection of the end of the first flexible link (the paper's link 3,
  ``~/tip_deflection``).

The robot (its drives, for the drive angles and the desired path) is the one the simulator ran:
its recorded ``manipulator_config`` and ``robot_description`` parameters.

The data drawn are returned too (:class:`Report`), so that tests can compare them with the bag.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexarm_ros.execution.metrics import tracking_line
from flexarm_ros.nodes.snapshots import merged_parameters
from flexarm_ros.recorder.errors import BagError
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
    nominal_topics = [t for t, ty in topics.items() if ty == "trajectory_msgs/msg/JointTrajectory"
                      and t.endswith("nominal_trajectory")]
    param_topics = [t for t in topics if t.endswith("/parameters")]
    run: dict = {"joint_t": [], "joint_pos": [], "P_t": [], "P": [], "R_t": [], "R": [],
                 "tip_t": [], "tip": [], "summaries": [], "trajectories": [], "nominal": [],
                 "parameters": {}}
    seen: set[bytes] = set()
    for m in read_bag(bag, [js, pose, ref, tip, *summary_topics, *traj_topics, *nominal_topics,
                            *param_topics]):
        msg = decode(m)
        if m.topic == js:
            names = run.setdefault("joint_names", list(msg.name))
            index = {n: i for i, n in enumerate(msg.name)}
            run["joint_t"].append(_stamp(msg.header))
            run["joint_pos"].append([msg.position[index[d]] for d in names])
        elif m.topic in (pose, ref):
            key = "P" if m.topic == pose else "R"
            run[key + "_t"].append(_stamp(msg.header))
            p = msg.pose.position
            run[key].append([p.x, p.y, p.z])
        elif m.topic == tip:
            run["tip_t"].append(_stamp(msg.header))
            run["tip"].append([msg.vector.x, msg.vector.y, msg.vector.z])
        elif m.topic in summary_topics:
            summary = json.loads(msg.data)
            if "start_stamp_s" in summary:  # not one replaced before it started (nothing ran)
                run["summaries"].append(summary)
        elif m.topic in param_topics:
            run["parameters"] = merged_parameters(run["parameters"], json.loads(msg.data))
        elif m.topic in nominal_topics:
            run["nominal"].append(msg)
        elif m.data not in seen:  # a trajectory (each sample once, even if received twice)
            seen.add(m.data)
            run["trajectories"].append(msg)
    if not run["joint_t"]:
        raise BagError(f"bag {str(bag)!r} has no JointState messages on {js}")
    for key in ("joint_t", "joint_pos", "P_t", "P", "R_t", "R", "tip_t", "tip"):
        run[key] = np.asarray(run[key], dtype=float)
    run["model"] = _run_model(run["parameters"])
    drives = list(run["model"].drive_names)
    missing = [d for d in drives if d not in run["joint_names"]]
    if missing:
        raise BagError(f"bag {str(bag)!r}: {js} lacks the drive(s) {missing} of the recorded robot")
    run["drives"] = drives
    run["joint_pos"] = run["joint_pos"][:, [run["joint_names"].index(d) for d in drives]]
    return run


def _run_model(parameters: dict):
    """The rigid model (n = 0) of the robot a simulator ran, from its recorded parameters."""
    from flexarm_ros.description.spec import load_manipulator
    from flexarm_ros.model import build_model

    cfg = load_manipulator(parameters.get("manipulator_config") or None,
                           urdf=parameters.get("robot_description") or None)
    return build_model(cfg).rigid


def _commanded(run: dict) -> list[tuple[np.ndarray, np.ndarray]]:
    """Executed trajectories on the bag's time axis: the k-th valid trajectory message is the
    simulator's trajectory k, placed at the start stamp its summary reports."""
    from flexarm_ros.execution.validation import msg_to_trajectory

    valid = []
    for msg in run["trajectories"]:
        try:
            valid.append(msg_to_trajectory(msg, joint_names=run["drives"]))
        except ValueError:
            continue  # rejected by the simulator as well
    out = []
    for s in run["summaries"]:
        k = int(s["trajectory"]) - 1
        if 0 <= k < len(valid):
            out.append((s["start_stamp_s"] + valid[k].t, valid[k].positions))
    return out


def _desired_path(run: dict) -> tuple[np.ndarray, np.ndarray] | None:
    """P of the rigid arm along the latest nominal trajectory (the desired path of eqs. 7-8),
    on the pose stamps of the first executed trajectory of the same duration, if there is one."""
    from flexarm_ros.execution.validation import msg_to_trajectory
    from flexarm_ros.model.dynamics import points
    from flexarm_ros.trajectory import sample

    if not run["nominal"] or not run["summaries"]:
        return None
    nominal = msg_to_trajectory(run["nominal"][-1], joint_names=run["drives"])
    s = run["summaries"][0]
    if abs(nominal.duration - s["duration_s"]) > 1e-6:
        return None
    model = run["model"]
    tau = run["P_t"] - s["start_stamp_s"]
    keep = (tau >= 0) & (tau <= s["duration_s"] + s["hold_time_s"])
    pos = sample(nominal, tau[keep])[0]
    q = np.zeros(model.nq)
    path = []
    for theta in pos:
        q[model.drive_index] = theta
        path.append(points(model, q)["P"])
    return run["P_t"][keep], np.array(path)


def write_report(bag: str | Path, out_dir: str | Path) -> Report:
    """Write the three figures and ``summary.txt`` for ``bag`` into ``out_dir``."""
    from flexarm_ros.plots import figure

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
        report.files.append(out / name)

    t0 = run["joint_t"][0]
    rows = max(1, -(-len(run["drives"]) // 3))
    fig = figure((14, 3.25 * rows))
    axes = fig.subplots(rows, 3, sharex=True, squeeze=False)
    commanded = _commanded(run)
    for ax in axes.ravel()[len(run["drives"]):]:
        ax.set_visible(False)
    for j, (ax, d) in enumerate(zip(axes.ravel(), run["drives"])):
        ax.plot(run["joint_t"] - t0, np.degrees(run["joint_pos"][:, j]), "C0", label=f"{d} simulated")
        for k, (tc, pc) in enumerate(commanded):
            ax.plot(tc - t0, np.degrees(pc[:, j]), "k--", lw=1, label=f"{d} commanded {k + 1}")
        ax.set(title=d, ylabel="deg")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    save(fig, "drive_angles.png")

    fig = figure((12, 4.8))
    ax = fig.subplots(1, 2)
    desired = _desired_path(run)
    ax[0].plot(run["R"][:, 0], run["R"][:, 1], "k:", label="rigid arm at the commanded angles")
    if desired is not None:
        ax[0].plot(desired[1][:, 0], desired[1][:, 1], "k--", label="desired path (nominal)")
    ax[0].plot(run["P"][:, 0], run["P"][:, 1], "C0", label="P")
    ax[0].set(xlabel="X0 [m]", ylabel="Y0 [m]", title="P projected on X0-Y0")
    ax[0].axis("equal")
    ax[0].legend(fontsize=8)
    radial = np.hypot(run["P"][:, 0], run["P"][:, 1]) - np.hypot(run["R"][:, 0], run["R"][:, 1])
    ax[1].plot(run["P_t"] - t0, 1e3 * radial, "C0:", label="vs the rigid arm at the commanded angles")
    desired_error = None
    if desired is not None:
        on = np.isin(run["P_t"], desired[0])
        desired_error = np.hypot(run["P"][on, 0], run["P"][on, 1]) - np.hypot(desired[1][:, 0],
                                                                             desired[1][:, 1])
        ax[1].plot(desired[0] - t0, 1e3 * desired_error, "C2", label="vs the desired path")
    ax[1].set(xlabel="t [s]", ylabel="r_P - r_P0 [mm]", title="radial error of P (eq. 7)")
    ax[1].legend(fontsize=8)
    save(fig, "P_path.png")

    fig = figure((8, 4))
    ax = fig.subplots()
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
    if desired_error is not None:
        lines.insert(3, f"vs the desired (nominal) path: max |r_P - r_P0| = "
                        f"{1e3 * np.abs(desired_error).max():.2f} mm, RMS "
                        f"{1e3 * np.sqrt(np.mean(desired_error**2)):.2f} mm")
    for s in run["summaries"]:
        lines.append(f"trajectory {s.get('trajectory')} ({s.get('status')}): {tracking_line(s)}")
    report.text = "\n".join(lines)
    (out / "summary.txt").write_text(report.text + "\n")
    report.files.append(out / "summary.txt")
    return report
