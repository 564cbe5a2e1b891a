"""Replay of a recorded plan, the report of a recorded run, and bad bags.

* a planner run is recorded; replaying its bag drives a fresh simulator, whose result equals the
  one the first simulator recorded (same trajectory, same start: same P path);
* ``flexarm report`` on the simulator's bag writes figures whose plotted data equal the bag's
  messages as an independent reader (rosbags) decodes them;
* missing, truncated and foreign bags give one clear error line.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from std_msgs.msg import String

from flexarm_ros.nodes.planner_node import PlannerNode
from flexarm_ros.nodes.recording import LATCHED
from flexarm_ros.nodes.replay_node import ReplayNode
from flexarm_ros.nodes.simulator_node import SimulatorNode
from flexarm_ros.recorder.errors import BagError
from flexarm_ros.recorder.reader import read_bag as read_raw

pytest.register_assert_rewrite("ros_helpers")
from ros_helpers import Inbox, executor_for, only_bag, overrides, read_bag, spin_until

pytest_plugins = ["ros_helpers"]

N = 2
FAST = {"n": N, "real_time_factor": 0.0, "hold_time": 0.5}


def _run(context, nodes, until, what, timeout=60):
    executor = executor_for(context, *nodes)
    try:
        spin_until(executor, until, timeout, what)
    finally:
        for node in nodes:
            executor.remove_node(node)
            node.destroy_node()  # closes the bags


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A planner bag and a simulator bag of one run (planner -> simulator)."""
    import rclpy
    from rclpy.context import Context

    root = tmp_path_factory.mktemp("run")
    context = Context()
    rclpy.init(context=context)
    try:
        planner = PlannerNode(context=context, parameter_overrides=overrides(
            n=N, preset="paper", max_evaluations=20, bag_dir=str(root / "first")))
        simulator = SimulatorNode(context=context, parameter_overrides=overrides(
            **FAST, bag_dir=str(root / "first")))
        probe = rclpy.create_node("probe", context=context)
        done = Inbox(probe, String, "/simulator/tracking_summary", LATCHED)
        _run(context, [planner, simulator, probe], lambda: len(done) >= 1, "the first run")
    finally:
        context.try_shutdown()
    return only_bag(root / "first", "planner"), only_bag(root / "first", "simulator"), root


def test_replayed_plan_reproduces_the_recorded_run(recorded, ros_context):
    from flexarm_ros.report import load_run

    planner_bag, simulator_bag, root = recorded
    import rclpy

    replay = ReplayNode(context=ros_context, parameter_overrides=overrides(
        bag=str(planner_bag), rate=5.0, exit_when_done=False))
    simulator = SimulatorNode(context=ros_context, parameter_overrides=overrides(
        **FAST, bag_dir=str(root / "second")))
    probe = rclpy.create_node("probe2", context=ros_context)
    done = Inbox(probe, String, "/simulator/tracking_summary", LATCHED)
    _run(ros_context, [replay, simulator, probe], lambda: len(done) >= 1, "the replayed run")
    first, second = load_run(simulator_bag), load_run(only_bag(root / "second", "simulator"))

    def path(run):
        start = run["summaries"][0]["start_stamp_s"]
        keep = run["P_t"] >= start - 1e-9
        return run["P_t"][keep] - start, run["P"][keep]

    (t1, p1), (t2, p2) = path(first), path(second)
    k = min(len(t1), len(t2))
    assert k > 100 and np.allclose(t1[:k], t2[:k], atol=1e-9)
    assert np.abs(p1[:k] - p2[:k]).max() < 1e-9  # the same trajectory from the same start


def test_report_plots_the_bag_data(recorded, tmp_path):
    from flexarm_ros.report import write_report

    _, simulator_bag, _ = recorded
    report = write_report(simulator_bag, tmp_path / "report")
    for f in report.files:
        assert f.stat().st_size > (1000 if f.suffix == ".png" else 50)
    bag = read_bag(simulator_bag)  # rosbags (strict) + mcap_ros2
    poses = bag["/simulator/end_effector_pose"]
    refs = bag["/simulator/reference_pose"]
    tips = bag["/simulator/tip_deflection"]
    states = bag["/joint_states"]
    x = np.array([m.pose.position.x for m in poses])
    y = np.array([m.pose.position.y for m in poses])
    curve = report.curves["P_path.png"]
    assert np.array_equal(curve["P"][0], x) and np.array_equal(curve["P"][1], y)
    assert np.array_equal(curve["rigid arm at the commanded angles"][0], [m.pose.position.x for m in refs])
    assert np.allclose(report.curves["deflection.png"]["z (normal, up)"][1],
                       [1e3 * m.vector.z for m in tips])
    theta2 = [m.position[list(m.name).index("theta2")] for m in states]
    assert np.allclose(report.curves["drive_angles.png"]["theta2 simulated"][1], np.degrees(theta2))
    # the commanded trajectory is drawn where it was executed and matches the simulated angles
    tc, pc = report.curves["drive_angles.png"]["theta1 commanded 1"]
    ts, ps = report.curves["drive_angles.png"]["theta1 simulated"]
    inside = (ts >= tc[0]) & (ts <= tc[-1])
    assert inside.sum() > 10
    assert np.abs(np.interp(ts[inside], tc, pc) - ps[inside]).max() < 0.05  # deg
    assert "max |r_P - r_P0|" in report.text


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "flexarm_ros.cli", *args], capture_output=True,
                          text=True, timeout=120)


def test_bad_bags_fail_with_one_clear_line(recorded, tmp_path):
    planner_bag, simulator_bag, _ = recorded
    missing = _cli("report", str(tmp_path / "nope"))
    assert missing.returncode == 2 and "does not exist" in missing.stderr
    foreign = _cli("report", str(planner_bag), "--out", str(tmp_path / "r"))
    # a planner bag (it records the /joint_states it follows, but no pose of P): one line
    assert foreign.returncode == 2 and len(foreign.stderr.strip().splitlines()) == 1
    assert "is it a simulator bag?" in foreign.stderr
    cut = tmp_path / "cut"
    cut.mkdir()
    data = next(simulator_bag.glob("*.mcap")).read_bytes()
    (cut / "cut.mcap").write_bytes(data[: len(data) // 2])
    truncated = _cli("report", str(cut))
    assert truncated.returncode == 2 and "recover_bag" in truncated.stderr
    for run in (missing, foreign, truncated):
        assert len(run.stderr.strip().splitlines()) == 1, run.stderr
    for k in range(1, 40):  # wherever the recording was cut, a BagError and nothing else
        (cut / "cut.mcap").write_bytes(data[: len(data) * k // 40])
        with pytest.raises(BagError):
            list(read_raw(cut))


def test_simulator_bag_carries_the_urdf_and_tf_for_a_3d_view(recorded):
    """Foxglove draws a URDF from TF: the bag has /robot_description, /tf (each moving link from
    its URDF parent, as robot_state_publisher) and /tf_static (fixed joints), decoded strictly by
    rosbags and by mcap_ros2; composing the transforms to P gives the published P."""
    urdf = pytest.importorskip("urdf_parser_py.urdf")
    _, simulator_bag, _ = recorded
    bag = read_bag(simulator_bag)
    robot = urdf.URDF.from_xml_string(bag["/robot_description"][0].data)
    states = bag["/joint_states"]
    movable = [j for j in robot.joints if j.type in ("revolute", "continuous", "prismatic")]
    assert sorted(j.name for j in movable) == sorted(states[0].name)
    parent_of = {j.child: j.parent for j in robot.joints}
    (static,) = bag["/tf_static"]
    fixed = {t.child_frame_id: t for t in static.transforms}
    assert set(fixed) == {j.child for j in robot.joints if j.type == "fixed"}
    tf = bag["/tf"]
    assert len(tf) == len(bag["/simulator/end_effector_pose"])

    def matrix(t) -> np.ndarray:
        x, y, z, w = t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w
        T = np.eye(4)
        T[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
        T[:3, 3] = t.translation.x, t.translation.y, t.translation.z
        return T

    for msg, pose in zip(tf[::25], bag["/simulator/end_effector_pose"][::25]):
        frames = {t.child_frame_id: t for t in msg.transforms}
        assert set(frames) == {j.child for j in movable}
        assert all(t.header.frame_id == parent_of[c] for c, t in {**frames, **fixed}.items())
        T, link = np.eye(4), "P"
        while link in parent_of:  # P <- link4 <- ... <- base
            T = matrix((frames.get(link) or fixed[link]).transform) @ T
            link = parent_of[link]
        assert link == "base"
        assert (msg.transforms[0].header.stamp.sec, msg.transforms[0].header.stamp.nanosec) == (
            pose.header.stamp.sec, pose.header.stamp.nanosec)
        assert np.allclose(T[:3, 3], [pose.pose.position.x, pose.pose.position.y,
                                      pose.pose.position.z], atol=1e-9)
        r = frames["link4"].transform.rotation
        assert np.isclose(r.x**2 + r.y**2 + r.z**2 + r.w**2, 1.0)
