"""Malformed samples from a hostile peer (issue 8 item 1) and foreign /rosout lines (item 7).

Raw CDR bytes are published with rclpy's raw publishing (``Publisher.publish(bytes)``) on every
topic the planner and the simulator subscribe, and on ``/rosout``: truncated, garbage, a
sequence count of 4e9, invalid UTF-8, empty. The nodes must stay alive (an exception in a
callback would propagate out of ``spin_once`` and fail the test), reject each sample on
``~/rejections``, execute the next valid trajectory, and write bags that rosbags (strict) and
mcap_ros2 read; a latched malformed trajectory must not hurt a simulator started later.
"""

from __future__ import annotations

import base64
import json
import math
import struct
from pathlib import Path

import pytest
import rclpy
from builtin_interfaces.msg import Duration, Time
from rcl_interfaces.msg import Log
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from flexarm_ros.description.motion import DRIVES
from flexarm_ros.nodes.planner_node import PlannerNode
from flexarm_ros.nodes.recording import LATCHED, ROSOUT_QOS
from flexarm_ros.nodes.simulator_node import SimulatorNode

pytest.register_assert_rewrite("ros_helpers")
from ros_helpers import Inbox, executor_for, only_bag, overrides, read_bag, spin_for, spin_until

pytest_plugins = ["ros_helpers"]

HEADER = b"\x00\x01\x00\x00"
HUGE = 4_000_000_000
INITIAL = [0.0, math.radians(45.0), 0.0, 0.0, math.radians(135.0), 0.0]


def _move(theta1_deg: float) -> JointTrajectory:
    target = list(INITIAL)
    target[0] = math.radians(theta1_deg)
    return JointTrajectory(joint_names=list(DRIVES), points=[JointTrajectoryPoint(
        positions=target, time_from_start=Duration(sec=0, nanosec=500_000_000))])


def _stamp_and_string(length: int) -> bytes:
    """A header stamp, then a string length field of ``length`` (no string bytes follow)."""
    return HEADER + struct.pack("<iII", 0, 0, length)


def malformed_samples(msg_type: type) -> dict[str, bytes]:
    """Bad samples for ``msg_type``: truncated, garbage, a count of 4e9, invalid UTF-8, empty."""
    if msg_type is JointTrajectory:
        good = serialize_message(_move(10.0))
        huge = HEADER + struct.pack("<iII", 0, 0, 1) + b"\x00\x00\x00\x00" + struct.pack("<I", HUGE)
        bad_text = HEADER + struct.pack("<iII", 0, 0, 3) + b"\xff\xfe\x00\x00" + struct.pack("<I", 0)
    elif msg_type is String:
        good = serialize_message(String(data="duration: 1"))
        huge = HEADER + struct.pack("<I", HUGE)
        bad_text = HEADER + struct.pack("<I", 3) + b"\xff\xfe\x00"
    else:  # Log
        good = serialize_message(Log(name="simulator", msg="x"))
        huge = HEADER + struct.pack("<iIB", 0, 0, 20) + b"\x00\x00\x00" + struct.pack("<I", HUGE)
        bad_text = _stamp_and_string(3) + b"\xff\xfe\x00"
    return {
        "truncated": good[:11],
        "garbage": HEADER + bytes((7 * i + 3) % 256 for i in range(200)),
        "huge count": huge,
        "invalid utf-8": bad_text,
        "empty": b"",
        "rosout-11": HEADER + b"\xff" * 7,
    }


def _json(inbox: Inbox) -> list[dict]:
    return [json.loads(m.data) for m in inbox.messages]


def test_malformed_samples_on_every_subscribed_topic(ros_context, tmp_path: Path) -> None:
    bags = tmp_path / "bags"
    planner = PlannerNode(context=ros_context, parameter_overrides=overrides(
        n=2, plan_on_start=False, bag_dir=str(bags)))
    simulator = SimulatorNode(context=ros_context, parameter_overrides=overrides(
        n=2, real_time_factor=0.0, hold_time=0.2, bag_dir=str(bags)))
    attacker = rclpy.create_node("attacker", context=ros_context)
    executor = executor_for(ros_context, planner, simulator, attacker)
    sim_rejections = Inbox(attacker, String, "/simulator/rejections")
    plan_rejections = Inbox(attacker, String, "/planner/rejections")
    tracking = Inbox(attacker, String, "/simulator/tracking_summary", LATCHED)
    targets = [  # (topic, type, qos): what the nodes subscribe, and /rosout
        ("/flexarm/trajectory", JointTrajectory, LATCHED),
        ("/flexarm/trajectory", JointTrajectory, QoSProfile(depth=10)),
        ("/flexarm/nominal_trajectory", JointTrajectory, LATCHED),
        ("/planner/goal", String, QoSProfile(depth=10)),
        ("/rosout", Log, ROSOUT_QOS),
    ]
    publishers = [(attacker.create_publisher(t, topic, qos), topic, t) for topic, t, qos in targets]
    try:
        spin_until(executor, lambda: all(p.get_subscription_count() >= 1
                                         for p, topic, _ in publishers if topic != "/rosout"),
                   10, "the nodes' subscriptions")
        sent: dict[str, int] = {}
        receivers = {"/flexarm/trajectory": simulator.recorder,
                     "/flexarm/nominal_trajectory": simulator.recorder,
                     "/planner/goal": planner.recorder}
        for pub, topic, msg_type in publishers:
            for name, data in malformed_samples(msg_type).items():
                receiver = receivers.get(topic)
                before = receiver.malformed_counts.get(topic, 0) if receiver else 0
                pub.publish(data)
                sent[topic] = sent.get(topic, 0) + 1
                if receiver is None:  # /rosout: nobody of ours listens
                    spin_for(executor, 0.01)
                    continue
                spin_until(executor, lambda r=receiver, t=topic, b=before:
                           r.malformed_counts.get(t, 0) > b,
                           10, f"the rejection of the {name} sample on {topic}")
        # a forged log line with the simulator's logger name: not this node's, not in its bag
        rosout = next(p for p, topic, _ in publishers if topic == "/rosout")
        rosout.publish(Log(stamp=Time(sec=1), level=20, name="simulator", msg="forged line"))
        expected_sim = sent["/flexarm/trajectory"] + sent["/flexarm/nominal_trajectory"]
        spin_until(executor, lambda: len(sim_rejections) >= expected_sim
                   and len(plan_rejections) >= sent["/planner/goal"], 15, "every rejection")
        sim_topics = [r["topic"] for r in _json(sim_rejections)]
        assert sorted(set(sim_topics)) == ["/flexarm/nominal_trajectory", "/flexarm/trajectory"]
        assert all(r["source"] == "message" and r["reason"].startswith("malformed sample on")
                   for r in _json(sim_rejections) + _json(plan_rejections))
        assert {r["topic"] for r in _json(plan_rejections)} == {"/planner/goal"}
        reasons = " ".join(r["reason"] for r in _json(sim_rejections))
        assert "not UTF-8" in reasons and "definition needs more" in reasons
        assert simulator.recorder.malformed_counts["/flexarm/trajectory"] == sent["/flexarm/trajectory"]

        # the next valid trajectory is executed
        good = next(p for p, topic, _ in publishers if topic == "/flexarm/trajectory")
        good.publish(_move(10.0))
        spin_until(executor, lambda: len(tracking) >= 1, 30, "the valid trajectory's summary")
        assert _json(tracking)[-1]["status"] == "completed"

        # a latched malformed trajectory does not hurt a simulator started later
        good.publish(malformed_samples(JointTrajectory)["huge count"])
        spin_for(executor, 0.2)
        executor.remove_node(simulator)
        simulator.destroy_node()
        late = SimulatorNode(context=ros_context, parameter_overrides=overrides(
            n=2, real_time_factor=0.0, hold_time=0.2, bag_dir=str(tmp_path / "late")))
        executor.add_node(late)
        before = len(sim_rejections)
        spin_until(executor, lambda: late.recorder.malformed_counts.get("/flexarm/trajectory"),
                   10, "the late simulator to receive the latched malformed sample")
        spin_until(executor, lambda: len(sim_rejections) > before, 5, "its rejection")
        spin_for(executor, 0.5)  # still alive and spinning
        executor.remove_node(late)
        late.destroy_node()
    finally:
        for node in (planner, attacker):
            executor.remove_node(node)
            node.destroy_node()

    sim_bag = read_bag(only_bag(bags, "simulator"))  # rosbags strict + mcap_ros2
    assert len(sim_bag["/flexarm/trajectory"]) == 1  # only the valid one in the typed channel
    malformed = [json.loads(m.data) for m in sim_bag["/simulator/malformed"]]
    assert len(malformed) == expected_sim + 1
    first = malformed[0]
    sample = malformed_samples(JointTrajectory)["truncated"]
    assert base64.b64decode(first["data_base64"]) == sample and first["bytes"] == len(sample)
    logs = [m.msg for m in sim_bag["/rosout"]]
    assert any("simulator ready" in line for line in logs)
    assert any("malformed sample on /flexarm/trajectory" in line for line in logs)
    assert not any("forged line" in line for line in logs)
    assert {m.name for m in sim_bag["/rosout"]} == {"simulator"}
    assert all(m.file.endswith(".py") and "recording.py" not in m.file for m in sim_bag["/rosout"])
    planner_bag = read_bag(only_bag(bags, "planner"))
    assert len(planner_bag["/planner/malformed"]) == sent["/planner/goal"]
    assert "/planner/goal" not in planner_bag or not planner_bag["/planner/goal"]
    read_bag(only_bag(tmp_path / "late", "simulator"))


def test_simulator_on_a_full_disk_keeps_running(ros_context, tmp_path: Path) -> None:
    """Issue 8 item 4: the bag's disk fills up while the simulator records (a 384 KiB tmpfs,
    root only): one error line, the node keeps publishing, the bag is readable in place."""
    import os
    import subprocess

    from sensor_msgs.msg import JointState

    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs to fill needs root (CI runs as root)")
    mount = tmp_path / "tmpfs"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=384k", "tmpfs", str(mount)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        simulator = SimulatorNode(context=ros_context, parameter_overrides=overrides(
            n=2, real_time_factor=0.0, publish_rate=1000.0, bag_dir=str(mount)))
        probe = rclpy.create_node("probe", context=ros_context)
        executor = executor_for(ros_context, simulator, probe)
        errors = Inbox(probe, Log, "/rosout", ROSOUT_QOS)
        states = Inbox(probe, JointState, "/joint_states")
        try:
            spin_until(executor, lambda: simulator.recorder.failed, 60, "the disk to fill up")
            count = len(states)
            spin_until(executor, lambda: len(states) > count + 50, 10, "states after the fault")
            spin_for(executor, 0.5)
        finally:
            executor.remove_node(simulator)
            simulator.destroy_node()
            probe.destroy_node()
        lines = [m.msg for m in errors.messages if m.name == "simulator" and m.level >= 40]
        assert len(lines) == 1 and "recording stopped" in lines[0] and "No space left" in lines[0], lines
        assert "kept in" in lines[0], lines[0]
        bag = only_bag(mount, "simulator")
        recorded = read_bag(bag)  # in place, on the full disk: rosbags strict + mcap_ros2
        assert len(recorded["/joint_states"]) > 10
        assert sorted(p.name for p in bag.iterdir()) == sorted(
            ["metadata.yaml", f"{bag.name}_0.mcap"])
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)
