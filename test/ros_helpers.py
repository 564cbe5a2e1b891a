"""Helpers for the ROS node tests (pytest + rclpy, no launch_testing).

* :func:`ros_context`: a fixture giving each test its own initialised ``rclpy.Context``, shut down
  at the end. The domain is the per-run ``ROS_DOMAIN_ID`` that ``conftest.py`` sets (with
  localhost-only discovery), so parallel runs do not talk to each other.
* :func:`spin_until`: spin an executor until a predicate holds; every wait has a deadline and a
  timeout fails the test with a message saying what was awaited. The deadlines are there so
  that a hang fails, not to time anything: each is stretched by :data:`PATIENCE` (environment
  ``FLEXARM_TEST_PATIENCE``, default 3), which a passing test never waits for, so the suite
  passes on a machine whose cores are busy with other work.
* :class:`Inbox`: a subscription that keeps every message it receives.
* :func:`big_trajectory_cdr`: the CDR bytes of a huge JointTrajectory, fast (publish them raw).
* :func:`read_bag`: read a bag with two independent readers (rosbags, strict CDR; mcap_ros2,
  from the schema text in the file) and check they agree.

Use the fixture with ``pytest_plugins = ["ros_helpers"]`` in the test module.
"""

from __future__ import annotations

import os
import struct
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile


@pytest.fixture
def ros_context() -> Iterator[Context]:
    """An initialised rclpy context of its own (no signal handlers), shut down afterwards."""
    assert os.environ.get("ROS_DOMAIN_ID"), "conftest.py should have set ROS_DOMAIN_ID"
    context = Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        context.try_shutdown()


def executor_for(context: Context, *nodes: Node) -> SingleThreadedExecutor:
    """A single-threaded executor of ``context`` spinning ``nodes``."""
    executor = SingleThreadedExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    return executor


#: How many times each :func:`spin_until` deadline is stretched (see the module docstring).
PATIENCE = float(os.environ.get("FLEXARM_TEST_PATIENCE", "3"))


def spin_until(executor: Executor, predicate: Callable[[], bool], timeout: float, what: str) -> None:
    """Spin ``executor`` until ``predicate()`` is true; fail after ``timeout`` s (times
    :data:`PATIENCE`) naming ``what``."""
    timeout *= PATIENCE
    deadline = time.monotonic() + timeout
    while not predicate():
        remaining = deadline - time.monotonic()
        assert remaining > 0, f"timed out after {timeout:g} s waiting for {what}"
        executor.spin_once(timeout_sec=min(0.05, remaining))


def spin_for(executor: Executor, seconds: float) -> None:
    """Spin ``executor`` for ``seconds`` (to show that something does *not* happen)."""
    deadline = time.monotonic() + seconds
    while (remaining := deadline - time.monotonic()) > 0:
        executor.spin_once(timeout_sec=min(0.05, remaining))


def overrides(**values: Any) -> list[Parameter]:
    """Parameter overrides for a node constructor: ``overrides(n=3, bag_dir="x")``."""
    return [Parameter(name, value=value) for name, value in values.items()]


class Inbox:
    """Subscribes ``topic`` on ``node`` and keeps every message in :attr:`messages`."""

    def __init__(self, node: Node, msg_type: type, topic: str, qos: QoSProfile | int = 1000) -> None:
        self.messages: list[Any] = []
        self.topic = topic
        self.subscription = node.create_subscription(msg_type, topic, self.messages.append, qos)

    def __len__(self) -> int:
        return len(self.messages)

    @property
    def last(self) -> Any:
        assert self.messages, f"nothing received on {self.topic}"
        return self.messages[-1]


def read_bag(directory: Path) -> dict[str, list[Any]]:
    """Every message of the bag, per topic, decoded by rosbags (strict CDR with the Jazzy type
    store); asserts that mcap_ros2 decodes every message too, with the same counts."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    out: dict[str, list[Any]] = {}
    with Reader(directory) as reader:
        for connection, _timestamp, raw in reader.messages():
            out.setdefault(connection.topic, []).append(store.deserialize_cdr(raw, connection.msgtype))
        assert reader.message_count == sum(map(len, out.values()))
    files = sorted(Path(directory).glob("*.mcap"))
    assert len(files) == 1, f"expected one .mcap in {directory}, found {files}"
    counts: dict[str, int] = {}
    with files[0].open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, decoded in reader.iter_decoded_messages():
            assert decoded is not None
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts == {topic: len(msgs) for topic, msgs in out.items()}
    return out


def only_bag(root: Path, node_name: str) -> Path:
    """The single bag directory ``root/<node_name>_*``."""
    found = sorted(Path(root).glob(f"{node_name}_*"))
    assert len(found) == 1, f"expected one bag of {node_name} in {root}, found {found}"
    return found[0]


def big_trajectory_cdr(names: list[str], n: int) -> bytes:
    """CDR (little endian) of a JointTrajectory with ``n`` points with empty fields, written
    by hand: building 1e6 rclpy points would take minutes."""
    body = bytearray(struct.pack("<iI", 0, 0))  # header.stamp

    def align() -> None:
        body.extend(b"\0" * (-len(body) % 4))

    def string(s: str) -> None:
        align()
        data = s.encode() + b"\0"
        body.extend(struct.pack("<I", len(data)) + data)

    string("")  # header.frame_id
    align()
    body.extend(struct.pack("<I", len(names)))
    for name in names:
        string(name)
    align()
    body.extend(struct.pack("<I", n))
    point = struct.pack("<IIIIiI", 0, 0, 0, 0, 1, 0)  # four empty arrays, time_from_start 1 s
    return b"\x00\x01\x00\x00" + bytes(body) + point * n
