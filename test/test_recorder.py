"""Tests for flexarm_ros.recorder: bags written here must read back in two independent readers.

The readers are rosbags (``rosbags.rosbag2.Reader`` on the bag directory, strict
``deserialize_cdr`` with the Jazzy type store) and mcap + mcap_ros2 (``make_reader`` on the
``.mcap`` with mcap_ros2's ``DecoderFactory``, which decodes from the schema text in the file).
Killed recorders run in subprocesses; storage faults on a small tmpfs (as root); signals at the
process level in ``test_process.py``.
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import signal
import struct
import subprocess
import sys
import textwrap
import threading
import types
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion
from mcap.exceptions import EndOfFile, McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.errors import ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Empty, Header, String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from flexarm_ros import recorder as recorder_package
from flexarm_ros.recorder import (
    DEFAULT_STORE,
    BagError,
    BagRecorder,
    DefinitionError,
    DefinitionStore,
    QosSpec,
    StorageError,
    new_bag_path,
    offered_qos_profiles_yaml,
    recover_bag,
)
from flexarm_ros.recorder import writer as writer_module

REPO = Path(__file__).resolve().parents[1]
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

# -- sample data -------------------------------------------------------------------------------


def _trajectory() -> JointTrajectory:
    names = ["shoulder", "elbow", "wrist"]
    full = JointTrajectoryPoint(
        positions=[0.0, -1.25, 3.5],
        velocities=[0.1, 0.2, -0.3],
        accelerations=[1e-3, -2e-3, 4.75],
        effort=[10.5, -0.25, 7.0],
        time_from_start=Duration(sec=0, nanosec=250_000_000),
    )
    no_effort = JointTrajectoryPoint(
        positions=[0.5, -1.0, 3.0],
        velocities=[0.0, 0.0, 0.0],
        accelerations=[0.0, 0.5, 0.0],
        time_from_start=Duration(sec=1, nanosec=5),
    )
    bare = JointTrajectoryPoint(positions=[1.0, 2.0, 3.0], time_from_start=Duration(sec=2))
    return JointTrajectory(
        header=Header(stamp=Time(sec=1_765_000_000, nanosec=123_456_789), frame_id="base_link"),
        joint_names=names,
        points=[full, no_effort, bare],
    )


def _trajectory_empty_effort() -> JointTrajectory:
    """Only empty effort/acceleration arrays: the case rclpy pads with stale bytes."""
    return JointTrajectory(
        joint_names=["a", "b"],
        points=[
            JointTrajectoryPoint(positions=[0.25, 0.5], time_from_start=Duration(sec=k))
            for k in range(4)
        ],
    )


def _samples() -> list[tuple[str, str, Any, int]]:
    """(topic, type, message, log time) in write order."""
    base = 1_765_000_000_000_000_000
    return [
        ("/joint_trajectory", "trajectory_msgs/msg/JointTrajectory", _trajectory(), base),
        (
            "/joint_trajectory",
            "trajectory_msgs/msg/JointTrajectory",
            _trajectory_empty_effort(),
            base + 10,
        ),
        (
            "/joint_states",
            "sensor_msgs/msg/JointState",
            JointState(
                header=Header(stamp=Time(sec=3, nanosec=4), frame_id=""),
                name=["shoulder", "elbow"],
                position=[0.125, -2.5],
                velocity=[1.5, 0.0],
            ),
            base + 20,
        ),
        ("/joint_states", "sensor_msgs/msg/JointState", JointState(), base + 30),
        (
            "/ee_pose",
            "geometry_msgs/msg/PoseStamped",
            PoseStamped(
                header=Header(stamp=Time(sec=7, nanosec=8), frame_id="world"),
                pose=Pose(
                    position=Point(x=0.5, y=-0.25, z=1.75),
                    orientation=Quaternion(x=0.0, y=0.0, z=2**-0.5, w=2**-0.5),
                ),
            ),
            base + 40,
        ),
        ("/status", "std_msgs/msg/String", String(data="planned: héllo"), base + 50),
        ("/clock", "rosgraph_msgs/msg/Clock", Clock(clock=Time(sec=12, nanosec=345)), base + 60),
    ]


def _plain(obj: Any) -> Any:
    """Reduce an rclpy, rosbags or mcap_ros2 message to nested dicts/lists of Python values."""
    if isinstance(obj, (str, bool, int, float)):
        return obj
    if hasattr(obj, "get_fields_and_field_types"):  # rclpy
        return {k: _plain(getattr(obj, k)) for k in obj.get_fields_and_field_types()}
    if dataclasses.is_dataclass(obj):  # rosbags
        return {
            f.name: _plain(getattr(obj, f.name))
            for f in dataclasses.fields(obj)
            if f.name not in {"__msgtype__", "structure_needs_at_least_one_member"}
        }
    if isinstance(obj, types.SimpleNamespace):  # mcap_ros2
        return {k: _plain(getattr(obj, k)) for k in obj.__slots__}
    if hasattr(obj, "tolist"):  # numpy array or scalar
        return _plain(obj.tolist())
    return [_plain(x) for x in obj]


def _write_samples(path: Path) -> BagRecorder:
    with BagRecorder(path) as bag:
        for topic, msg_type, msg, stamp in _samples():
            bag.add_topic(topic, msg_type)
            bag.write_message(topic, msg, log_time_ns=stamp, publish_time_ns=stamp - 1)
    return bag


def _read_rosbags(path: Path) -> list[tuple[str, str, int, Any, bytes]]:
    """(topic, type, log time, decoded, raw) for every message, via rosbags."""
    out = []
    with Reader(path) as reader:
        for conn, stamp, raw in reader.messages():
            decoded = TYPESTORE.deserialize_cdr(raw, conn.msgtype)  # strict: no surplus bytes
            out.append((conn.topic, conn.msgtype, stamp, decoded, bytes(raw)))
    return out


def _read_mcap(path: Path) -> list[tuple[str, str, int, int, Any]]:
    """(topic, schema name, log time, publish time, decoded) via mcap + mcap_ros2."""
    with path.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        return [
            (channel.topic, schema.name, message.log_time, message.publish_time, decoded)
            for schema, channel, message, decoded in reader.iter_decoded_messages()
        ]


# -- round trip --------------------------------------------------------------------------------


def test_bag_reads_back_identically_in_rosbags_and_mcap(tmp_path: Path) -> None:
    bag = _write_samples(tmp_path / "bag")
    samples = _samples()
    expected = [(t, ty, stamp, _plain(m)) for t, ty, m, stamp in samples]

    from_rosbags = _read_rosbags(bag.path)
    assert [(t, ty, s, _plain(d)) for t, ty, s, d, _ in from_rosbags] == expected
    # The stored bytes are exact CDR: rosbags re-serializes them to the very same bytes.
    for _, msg_type, _, decoded, raw in from_rosbags:
        assert bytes(TYPESTORE.serialize_cdr(decoded, msg_type)) == raw

    from_mcap = _read_mcap(bag.mcap_path)
    assert [(t, ty, s, _plain(d)) for t, ty, s, _, d in from_mcap] == expected
    assert [p for *_, p, _ in from_mcap] == [stamp - 1 for *_, stamp in samples]

    with Reader(bag.path) as reader:
        assert reader.message_count == len(samples)
        assert {c.topic: (c.msgtype, c.msgcount) for c in reader.connections} == {
            "/joint_trajectory": ("trajectory_msgs/msg/JointTrajectory", 2),
            "/joint_states": ("sensor_msgs/msg/JointState", 2),
            "/ee_pose": ("geometry_msgs/msg/PoseStamped", 1),
            "/status": ("std_msgs/msg/String", 1),
            "/clock": ("rosgraph_msgs/msg/Clock", 1),
        }
        assert reader.start_time == samples[0][3]
        assert reader.ros_distro == os.environ.get("ROS_DISTRO", "jazzy")
    # Spot-check values that matter to the planner, straight from rosbags.
    trajectory = from_rosbags[0][3]
    assert trajectory.joint_names == ["shoulder", "elbow", "wrist"]
    assert trajectory.points[0].effort.tolist() == [10.5, -0.25, 7.0]
    assert trajectory.points[1].effort.tolist() == []
    assert trajectory.points[1].time_from_start.nanosec == 5
    assert trajectory.header.stamp.nanosec == 123_456_789


def test_metadata_yaml_is_rosbag2_version_9(tmp_path: Path) -> None:
    bag = _write_samples(tmp_path / "bag")
    samples = _samples()
    info = yaml.safe_load(bag.metadata_path.read_text())["rosbag2_bagfile_information"]
    assert list(info) == [
        "version",
        "storage_identifier",
        "duration",
        "starting_time",
        "message_count",
        "topics_with_message_count",
        "compression_format",
        "compression_mode",
        "relative_file_paths",
        "files",
        "custom_data",
        "ros_distro",
    ]
    start, end = samples[0][3], samples[-1][3]
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    assert info["message_count"] == len(samples)
    assert info["starting_time"] == {"nanoseconds_since_epoch": start}
    assert info["duration"] == {"nanoseconds": end - start}
    assert info["compression_format"] == info["compression_mode"] == ""
    assert info["relative_file_paths"] == [bag.mcap_path.name] == ["bag_0.mcap"]
    assert info["files"] == [
        {
            "path": "bag_0.mcap",
            "starting_time": {"nanoseconds_since_epoch": start},
            "duration": {"nanoseconds": end - start},
            "message_count": len(samples),
        },
    ]
    assert info["custom_data"] is None
    assert info["ros_distro"] == os.environ.get("ROS_DISTRO", "jazzy")
    counts = {
        t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]
    }
    assert counts == {
        "/joint_trajectory": 2,
        "/joint_states": 2,
        "/ee_pose": 1,
        "/status": 1,
        "/clock": 1,
    }
    for entry in info["topics_with_message_count"]:
        meta = entry["topic_metadata"]
        assert meta["serialization_format"] == "cdr"
        # Version 9: a list of profile maps (rosbag2 refuses a string here).
        assert meta["offered_qos_profiles"] == [QosSpec().as_dict()]
        # Independent check of the hash: rosbags computes RIHS01 from its own type store.
        assert meta["type_description_hash"] == TYPESTORE.hash_rihs01(meta["type"])

    # The MCAP carries the same metadata, in a "rosbag2" record (last one wins).
    with bag.mcap_path.open("rb") as stream:
        records = [m for m in make_reader(stream).iter_metadata() if m.name == "rosbag2"]
    assert len(records) == 2  # provisional at open, final at close
    assert yaml.safe_load(records[0].metadata["serialized_metadata"])["message_count"] == 0
    assert yaml.safe_load(records[-1].metadata["serialized_metadata"]) == info


def test_schema_channel_and_header_match_rosbag2_mcap(tmp_path: Path) -> None:
    bag = _write_samples(tmp_path / "bag")
    with bag.mcap_path.open("rb") as stream:
        reader = make_reader(stream)
        header = reader.get_header()
        summary = reader.get_summary()
    assert summary is not None
    assert header.profile == "ros2"
    assert header.library.startswith("flexarm_ros.recorder")
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == {
        "trajectory_msgs/msg/JointTrajectory",
        "sensor_msgs/msg/JointState",
        "geometry_msgs/msg/PoseStamped",
        "std_msgs/msg/String",
        "rosgraph_msgs/msg/Clock",
    }
    assert {s.encoding for s in schemas.values()} == {"ros2msg"}

    text = schemas["trajectory_msgs/msg/JointTrajectory"].data.decode()
    share = Path(os.environ["AMENT_PREFIX_PATH"].split(os.pathsep)[0]) / "share"
    assert text.startswith((share / "trajectory_msgs/msg/JointTrajectory.msg").read_text())
    sep = "\n" + "=" * 80 + "\n"
    # rosbag2's order: depth first, children sorted, each type once.
    assert re.findall(r"^MSG: (\S+)$", text, flags=re.MULTILINE) == [
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "trajectory_msgs/JointTrajectoryPoint",
        "builtin_interfaces/Duration",
    ]
    assert f"{sep}MSG: builtin_interfaces/Duration\n" in text
    assert f"{sep}MSG: std_msgs/Header\n" in text
    assert text.endswith((share / "builtin_interfaces/msg/Duration.msg").read_text())

    # The schema alone is a complete definition: rosbags parses it and gets the same type hash.
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(text, "trajectory_msgs/msg/JointTrajectory"))
    channels = {c.topic: c for c in summary.channels.values()}
    jt = channels["/joint_trajectory"]
    assert jt.message_encoding == "cdr"
    assert set(jt.metadata) == {"offered_qos_profiles", "topic_type_hash"}
    assert jt.metadata["topic_type_hash"] == store.hash_rihs01(
        "trajectory_msgs/msg/JointTrajectory",
    )
    assert summary.schemas[jt.schema_id].name == "trajectory_msgs/msg/JointTrajectory"
    assert summary.statistics is not None
    assert summary.statistics.message_count == len(_samples())


def test_offered_qos_profiles_string_is_yaml_cpp_format() -> None:
    # As `mcap list channels` shows for a Jazzy/rolling rosbag2 recording.
    assert offered_qos_profiles_yaml([QosSpec(depth=7)]) == (
        "- history: keep_last\n  depth: 7\n  reliability: reliable\n  durability: volatile\n"
        "  deadline:\n    sec: 9223372036\n    nsec: 854775807\n"
        "  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n"
        "  liveliness: automatic\n"
        "  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n"
        "  avoid_ros_namespace_conventions: false"
    )
    two = [QosSpec(), QosSpec(reliability="best_effort", history="keep_all", depth=0)]
    assert yaml.safe_load(offered_qos_profiles_yaml(two)) == [q.as_dict() for q in two]

    spec = QosSpec.from_rclpy(
        QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        ),
    )
    assert spec == QosSpec(depth=1, reliability="best_effort", durability="transient_local")
    assert QosSpec.from_rclpy(QoSProfile(depth=10)) == QosSpec()
    with pytest.raises(BagError, match=r"QosSpec.reliability='fast' is invalid; use one of"):
        QosSpec(reliability="fast")


def test_qos_is_recorded_and_read_by_rosbags(tmp_path: Path) -> None:
    latched = QosSpec(depth=1, durability="transient_local")
    with BagRecorder(tmp_path / "bag") as bag:
        bag.add_topic("/robot_description", "std_msgs/msg/String", qos=latched)
        bag.add_topic("/robot_description", "std_msgs/msg/String")  # idempotent
        bag.write_message("/robot_description", String(data="<robot/>"), log_time_ns=5)
    with Reader(bag.path) as reader:
        (conn,) = reader.connections
        (qos,) = conn.ext.offered_qos_profiles
        assert (qos.depth, qos.durability.name, qos.reliability.name) == (
            1,
            "TRANSIENT_LOCAL",
            "RELIABLE",
        )


# -- the serialize_message trap ----------------------------------------------------------------

TRAP_CASES = [
    (JointTrajectoryPoint(), "trajectory_msgs/msg/JointTrajectoryPoint"),
    (JointTrajectoryPoint(positions=[1.0]), "trajectory_msgs/msg/JointTrajectoryPoint"),
    (_trajectory(), "trajectory_msgs/msg/JointTrajectory"),
    (_trajectory_empty_effort(), "trajectory_msgs/msg/JointTrajectory"),
    (JointTrajectory(), "trajectory_msgs/msg/JointTrajectory"),
    (JointState(), "sensor_msgs/msg/JointState"),
    (JointState(name=["a", "bcd"], position=[1.0, 2.0]), "sensor_msgs/msg/JointState"),
    (String(data=""), "std_msgs/msg/String"),
    (String(data="ab"), "std_msgs/msg/String"),
    (Empty(), "std_msgs/msg/Empty"),
    (PoseStamped(), "geometry_msgs/msg/PoseStamped"),
    (Clock(clock=Time(sec=1, nanosec=2)), "rosgraph_msgs/msg/Clock"),
]


@pytest.mark.parametrize(
    ("msg", "msg_type"),
    TRAP_CASES,
    ids=[f"{i}-{t.rsplit('/', 1)[1]}" for i, (_, t) in enumerate(TRAP_CASES)],
)
def test_exact_cdr_is_what_strict_readers_expect(msg: Any, msg_type: str) -> None:
    raw = serialize_message(msg)
    exact = DEFAULT_STORE.exact_cdr(msg_type, raw)
    assert len(exact) <= len(raw)
    decoded = TYPESTORE.deserialize_cdr(exact, msg_type)  # strict size check passes
    assert bytes(TYPESTORE.serialize_cdr(decoded, msg_type)) == exact  # byte-identical
    assert deserialize_message(exact, type(msg)) == msg  # and rclpy reads it back
    assert _plain(decoded) == _plain(msg)


def test_serialize_message_leaves_surplus_bytes_that_rosbags_rejects(tmp_path: Path) -> None:
    raw = serialize_message(JointTrajectoryPoint())
    exact = DEFAULT_STORE.exact_cdr("trajectory_msgs/msg/JointTrajectoryPoint", raw)
    if len(raw) - len(exact) <= 3:
        pytest.skip(f"this rclpy/rmw serializes exactly ({len(raw)} bytes); trap gone")
    assert (len(exact), len(raw)) == (28, 44)
    with pytest.raises(SerdeError, match="size mismatch"):
        TYPESTORE.deserialize_cdr(raw, "trajectory_msgs/msg/JointTrajectoryPoint")

    # write() stores bytes as given, so the trap shows up in a bag; write_message() avoids it.
    with BagRecorder(tmp_path / "bag") as bag:
        bag.add_topic("/raw", "sensor_msgs/msg/JointState")
        bag.add_topic("/exact", "sensor_msgs/msg/JointState")
        bag.write("/raw", serialize_message(JointState()), log_time_ns=1)
        bag.write_message("/exact", JointState(), log_time_ns=2)
    with Reader(bag.path) as reader:
        stored = {conn.topic: raw for conn, _, raw in reader.messages()}
    with pytest.raises(SerdeError, match="size mismatch"):
        TYPESTORE.deserialize_cdr(stored["/raw"], "sensor_msgs/msg/JointState")
    TYPESTORE.deserialize_cdr(stored["/exact"], "sensor_msgs/msg/JointState")
    # mcap_ros2 tolerates the surplus: both decode there.
    assert len(_read_mcap(bag.mcap_path)) == 2


def test_definition_store_handles_msg_syntax(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    share = tmp_path / "prefix" / "share"
    (share / "fake_msgs" / "msg").mkdir(parents=True)
    (share / "fake_msgs" / "msg" / "Thing.msg").write_text(
        textwrap.dedent(
            """\
            # constants, comments, defaults, bounds, fixed arrays, same-package and Header types
            int32 MAX_JOINTS=7
            string GREETING="a # b = c"
            uint8 MODE_A = 1  # trailing comment
            Header header
            string<=8 name "x#y"
            float64[<=3] dims
            int32[4] fixed [1, 2, 3, 4]
            bool flag true
            Part[] parts
            Part part
            builtin_interfaces/Duration[2] durations
            string[<=2] tags
            uint8[] blob
            """,
        ),
    )
    (share / "fake_msgs" / "msg" / "Part.msg").write_text("byte b\nfloat64 value\nint16[] shorts\n")
    monkeypatch.setenv(
        "AMENT_PREFIX_PATH",
        os.pathsep.join([str(tmp_path / "prefix"), os.environ["AMENT_PREFIX_PATH"]]),
    )
    store = DefinitionStore()
    spec = store.spec("fake_msgs/msg/Thing")
    assert [f.name for f in spec.fields] == [
        "header",
        "name",
        "dims",
        "fixed",
        "flag",
        "parts",
        "part",
        "durations",
        "tags",
        "blob",
    ]
    assert spec.fields[0].base == "std_msgs/msg/Header"
    assert (spec.fields[2].array, spec.fields[2].length) == ("sequence", 3)
    assert (spec.fields[3].array, spec.fields[3].length) == ("fixed", 4)
    assert spec.dependencies == ("builtin_interfaces/Duration", "fake_msgs/Part", "std_msgs/Header")
    text = store.full_text("fake_msgs/msg/Thing")
    assert re.findall(r"^MSG: (\S+)$", text, flags=re.MULTILINE) == [
        "builtin_interfaces/Duration",
        "fake_msgs/Part",
        "std_msgs/Header",
        "builtin_interfaces/Time",
    ]

    # Size data that rosbags serializes from the same definition, with surplus bytes appended.
    ts = get_typestore(Stores.EMPTY)
    explicit = text.replace("\nHeader header", "\nstd_msgs/Header header")
    ts.register(get_types_from_msg(explicit, "fake_msgs/msg/Thing"))
    thing_cls = ts.types["fake_msgs/msg/Thing"]
    part_cls = ts.types["fake_msgs/msg/Part"]

    def part(k: int) -> Any:
        return part_cls(b=k, value=k / 3, shorts=np.arange(k, dtype=np.int16))

    duration = ts.types["builtin_interfaces/msg/Duration"]
    header = ts.types["std_msgs/msg/Header"](
        stamp=ts.types["builtin_interfaces/msg/Time"](sec=1, nanosec=2),
        frame_id="odd",
    )
    for k in range(4):
        thing = thing_cls(
            header=header,
            name="n" * k,
            dims=np.arange(k % 4, dtype=np.float64),
            fixed=np.array([1, 2, 3, 4], dtype=np.int32),
            flag=bool(k % 2),
            parts=[part(j) for j in range(k)],
            part=part(k),
            durations=[duration(sec=k, nanosec=1), duration(sec=2, nanosec=k)],
            tags=["t"] * (k % 3),
            blob=np.arange(k * 3, dtype=np.uint8),
        )
        data = bytes(ts.serialize_cdr(thing, "fake_msgs/msg/Thing"))
        assert store.cdr_size("fake_msgs/msg/Thing", data + b"\xaa" * 13) == len(data)
        assert store.exact_cdr("fake_msgs/msg/Thing", data + b"\xaa" * 5) == data
        with pytest.raises(DefinitionError, match="ends after"):
            store.cdr_size("fake_msgs/msg/Thing", data[:-1])


def test_definition_lookup_failures_name_the_file_and_the_fix(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A lookup that cannot succeed fails with one DefinitionError line naming the file and the
    fix (which BagRecorder.add_topic turns into a BagError), never with a bare OSError.

    Without AMENT_PREFIX_PATH, ament_index_python raises EnvironmentError (an OSError); the
    bundled definitions must still be found, and an unset path means no prefix at all (not the
    working directory). A ``.msg`` that cannot be read is named with what to do about it.
    """
    bundled = Path(recorder_package.__file__).parent / "interfaces/share/tf2_msgs/msg/TFMessage.msg"
    monkeypatch.delenv("AMENT_PREFIX_PATH")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "share/geometry_msgs/msg").mkdir(parents=True)
    (tmp_path / "share/geometry_msgs/msg/TransformStamped.msg").write_text("int32 x\n")
    store = DefinitionStore()
    assert store.find_file("tf2_msgs/msg/TFMessage") == bundled
    with pytest.raises(DefinitionError) as missing:
        store.full_text("tf2_msgs/msg/TFMessage")
    text = str(missing.value)
    assert "\n" not in text
    assert "geometry_msgs/msg/TransformStamped.msg" in text
    assert "source" in text and "AMENT_PREFIX_PATH" in text

    msg_dir = tmp_path / "prefix/share/bad_msgs/msg"
    msg_dir.mkdir(parents=True)
    (msg_dir / "Latin1.msg").write_bytes(b"string caf\xe9 # not UTF-8\n")
    (msg_dir / "Locked.msg").write_text("int32 x\n")
    read_text = Path.read_text

    def locked(path: Path, *args: Any, **kwargs: Any) -> str:
        if path.name == "Locked.msg":  # as root no permission bit stops a read
            raise PermissionError(13, "Permission denied", str(path))
        return read_text(path, *args, **kwargs)

    monkeypatch.setattr(Path, "read_text", locked)
    store = DefinitionStore([tmp_path / "prefix"])
    for name, reason in (("Latin1", "not UTF-8"), ("Locked", "Permission denied")):
        with pytest.raises(DefinitionError) as unreadable:
            store.spec(f"bad_msgs/msg/{name}")
        text = str(unreadable.value)
        assert "\n" not in text
        assert str(msg_dir / f"{name}.msg") in text and reason in text and "fix" in text.lower()


# -- lifecycle, flushing, errors ---------------------------------------------------------------


def test_flush_and_auto_flush_refresh_metadata(tmp_path: Path) -> None:
    bag = BagRecorder(tmp_path / "bag").open()
    try:
        bag.add_topic("/status", "std_msgs/msg/String")
        info = yaml.safe_load(bag.metadata_path.read_text())["rosbag2_bagfile_information"]
        assert info["message_count"] == 0
        assert info["starting_time"]["nanoseconds_since_epoch"] == 2**63 - 1
        bag.write_message("/status", String(data="a"), log_time_ns=10)
        bag.flush()
        info = yaml.safe_load(bag.metadata_path.read_text())["rosbag2_bagfile_information"]
        assert info["message_count"] == 1
        bag.FLUSH_INTERVAL_S = 0.0  # every write flushes by itself now
        bag.write_message("/status", String(data="b"), log_time_ns=20)
        info = yaml.safe_load(bag.metadata_path.read_text())["rosbag2_bagfile_information"]
        assert info["message_count"] == 2
        assert info["duration"]["nanoseconds"] == 10
    finally:
        bag.close()
    bag.close()  # idempotent
    bag.flush()  # no-op once closed
    assert bag.closed
    assert len(_read_rosbags(bag.path)) == 2


def test_errors_name_the_problem_and_the_fix(tmp_path: Path) -> None:
    path = tmp_path / "bag"
    not_open = BagRecorder(path)
    with pytest.raises(BagError, match=r"not open; call open\(\) first"):
        not_open.write("/x", b"\x00\x01\x00\x00", log_time_ns=0)

    with BagRecorder(path) as bag:
        with pytest.raises(BagError, match=r"topic /status was not added .* add_topic\('/status'"):
            bag.write("/status", serialize_message(String()), log_time_ns=1)
        with pytest.raises(BagError, match=r"add_topic\('/status', 'std_msgs/msg/String'\)"):
            bag.write_message("/status", String(), log_time_ns=1)
        with pytest.raises(BagError, match=r"flexarm_msgs/msg/Nope.*AMENT_PREFIX_PATH"):
            bag.add_topic("/nope", "flexarm_msgs/msg/Nope")
        with pytest.raises(BagError, match=r"'pkg/msg/Type'"):
            bag.add_topic("/jt", "trajectory_msgs/JointTrajectory")
        with pytest.raises(BagError, match=r"starting with '/'"):
            bag.add_topic("status", "std_msgs/msg/String")
        bag.add_topic("/status", "std_msgs/msg/String")
        bag.add_topic("/status", "std_msgs/msg/String")  # same type: fine
        with pytest.raises(BagError, match=r"registered with type std_msgs/msg/String, not"):
            bag.add_topic("/status", "sensor_msgs/msg/JointState")
        with pytest.raises(BagError, match=r"registered with QoS"):
            bag.add_topic("/status", "std_msgs/msg/String", qos=QosSpec(depth=1))
        with pytest.raises(BagError, match=r"has type std_msgs/msg/String but the message is a"):
            bag.write_message("/status", Clock(), log_time_ns=1)
        with pytest.raises(BagError, match=r"integer nanoseconds"):
            bag.write_message("/status", String(), log_time_ns=1.5)  # type: ignore[arg-type]
        with pytest.raises(BagError, match=r"not CDR"):
            bag.write("/status", b"hello", log_time_ns=1)
        with pytest.raises(BagError, match=r"opened before"):
            bag.open()
    with pytest.raises(BagError, match=r"is closed; a bag cannot be reopened"):
        bag.write_message("/status", String(), log_time_ns=1)

    with pytest.raises(BagError, match=r"exists already; a bag is never overwritten"):
        BagRecorder(path)


def test_new_bag_path_is_timestamped_and_unique(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    path = new_bag_path(tmp_path, "planner")
    assert path.parent == tmp_path
    assert re.fullmatch(r"planner_\d{8}T\d{6}_\d{6}", path.name)
    assert not path.exists()

    frozen = writer_module.datetime(2026, 12, 13, 1, 23, 45, 999_999, tzinfo=writer_module.UTC)

    class FrozenClock(writer_module.datetime):
        @classmethod
        def now(cls, tz: Any = None) -> Any:
            return frozen

    monkeypatch.setattr(writer_module, "datetime", FrozenClock)
    first = new_bag_path(tmp_path, "sim")
    assert first.name == "sim_20261213T012345_999999"
    first.mkdir()
    assert new_bag_path(tmp_path, "sim").name == "sim_20261213T012346_000000"
    with pytest.raises(BagError, match="node_name"):
        new_bag_path(tmp_path, "a/b")


def test_concurrent_writers(tmp_path: Path) -> None:
    with BagRecorder(tmp_path / "bag") as bag:
        for k in range(4):
            bag.add_topic(f"/w{k}", "std_msgs/msg/String")

        def work(k: int) -> None:
            for i in range(250):
                bag.write_message(f"/w{k}", String(data=str(i)), log_time_ns=k * 1000 + i)
                if i % 50 == 0:
                    bag.flush()

        threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    with Reader(bag.path) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == {
            f"/w{k}": 250 for k in range(4)
        }
    per_topic: dict[str, list[int]] = {}
    for topic, _, _, _, decoded in _read_mcap(bag.mcap_path):
        per_topic.setdefault(topic, []).append(int(decoded.data))
    assert per_topic == {f"/w{k}": list(range(250)) for k in range(4)}


def test_recover_bag_at_any_truncation_point(tmp_path: Path) -> None:
    """Whatever byte a crash stops at, recovery yields a readable prefix of the messages."""
    with BagRecorder(tmp_path / "full") as bag:
        bag.add_topic("/count", "std_msgs/msg/String")
        for i in range(12):
            bag.write_message("/count", String(data=str(i)), log_time_ns=100 + i)
            if i % 4 == 3:
                bag.flush()  # chunks of 4 messages
    data = bag.mcap_path.read_bytes()
    header_end = 17 + struct.unpack_from("<Q", data, 9)[0]  # magic, opcode, length, header
    seen = []
    for cut in range(1, len(data), 41):
        target = tmp_path / f"cut{cut}"
        target.mkdir()
        shutil.copy(bag.metadata_path, target / "metadata.yaml")
        (target / f"cut{cut}_0.mcap").write_bytes(data[:cut])
        if cut < header_end:
            with pytest.raises(BagError, match="has no MCAP header"):
                recover_bag(target)
            continue
        count = recover_bag(target)
        assert _counts([d for *_, d, _ in _read_rosbags(target)]) == list(range(count))
        if cut % 5 == 1:  # the slower mcap_ros2 decoding on a sample of the cuts
            decoded = _read_mcap(target / f"cut{cut}_0.mcap")
            assert _counts([d for *_, d in decoded]) == list(range(count))
        seen.append(count)
    assert seen == sorted(seen)
    assert {0, 4, 8, 12} <= set(seen)
    with pytest.raises(BagError, match="exactly one .mcap"):
        recover_bag(tmp_path)


# -- subprocesses: killed, SIGTERM, SIGINT -----------------------------------------------------

CHILD_PRELUDE = """\
import os, signal, sys, time
from std_msgs.msg import String
from flexarm_ros.recorder import BagRecorder
bag = BagRecorder(sys.argv[1]).open()
bag.add_topic("/count", "std_msgs/msg/String")
"""


def _child(script: str, bag_dir: Path) -> subprocess.Popen[str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    return subprocess.Popen(
        [sys.executable, "-c", CHILD_PRELUDE + textwrap.dedent(script), str(bag_dir)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _counts(messages: list[Any]) -> list[int]:
    return [int(m.data) for m in messages]


def test_killed_process_leaves_a_recoverable_bag(tmp_path: Path) -> None:
    bag_dir = tmp_path / "killed"
    child = _child(
        """\
        bag.FLUSH_INTERVAL_S = 3600.0   # only explicit flushes
        for i in range(5):
            bag.write_message("/count", String(data=str(i)), log_time_ns=1000 + i)
        bag.flush()
        for i in range(5, 8):           # never flushed: lost with the process
            bag.write_message("/count", String(data=str(i)), log_time_ns=1000 + i)
        os.kill(os.getpid(), signal.SIGKILL)
        """,
        bag_dir,
    )
    _, err = child.communicate(timeout=30)
    assert child.returncode == -signal.SIGKILL, err
    mcap_file = bag_dir / "killed_0.mcap"

    # metadata.yaml is the one of the last flush.
    info = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == 5
    # Readers that need the footer cannot open it ...
    with pytest.raises(ReaderError, match="magic"):
        Reader(bag_dir).open()
    with mcap_file.open("rb") as stream, pytest.raises((McapError, struct.error, ValueError)):
        list(make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    # ... a linear read gets every flushed message, then EndOfFile.
    recovered = []
    with mcap_file.open("rb") as stream:
        reader = NonSeekingReader(stream, decoder_factories=[DecoderFactory()])
        with pytest.raises(EndOfFile):
            for *_, decoded in reader.iter_decoded_messages(log_time_order=False):
                recovered.append(decoded)
    assert _counts(recovered) == [0, 1, 2, 3, 4]

    # recover_bag() turns it into a complete bag for every reader.
    assert recover_bag(bag_dir) == 5
    assert _counts([d for *_, d, _ in _read_rosbags(bag_dir)]) == [0, 1, 2, 3, 4]
    assert _counts([d for *_, d in _read_mcap(mcap_file)]) == [0, 1, 2, 3, 4]
    info = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (info["message_count"], info["duration"]["nanoseconds"]) == (5, 4)
    assert recover_bag(bag_dir) == 5  # complete now: left as it is


# -- type hashes ------------------------------------------------------------------------------


def test_type_hash_is_computed_as_rosidl_does() -> None:
    """Our RIHS01 computation from the .msg files reproduces the hash rosidl stored in every
    installed ``<Type>.json``, so it is right for the TFMessage we ship without one."""
    share = Path(os.environ["AMENT_PREFIX_PATH"].split(os.pathsep)[0]) / "share"
    store = DefinitionStore()
    checked = 0
    for path in sorted(share.glob("*/msg/*.json")):
        name = f"{path.parts[-3]}/msg/{path.stem}"
        hashes = {h["type_name"]: h["hash_string"]
                  for h in yaml.safe_load(path.read_text())["type_hashes"]}
        assert store.type_description_hash(name) == hashes[name], name
        checked += 1
    assert checked > 100  # std_msgs, geometry_msgs, sensor_msgs, trajectory_msgs, rcl_interfaces...
    tf_hash = DEFAULT_STORE.type_hash("tf2_msgs/msg/TFMessage")
    assert tf_hash == TYPESTORE.hash_rihs01("tf2_msgs/msg/TFMessage")  # rosbags, independently
    assert tf_hash.startswith("RIHS01_e369d0f0")  # the value issue 9 quotes from a ROS install


def test_tf_channel_carries_its_type_hash(tmp_path: Path) -> None:
    with BagRecorder(tmp_path / "bag") as bag:
        bag.add_topic("/tf", "tf2_msgs/msg/TFMessage")
    with bag.mcap_path.open("rb") as stream:
        (channel,) = make_reader(stream).get_summary().channels.values()
    assert channel.metadata["topic_type_hash"] == TYPESTORE.hash_rihs01("tf2_msgs/msg/TFMessage")


# -- broken records, storage faults ---------------------------------------------------------


def _small_tmpfs(tmp_path: Path, size_kib: int) -> Path:
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs to fill needs root (CI runs as root)")
    mount = tmp_path / "tmpfs"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kib}k", "tmpfs", str(mount)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    return mount


@pytest.fixture
def full_disk(tmp_path: Path):
    """A 512 KiB tmpfs, unmounted afterwards."""
    mount = _small_tmpfs(tmp_path, 512)
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def test_disk_full_stops_recording_and_leaves_a_readable_bag(full_disk: Path) -> None:
    bag = BagRecorder(full_disk / "bag").open()
    bag.add_topic("/count", "std_msgs/msg/String")
    bag.FLUSH_INTERVAL_S = 0.0  # every write flushes: faults in flush and chunk seal both
    text = "x" * 2000
    with pytest.raises(StorageError, match=r"No space left on device \(errno 28\)"):
        for i in range(10_000):
            bag.write_message("/count", String(data=f"{i} {text}"), log_time_ns=1000 + i)
    assert bag.failed and not bag.is_open
    with pytest.raises(StorageError, match="stopped after"):
        bag.write_message("/count", String(data="late"), log_time_ns=1)
    summary = bag.abandon()  # finishes in place, on the full disk
    assert "kept in" in summary, summary
    counts = [int(d.data.split()[0]) for *_, d, _ in _read_rosbags(bag.path)]
    assert counts == list(range(len(counts))) and len(counts) > 20
    assert [int(d.data.split()[0]) for *_, d in _read_mcap(bag.mcap_path)] == counts
    assert sorted(p.name for p in bag.path.iterdir()) == ["bag_0.mcap", "metadata.yaml"]
    info = yaml.safe_load(bag.metadata_path.read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == len(counts)


def test_recover_bag_works_on_a_full_disk(full_disk: Path, tmp_path: Path) -> None:
    """A killed recording on a disk that is then filled: no room for a copy, so recover_bag
    finishes the file in place; it leaves no temporary file."""
    with BagRecorder(tmp_path / "src") as source:
        source.add_topic("/count", "std_msgs/msg/String")
        for i in range(30):
            source.write_message("/count", String(data=str(i)), log_time_ns=100 + i)
            if i % 10 == 9:
                source.flush()
    data = source.mcap_path.read_bytes()
    bag = full_disk / "killed"
    bag.mkdir()
    (bag / "killed_0.mcap").write_bytes(data[: len(data) - 200])  # footer and summary lost
    shutil.copy(source.metadata_path, bag / "metadata.yaml")
    with (full_disk / "filler").open("wb", buffering=0) as filler:
        with pytest.raises(OSError):
            while True:
                filler.write(b"\0" * 4096)
    count = recover_bag(bag)
    assert count == 30
    assert _counts([d for *_, d, _ in _read_rosbags(bag)]) == list(range(30))
    assert _counts([d for *_, d in _read_mcap(bag / "killed_0.mcap")]) == list(range(30))
    assert sorted(p.name for p in bag.iterdir()) == ["killed_0.mcap", "metadata.yaml"]


def test_any_os_error_of_the_file_is_a_storage_fault(tmp_path: Path) -> None:
    """An fd that stops accepting writes (as after a revoked permission or an I/O error)."""
    bag = BagRecorder(tmp_path / "bag").open()
    bag.add_topic("/count", "std_msgs/msg/String")
    bag.write_message("/count", String(data="0"), log_time_ns=1)
    bag.flush()
    read_only = os.open(bag.mcap_path, os.O_RDONLY)
    os.dup2(read_only, bag._file.fileno())  # writes to the bag's fd now fail with EBADF
    os.close(read_only)
    bag.write_message("/count", String(data="1"), log_time_ns=2)
    with pytest.raises(StorageError, match=r"flushing bag .* failed: .*\(errno 9\)"):
        bag.flush()
    assert "kept in" in bag.abandon()
    assert _counts([d for *_, d, _ in _read_rosbags(bag.path)]) == [0]


# -- replay refuses altered bags ---------------------------------------------------------------


def test_verify_bag_refuses_flipped_bytes_in_chunk_data(tmp_path: Path) -> None:
    from flexarm_ros.recorder.reader import verify_bag

    with BagRecorder(tmp_path / "good") as bag:
        bag.add_topic("/count", "std_msgs/msg/String")
        for i in range(41):  # the first message is flushed alone
            bag.write_message("/count", String(data=f"message {i}"), log_time_ns=100 + i)
            if i % 10 == 0:
                bag.flush()  # then four chunks of ten
    good = verify_bag(bag.path)
    assert [m.data for m in good.messages] == [bytes(serialize_message(String(data=f"message {i}")))
                                               [:len(m.data)] for i, m in enumerate(good.messages)]
    data = bag.mcap_path.read_bytes()
    with bag.mcap_path.open("rb") as stream:
        chunks = sorted(make_reader(stream).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    assert len(chunks) == 5
    for number, chunk in enumerate(chunks[1:], start=2):
        for where in (0.1, 0.5, 0.9):  # header fields, records, message data
            offset = chunk.chunk_start_offset + 9 + int(where * (chunk.chunk_length - 9))
            flipped = bytearray(data)
            flipped[offset] ^= 0x5A
            target = tmp_path / f"flip_{offset}"
            target.mkdir()
            (target / "flip_0.mcap").write_bytes(bytes(flipped))
            with pytest.raises(BagError, match=rf"chunk {number} of 5 at byte "
                                               rf"{chunk.chunk_start_offset} is damaged"):
                verify_bag(target)
            skipped = verify_bag(target, on_corrupt="skip")
            assert len(skipped.skipped) == 1
            assert len(skipped.messages) == 31
            assert {m.data for m in skipped.messages} <= {m.data for m in good.messages}
    summary_byte = bytearray(data)
    summary_byte[-60] ^= 0x01  # inside the summary section
    (tmp_path / "summary").mkdir()
    (tmp_path / "summary" / "s_0.mcap").write_bytes(bytes(summary_byte))
    with pytest.raises(BagError, match="summary section's CRC"):
        verify_bag(tmp_path / "summary")
    assert zlib.crc32(b"") == 0
