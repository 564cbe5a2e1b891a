"""Records everything a node publishes and receives into one rosbag2 (MCAP) bag per run.

A node creates one :class:`NodeRecorder` and makes its publishers and subscriptions through it:

* :meth:`NodeRecorder.publisher` returns a publisher whose ``publish(msg)`` also writes the
  message to the bag (serialized exactly, with :meth:`BagRecorder.write_message`); asking again
  for the same topic, type and QoS returns the same publisher;
* :meth:`NodeRecorder.subscription` subscribes with ``raw=True`` and checks every sample before
  anything else sees it (:func:`check_sample`): the CDR must walk along the type's definition
  (no truncation, no sequence count beyond the data, NUL-terminated UTF-8 strings, as strict
  readers require) and rclpy must deserialize it. A good sample is written to the bag (its exact
  CDR, publish time = the sender's source timestamp) and handed to the callback. A malformed one
  never reaches the callback and never lands in the typed channel (strict readers would then
  refuse the whole bag): it is counted, logged (the first per topic, then at most once per
  :data:`LOG_PERIOD_S` with the count), published as a JSON rejection on the node's own
  ``~/rejections`` publisher
  (``{"reason", "source": "message", "topic", "type", "bytes", "count", "data"}``, ``data``:
  the first :data:`REPORT_BYTES` bytes in hex) and recorded on the
  bag-only topic ``~/malformed`` (``std_msgs/String``, JSON with the same fields and the first
  :data:`MALFORMED_KEEP_BYTES` bytes in base64);
* the node's own log lines: the node's logger is replaced by one that also writes each line it
  emits as an ``rcl_interfaces/msg/Log`` on ``/rosout`` in the bag (with file, function, line).
  This is exact: only this node's own log calls land in its bag, whatever other processes (or
  a forged sample) put on the ``/rosout`` topic, which the recorder does not subscribe;
* the parameters: the node's parameters as a JSON object (name -> value) on the latched topic
  ``~/parameters`` (``std_msgs/String``), published and recorded at start and again after every
  successful change through the parameter API; a long text (``robot_description``) is written
  once per value, later snapshots refer to it (:func:`merged_parameters` reads them back).

The bag is ``<bag_dir>/<node name>_<UTC time>/`` (:func:`new_bag_path`); ``bag_dir`` "" (also
``-p bag_dir:=`` on the command line, which rcl reads as an empty string) turns recording off.
It is flushed every second (a killed process loses at most the last second, see
:func:`flexarm_ros.recorder.recover_bag`) and closed by :meth:`NodeRecorder.close`, which the
nodes call from ``destroy_node()`` (:mod:`flexarm_ros.nodes.process` does that from the main
thread after the executor stopped, so the bag closes at a record boundary).

Storage faults: when the bag cannot be written (disk full, permission lost, I/O error) the
recorder logs ONE error line, stops recording and finishes what reached the disk in place
(:meth:`BagRecorder.abandon`); the node keeps running, without a bag.

Log times are wall-clock nanoseconds (``time.time_ns()``), also when messages carry sim time.
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy.impl.rcutils_logger as rcutils_logger
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import Log
from rclpy.impl.rcutils_logger import CallerId, RcutilsLogger
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription
from std_msgs.msg import String

from flexarm_ros.nodes import signals
from flexarm_ros.nodes.messages import to_json
from flexarm_ros.nodes.snapshots import INLINE_TEXT_CHARS, unchanged_text
from flexarm_ros.recorder import DEFAULT_STORE, BagError, BagRecorder, QosSpec, new_bag_path
from flexarm_ros.recorder.msgdefs import DefinitionError

FLUSH_PERIOD_S = 1.0
"""How often the bag is flushed to the OS while the node runs."""

LOG_PERIOD_S = 10.0
"""Malformed samples on one topic are logged at most once per this many seconds."""

MALFORMED_KEEP_BYTES = 1024
"""How many bytes of a malformed sample ``~/malformed`` keeps (base64)."""

REPORT_BYTES = 64
"""How many bytes of a malformed sample its rejection quotes (hex, ``data``)."""

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Reliable, transient local, depth 1: late subscribers get the last message ("latched")."""

ROSOUT_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""What rcl's ``/rosout`` publisher offers (reliable, transient local, depth 1000)."""

REJECTIONS_QOS = QoSProfile(depth=10)
"""``~/rejections``: reliable, volatile, depth 10 (as the nodes publish it)."""


def type_name(msg_type: type) -> str:
    """``pkg/msg/Type`` of a generated rclpy message class."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


class MalformedSampleError(ValueError):
    """A received sample is not a valid message of its topic's type; the text says why."""


def check_sample(data: bytes, msg_type: type) -> tuple[bytes, Any]:
    """The exact CDR of a received sample and the rclpy message, or :class:`MalformedSampleError`.

    The bytes must walk along the type's ``.msg`` definition (encapsulation header, every
    length inside the data, strings NUL-terminated UTF-8: what rosbags and mcap_ros2 decode),
    then rclpy must deserialize them. Bytes beyond the message (a sender's padding) are cut and
    alignment padding zeroed, as for the messages the node writes itself.
    """
    try:
        exact = DEFAULT_STORE.exact_cdr(type_name(msg_type), data, strict=True)
    except DefinitionError as err:
        raise MalformedSampleError(str(err)) from None
    try:
        return exact, deserialize_message(exact, msg_type)
    except Exception as err:  # rclpy raises RMWError, UnicodeDecodeError, ...
        text = f"{type_name(msg_type)}: rclpy cannot deserialize it ({type(err).__name__}: {err})"
        raise MalformedSampleError(text) from None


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


class _RecordingLogger(RcutilsLogger):
    """The node's logger: logs as rclpy does, and records each emitted line in the bag."""

    def __init__(self, name: str, sink: Callable[[Log], None]) -> None:
        super().__init__(name)
        self._sink = sink

    def log(self, message: Any, severity: Any, **kwargs: Any) -> bool:
        """Log like :class:`RcutilsLogger`; a line that was emitted is also recorded."""
        name = kwargs.get("name", self.name)
        emitted = super().log(message, severity, **kwargs)
        if emitted:
            caller = CallerId()
            stamp = time.time_ns()
            self._sink(Log(stamp=Time(sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000),
                           level=int(severity), name=name, msg=str(message),
                           file=caller.file_path, function=caller.function_name,
                           line=caller.line_number))
        return emitted

    def get_child(self, name: str) -> _RecordingLogger:
        """A child logger (``<name>.<child>``) that records too."""
        child = super().get_child(name)
        recording = _RecordingLogger(child.name, self._sink)
        recording.logger_sublogger_namepair = child.logger_sublogger_namepair
        child.logger_sublogger_namepair = None  # the recording child owns the sublogger now
        return recording


# the caller of a log line is the node's code, not this module (rclpy skips these files)
rcutils_logger._internal_callers.append(os.path.realpath(__file__))


class NodeRecorder:
    """One bag for one node run; see the module docstring."""

    def __init__(self, node: Node, bag_dir: str | Path) -> None:
        """Open the bag (unless ``bag_dir`` is ""), start the flush timer, the log recording,
        ``~/rejections``, ``~/malformed`` and the ``~/parameters`` snapshots."""
        self._node = node
        self._lock = threading.Lock()
        self._publishers: dict[tuple[str, type, QosSpec], RecordedPublisher] = {}
        self._malformed_counts: dict[str, int] = {}
        self._malformed_logged: dict[str, float] = {}
        self.bag: BagRecorder | None = None
        #: True once a storage fault stopped the recording.
        self.failed = False
        if str(bag_dir):
            signals.startup_is_over()  # from here on a signal must not interrupt a write
            self.bag = BagRecorder(new_bag_path(Path(bag_dir).expanduser(), node.get_name())).open()
        self._flush_timer = node.create_timer(FLUSH_PERIOD_S, self.flush)
        self._rosout_topic = "/rosout"
        self._malformed_topic = node.resolve_topic_name("~/malformed")
        if self.bag is not None:
            self._add_topic(self._rosout_topic, Log, ROSOUT_QOS)
            self._add_topic(self._malformed_topic, String, REJECTIONS_QOS)
            logger = _RecordingLogger(node.get_logger().name, self._record_log)
            node.get_logger = lambda: logger  # the node's (and rclpy's) log calls go through it
        self._texts: dict[str, str] = {}  # long text parameters recorded: name -> sha256
        self._parameters = self.publisher(String, "~/parameters", LATCHED)
        node.add_post_set_parameters_callback(self._on_parameters_set)
        self.publish_parameters()

    @property
    def path(self) -> Path | None:
        """The bag directory, or None when recording is off."""
        return None if self.bag is None else self.bag.path

    @property
    def malformed_counts(self) -> dict[str, int]:
        """Malformed samples received so far, per topic."""
        return dict(self._malformed_counts)

    # -- publishers and subscriptions ------------------------------------------------------
    def publisher(self, msg_type: type, topic: str, qos: QoSProfile) -> RecordedPublisher:
        """A publisher on ``topic`` whose messages are recorded with their offered QoS (the
        same one for the same resolved topic, type and QoS)."""
        key = (self._node.resolve_topic_name(topic), msg_type, QosSpec.from_rclpy(qos))
        if (known := self._publishers.get(key)) is not None:
            return known
        pub = self._node.create_publisher(msg_type, topic, qos)
        self._add_topic(pub.topic_name, msg_type, qos)
        self._publishers[key] = recorded = RecordedPublisher(self, pub)
        return recorded

    def subscription(self, msg_type: type, topic: str, callback: Callable[[Any], None],
                     qos: QoSProfile, *, bag_qos: QoSProfile | None = None,
                     duplicates: DuplicateFilter | None = None, max_bytes: int | None = None,
                     on_oversize: Callable[[int], None] | None = None,
                     **kwargs: Any) -> Subscription:
        """A raw subscription: each sample is checked, recorded, then ``callback(msg)`` runs;
        a malformed sample is rejected instead (see the module docstring).

        ``bag_qos``: the QoS stored for the topic in the bag (what a player should offer;
        default ``qos``). ``duplicates``: a filter shared by several subscriptions of one topic,
        so that a sample received by two of them is recorded and handled once. A sample of more
        than ``max_bytes`` is neither decoded (seconds of
        executor time for tens of MB) nor recorded:
        ``on_oversize(size)`` reports it instead. Other keyword arguments go to
        ``create_subscription`` (e.g. ``event_callbacks``).
        """
        def on_raw(data: bytes, info: dict[str, Any]) -> None:
            """Check, record as received, then hand the message to the node."""
            if duplicates is not None and not duplicates.first(info):
                return
            if max_bytes is not None and len(data) > max_bytes:
                if on_oversize is not None:
                    on_oversize(len(data))
                return
            try:
                exact, msg = check_sample(data, msg_type)
            except MalformedSampleError as err:
                self._reject_sample(sub.topic_name, msg_type, data, info, str(err))
                return
            self.write_raw(sub.topic_name, exact, info.get("source_timestamp"))
            callback(msg)

        sub = self._node.create_subscription(msg_type, topic, on_raw, qos, raw=True, **kwargs)
        self._add_topic(sub.topic_name, msg_type, bag_qos or qos)
        return sub

    def _reject_sample(self, topic: str, msg_type: type, data: bytes, info: dict[str, Any],
                       reason: str) -> None:
        """Count, log (rate-limited), publish on ``~/rejections`` and record a bad sample."""
        with self._lock:
            count = self._malformed_counts.get(topic, 0) + 1
            self._malformed_counts[topic] = count
            now = time.monotonic()
            log_now = now - self._malformed_logged.get(topic, -LOG_PERIOD_S) >= LOG_PERIOD_S
            if log_now:
                self._malformed_logged[topic] = now
        report = {"reason": f"malformed sample on {topic}: {reason}", "source": "message",
                  "topic": topic, "type": type_name(msg_type), "bytes": len(data), "count": count,
                  "data": bytes(data[:REPORT_BYTES]).hex()}
        if log_now:
            self._node.get_logger().warning(
                f"{report['reason']} ({len(data)} bytes; {count} malformed on this topic so "
                f"far; logged at most every {LOG_PERIOD_S:g} s; the callback did not run)")
        self.rejections().publish(String(data=json.dumps(report)))
        if self.bag is not None:
            kept = bytes(data[:MALFORMED_KEEP_BYTES])
            record = dict(report, data_base64=base64.b64encode(kept).decode("ascii"),
                          truncated=len(data) > len(kept),
                          source_timestamp_ns=info.get("source_timestamp"))
            self.write_message(self._malformed_topic, String(data=json.dumps(record)))

    def rejections(self) -> RecordedPublisher:
        """The node's ``~/rejections`` publisher (whatever QoS the node made it with), or a new
        one with :data:`REJECTIONS_QOS` if the node has none."""
        topic = self._node.resolve_topic_name("~/rejections")
        for (name, msg_type, _qos), pub in list(self._publishers.items()):
            if name == topic and msg_type is String:
                return pub
        return self.publisher(String, "~/rejections", REJECTIONS_QOS)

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

    def _record_log(self, msg: Log) -> None:
        """Record one of the node's own log lines on ``/rosout``."""
        self.write_message(self._rosout_topic, msg)

    def _guarded(self, action: Callable[[], None]) -> None:
        """Run a bag operation. After close or a fault it is skipped; a storage fault
        (:class:`~flexarm_ros.recorder.StorageError`) stops the recording with one error line
        and finishes the bag in place; other recorder errors are logged once per kind."""
        bag = self.bag
        assert bag is not None
        if not bag.is_open:
            return
        try:
            action()
        except BagError as err:
            if not bag.is_open and not bag.failed:
                return  # closed meanwhile by another thread
            if bag.failed:
                with self._lock:
                    first, self.failed = not self.failed, True
                if first:
                    self._node.get_logger().error(
                        f"recording stopped: {err}; {bag.abandon()}; the node keeps running "
                        "without a bag")
                return
            self._node.get_logger().error(f"recording into {bag.path}: {err}", once=True)

    # -- parameters ------------------------------------------------------------------------
    def publish_parameters(self) -> None:
        """Publish (and so record) all parameters of the node as a JSON object; a long text
        (a ``robot_description``) once per value (:func:`unchanged_text`)."""
        node = self._node
        params = node.get_parameters_by_prefix("")  # "" = every parameter
        values = {name: params[name].value for name in sorted(params)}
        for name, value in values.items():
            if isinstance(value, str) and len(value) > INLINE_TEXT_CHARS:
                digest = hashlib.sha256(value.encode("utf-8", "surrogatepass")).hexdigest()
                if self._texts.get(name) == digest:
                    values[name] = unchanged_text(digest, len(value))
                self._texts[name] = digest
        self._parameters.publish(String(data=to_json(values)))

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
        if self.bag is not None and self.bag.is_open:
            try:
                self.bag.close()
            except BagError as err:
                self._node.get_logger().error(f"closing bag {self.bag.path} failed: {err}; "
                                              f"{self.bag.abandon()}")

