"""Records everything a node publishes and receives into one rosbag2 (MCAP) bag per run.

A node creates one :class:`NodeRecorder` and makes its publishers and subscriptions through it:

* :meth:`NodeRecorder.publisher` returns a publisher whose ``publish(msg)`` also writes the
  message to the bag (serialized exactly, with :meth:`BagRecorder.write_message`);
* :meth:`NodeRecorder.subscription` subscribes with ``raw=True``, writes the CDR bytes *as
  received* (publish time = the sender's source timestamp), then deserializes and calls the
  callback with the message;
* the node's own log lines: a subscription to ``/rosout`` keeps the ``rcl_interfaces/msg/Log``
  messages whose logger is this node (or a child logger), so reasons of rejections, plan
  summaries and errors are in the bag too;
* the parameters: the node's parameters as a JSON object (name -> value) on the latched topic
  ``~/parameters`` (``std_msgs/String``), published and recorded at start and again after every
  successful change through the parameter API (a readable snapshot instead of the deltas of
  ``rcl_interfaces/msg/ParameterEvent``).

The bag is ``<bag_dir>/<node name>_<UTC time>/`` (:func:`new_bag_path`); ``bag_dir`` "" turns
recording off. It is flushed every second (a killed process loses at most the last second, see
:func:`flexarm_ros.recorder.recover_bag`) and closed by :meth:`NodeRecorder.close`, which the
nodes call from ``destroy_node()``; ``main()`` calls that in ``finally`` after rclpy's own
SIGINT/SIGTERM handlers ended the spin, so Ctrl-C and ``kill`` leave a complete bag. The
recorder's ``atexit`` hook closes a bag that was forgotten.

Log times are wall-clock nanoseconds (``time.time_ns()``), also when messages carry sim time.
"""

from __future__ import annotations

import json
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription
from std_msgs.msg import String

from flexarm_ros.recorder import BagError, BagRecorder, QosSpec, new_bag_path

FLUSH_PERIOD_S = 1.0
"""How often the bag is flushed to the OS while the node runs."""

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Reliable, transient local, depth 1: late subscribers get the last message ("latched")."""

ROSOUT_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""What rcl's ``/rosout`` publisher offers (reliable, transient local, depth 1000)."""


def type_name(msg_type: type) -> str:
    """``pkg/msg/Type`` of a generated rclpy message class."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


class DuplicateFilter:
    """Passes each DDS sample once when it can arrive on two subscriptions of one topic.

    A sample is identified by the sender's ``source_timestamp`` and
    ``publication_sequence_number`` (from rclpy's message info), which two copies of one sample
    share and two different samples practically never do.
    """

    def __init__(self, size: int = 256) -> None:
        """Remember the identities of the last ``size`` samples."""
        self._seen: deque[tuple[int, int]] = deque(maxlen=size)
        self._lock = threading.Lock()

    def first(self, info: dict[str, Any]) -> bool:
        """True the first time a sample is seen (or when it cannot be identified)."""
        key = (info.get("source_timestamp"), info.get("publication_sequence_number"))
        if key[0] is None or key[1] is None:
            return True
        with self._lock:
            if key in self._seen:
                return False
            self._seen.append(key)
            return True


class RecordedPublisher:
    """An rclpy publisher whose messages are also written to the node's bag."""

    def __init__(self, recorder: NodeRecorder, publisher: Publisher) -> None:
        """Wrap ``publisher``, whose topic ``recorder`` has registered."""
        self._recorder = recorder
        self.publisher = publisher
        self.topic = publisher.topic_name

    def publish(self, msg: Any) -> None:
        """Publish ``msg`` and record it."""
        self.publisher.publish(msg)
        self._recorder.write_message(self.topic, msg)

    def get_subscription_count(self) -> int:
        """Matched subscriptions (rclpy's count)."""
        return self.publisher.get_subscription_count()


class NodeRecorder:
    """One bag for one node run; see the module docstring."""

    def __init__(self, node: Node, bag_dir: str | Path) -> None:
        """Open the bag (unless ``bag_dir`` is ""), start the flush timer, the ``/rosout``
        recording and the ``~/parameters`` snapshots."""
        self._node = node
        self._lock = threading.Lock()
        self._failed = False
        self.bag: BagRecorder | None = None
        if str(bag_dir):
            self.bag = BagRecorder(new_bag_path(Path(bag_dir).expanduser(), node.get_name())).open()
        self._logger_name = node.get_logger().name
        self._flush_timer = node.create_timer(FLUSH_PERIOD_S, self.flush)
        if self.bag is not None:
            self._rosout_topic = "/rosout"
            self._add_topic(self._rosout_topic, Log, ROSOUT_QOS)
            self._rosout_sub = node.create_subscription(Log, self._rosout_topic, self._on_rosout,
                                                        ROSOUT_QOS, raw=True)
        self._parameters = self.publisher(String, "~/parameters", LATCHED)
        node.add_post_set_parameters_callback(self._on_parameters_set)
        self.publish_parameters()

    @property
    def path(self) -> Path | None:
        """The bag directory, or None when recording is off."""
        return None if self.bag is None else self.bag.path

    # -- publishers and subscriptions ------------------------------------------------------
    def publisher(self, msg_type: type, topic: str, qos: QoSProfile) -> RecordedPublisher:
        """A publisher on ``topic`` whose messages are recorded with their offered QoS."""
        pub = self._node.create_publisher(msg_type, topic, qos)
        self._add_topic(pub.topic_name, msg_type, qos)
        return RecordedPublisher(self, pub)

    def subscription(self, msg_type: type, topic: str, callback: Callable[[Any], None],
                     qos: QoSProfile, *, bag_qos: QoSProfile | None = None,
                     duplicates: DuplicateFilter | None = None, max_bytes: int | None = None,
                     on_oversize: Callable[[int], None] | None = None,
                     **kwargs: Any) -> Subscription:
        """A raw subscription: the bytes are recorded as received, then ``callback(msg)`` runs.

        ``bag_qos``: the QoS stored for the topic in the bag (what a player should offer;
        default ``qos``). ``duplicates``: a filter shared by several subscriptions of one topic,
        so that a sample received by two of them is recorded and handled once. A sample of more
        than ``max_bytes`` is neither decoded (seconds of
        executor time for tens of MB) nor recorded:
        ``on_oversize(size)`` reports it instead. Other keyword arguments go to
        ``create_subscription`` (e.g. ``event_callbacks``).
        """
        def on_raw(data: bytes, info: dict[str, Any]) -> None:
            """Record as received, then hand the message to the node."""
            if duplicates is not None and not duplicates.first(info):
                return
            if max_bytes is not None and len(data) > max_bytes:
                if on_oversize is not None:
                    on_oversize(len(data))
                return
            self.write_raw(sub.topic_name, data, info.get("source_timestamp"))
            callback(deserialize_message(data, msg_type))

        sub = self._node.create_subscription(msg_type, topic, on_raw, qos, raw=True, **kwargs)
        self._add_topic(sub.topic_name, msg_type, bag_qos or qos)
        return sub

    # -- writing ---------------------------------------------------------------------------
    def _add_topic(self, topic: str, msg_type: type, qos: QoSProfile) -> None:
        """Register ``topic`` in the bag with the QoS a player should offer."""
        if self.bag is not None:
            self._guarded(lambda: self.bag.add_topic(topic, type_name(msg_type),
                                                     qos=QosSpec.from_rclpy(qos)))

    def add_bag_topic(self, topic: str, msg_type: str, qos: QoSProfile) -> None:
        """Register a topic that only the bag gets (e.g. ``/tf`` where tf2_msgs is not
        installed); write it with :meth:`write_raw`."""
        if self.bag is not None:
            self._guarded(lambda: self.bag.add_topic(topic, msg_type, qos=QosSpec.from_rclpy(qos)))

    def write_message(self, topic: str, msg: Any) -> None:
        """Record ``msg`` on ``topic`` (a registered, fully qualified name) now."""
        if self.bag is not None:
            self._guarded(lambda: self.bag.write_message(topic, msg, log_time_ns=time.time_ns()))

    def write_raw(self, topic: str, data: bytes, publish_time_ns: int | None = None) -> None:
        """Record CDR bytes on ``topic`` now, unchanged."""
        if self.bag is not None:
            self._guarded(lambda: self.bag.write(topic, data, log_time_ns=time.time_ns(),
                                                 publish_time_ns=publish_time_ns or None))

    def _guarded(self, action: Callable[[], None]) -> None:
        """Run a bag operation; after close it is skipped, a failure is logged once (the node
        keeps running without a complete bag rather than dying)."""
        assert self.bag is not None
        if self.bag.closed:
            return
        try:
            action()
        except BagError as err:
            if self.bag.closed:
                return
            with self._lock:
                first, self._failed = not self._failed, True
            if first:
                self._node.get_logger().error(f"recording into {self.bag.path} failed: {err}")

    def _on_rosout(self, data: bytes, info: dict[str, Any]) -> None:
        """Keep the log messages of this node (and its child loggers) only."""
        msg = deserialize_message(data, Log)
        if msg.name == self._logger_name or msg.name.startswith(self._logger_name + "."):
            self.write_raw(self._rosout_topic, data, info.get("source_timestamp"))

    # -- parameters ------------------------------------------------------------------------
    def publish_parameters(self) -> None:
        """Publish (and so record) all parameters of the node as a JSON object."""
        node = self._node
        params = node.get_parameters_by_prefix("")  # "" = every parameter
        values = {name: _plain(params[name].value) for name in sorted(params)}
        self._parameters.publish(String(data=json.dumps(values, allow_nan=False, default=str)))

    def _on_parameters_set(self, _params: list[Parameter]) -> None:
        """After a successful change: a new snapshot."""
        self.publish_parameters()

    # -- lifecycle -------------------------------------------------------------------------
    def flush(self) -> None:
        """Hand everything recorded so far to the OS."""
        if self.bag is not None:
            self._guarded(self.bag.flush)

    def close(self) -> None:
        """Finish the bag (idempotent)."""
        if self.bag is not None:
            try:
                self.bag.close()
            except BagError as err:
                self._node.get_logger().error(f"closing bag {self.bag.path} failed: {err}")


def _plain(value: Any) -> Any:
    """A parameter value as JSON-able Python (arrays to lists, non-finite floats to strings)."""
    if isinstance(value, float):
        return value if value == value and abs(value) != float("inf") else str(value)
    if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
        return [_plain(v) for v in list(value)]
    return value
