"""A rosbag2-compatible MCAP bag recorder for ROS 2 Jazzy nodes, written with the ``mcap`` library.

There is no ``rosbag2`` (C++) inside our nodes, so each node records its own topics into a
normal rosbag2 bag directory that ``ros2 bag info/play``, rosbags and the MCAP tools read::

    bags/planner_20261213T012345_123456/
        metadata.yaml                          # rosbag2 metadata, version 9 (Jazzy)
        planner_20261213T012345_123456_0.mcap  # profile "ros2", chunked, uncompressed

Usage::

    with BagRecorder(new_bag_path("bags", "planner")) as bag:
        bag.add_topic("/joint_trajectory", "trajectory_msgs/msg/JointTrajectory")
        bag.write_message("/joint_trajectory", msg, log_time_ns=time.time_ns())
        bag.write("/joint_trajectory", cdr_bytes, log_time_ns=time.time_ns())

What is written, matching Jazzy's ``rosbag2_storage_mcap`` (checked against its
``mcap_storage.cpp``, ``qos.cpp``, ``yaml.hpp`` and ``local_message_definition_source.cpp``):

* Header: profile ``ros2``; library ``flexarm_ros.recorder (mcap-python/x.y.z)``.
* Schema per type: name ``pkg/msg/Type``, encoding ``ros2msg``, data = the full concatenated
  ``.msg`` definition (see :mod:`flexarm_ros.recorder.msgdefs`).
* Channel per topic: message encoding ``cdr``; metadata ``offered_qos_profiles`` (the YAML
  *string* yaml-cpp emits for the list of QoS profiles, enums as strings) and
  ``topic_type_hash`` (``RIHS01_...``).
* A Metadata record ``rosbag2`` with ``serialized_metadata`` (the bag metadata as YAML), once
  at open and once at close, as rosbag2 does; readers take the last one.
* ``metadata.yaml`` version 9 (:mod:`flexarm_ros.recorder.metadata`: its layout, and why its
  ``offered_qos_profiles`` is a list, not the channel's string).

The ``serialize_message`` trap (investigated with rclpy 7.1 / rmw_fastrtps_cpp 8.4 / Fast CDR 2):
``rclpy.serialization.serialize_message`` returns a buffer as long as the typesupport's
*size estimate*, and that estimate counts the 8-byte alignment padding (0 or 4 bytes) behind
the length of every *empty* ``float64[]``, which the serializer itself skips. So
``JointTrajectoryPoint()`` comes out as 44 bytes for 28 bytes of CDR, ``JointState()`` as 44
for 36, and every trajectory point with empty ``accelerations``/``effort`` adds 4 to 8 surplus
bytes. The surplus bytes, and the alignment padding inside the message, are uninitialised heap
memory (we saw fragments like ``JointTrajectoryP`` in them). rosbags' strict
``deserialize_cdr`` rejects more than 3 surplus bytes ("CDR message size mismatch");
``mcap_ros2``'s decoder ignores them. Therefore :meth:`BagRecorder.write_message` serializes
with rclpy (fast, C), then walks the bytes along the ``.msg`` definition to find where the CDR
data really ends (:meth:`~flexarm_ros.recorder.msgdefs.DefinitionStore.exact_cdr`), cuts there
and zeroes the padding. The result is byte-identical to rosbags' ``serialize_cdr`` of the same
message (the tests check this), without making rosbags a runtime dependency.
:meth:`BagRecorder.write` stores given bytes unchanged.

Robustness. The MCAP is chunked (:attr:`BagRecorder.CHUNK_SIZE`, 256 KiB, no compression,
like rosbag2's default) and written by :class:`~flexarm_ros.recorder.mcapfile.ChunkedMcap`
(the bytes mcap's ``Writer`` writes, as transactions). :meth:`BagRecorder.flush` seals the chunk
in progress, hands it to the OS and replaces ``metadata.yaml`` (a new file renamed over the old,
never a cut one, padded with blank lines to 4 KiB: room for recovery to write the final one
in place on a full disk, :func:`~flexarm_ros.recorder.metadata.replace_file`).
:meth:`BagRecorder.write` flushes by itself after the bag's first message (a disk that fills
early still leaves data), then once :attr:`BagRecorder.FLUSH_INTERVAL_S` has passed since the
last flush. A flush does not fsync: it protects against the process dying, not against power
loss; :meth:`BagRecorder.close` fsyncs. What a killed process (SIGKILL, crash) leaves, what
reads it, and how :func:`~flexarm_ros.recorder.checking.recover_bag` completes it:
:mod:`flexarm_ros.recorder.checking`.

Operations are serialized by one lock. An exception raised *inside* an operation (the
``KeyboardInterrupt`` of Python's default SIGINT handler, in library use) leaves the recorder
consistent: a message is serialized completely before it is added to the open chunk in one step,
and a chunk write that fails is retried whole by the next seal, so every message whose
:meth:`write` returned stays in the bag, and the recorder can go on or be closed.

Storage faults: an ``OSError`` from any write, flush, chunk seal or close (``ENOSPC``,
``EACCES``, ``EIO``) raises :class:`StorageError` and marks the recorder failed: nothing more
is written. :meth:`BagRecorder.abandon` closes the file and finishes the bag in place with
:func:`recover_bag`, which needs no free space for that (it cuts the file after its last
complete record and appends a footer).
"""

from __future__ import annotations

import os
import threading
import time
from contextlib import suppress
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import IO, TYPE_CHECKING, ClassVar, Final, Self

from mcap.writer import LIBRARY_IDENTIFIER

from .checking import CHUNK_SIZE, recover_bag
from .errors import BagError, LostMessagesError, StorageError
from .mcapfile import ChunkedMcap
from .metadata import (
    BagStats,
    QosSpec,
    TopicInfo,
    bag_metadata,
    dump_yaml,
    offered_qos_profiles_yaml,
    serialized_metadata,
    with_room,
    write_atomically,
)
from .msgdefs import DEFAULT_STORE, DefinitionError, DefinitionStore, split_type

if TYPE_CHECKING:
    from types import TracebackType

__all__ = ["BagRecorder", "new_bag_path"]

_UINT64_LIMIT: Final = 2**63  # rosbag2 stores times as int64 nanoseconds


def _check_time(name: str, value: object) -> int:
    """``value`` if it is a valid rosbag2 time (int nanoseconds), else a BagError saying so."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < _UINT64_LIMIT:
        msg = (
            f"{name}={value!r} is invalid; pass integer nanoseconds in [0, 2**63), e.g. "
            "time.time_ns() or node.get_clock().now().nanoseconds"
        )
        raise BagError(msg)
    return value


def _message_type_name(msg: object) -> str:
    """``pkg/msg/Type`` of an rclpy message instance (from its generated module path)."""
    cls = type(msg)
    parts = cls.__module__.split(".")
    if len(parts) < 2 or not hasattr(cls, "get_fields_and_field_types"):
        msg_text = (
            f"{cls.__module__}.{cls.__qualname__} is not a generated ROS 2 message class; "
            "pass an rclpy message (e.g. trajectory_msgs.msg.JointTrajectory()), or CDR bytes "
            "to write()"
        )
        raise BagError(msg_text)
    return f"{parts[0]}/{parts[1]}/{cls.__name__}"


# -- recorder ----------------------------------------------------------------------------------


class BagRecorder:
    """Writes one rosbag2 bag directory with one MCAP file (see the module docstring).

    Thread-safe: writes may come from several executor threads; one lock serializes every
    operation. Use as a context manager, or call :meth:`open` and (in ``finally``)
    :meth:`close`.

    Args:
        directory: The bag directory to create, e.g. ``bags/planner_20261213T012345_000001``
            (see :func:`new_bag_path`). Its parents are created as needed.

    Raises:
        BagError: The directory exists already (a bag is never overwritten).
    """

    #: Chunk size of the MCAP writer in bytes (a chunk is also closed by every flush).
    CHUNK_SIZE: ClassVar[int] = CHUNK_SIZE
    #: write() flushes by itself when this many seconds passed since the last flush.
    FLUSH_INTERVAL_S: ClassVar[float] = 1.0
    #: MCAP header ``library`` string.
    LIBRARY: ClassVar[str] = f"flexarm_ros.recorder ({LIBRARY_IDENTIFIER})"

    def __init__(self, directory: str | Path) -> None:
        """Check the target; nothing is created before :meth:`open`."""
        self.path = Path(directory)
        if not self.path.name or self.path.name in {".", ".."}:
            msg = f"bag directory {str(directory)!r} has no name; pass e.g. bags/planner_<time>"
            raise BagError(msg)
        #: The MCAP file, named like rosbag2 names its first file.
        self.mcap_path = self.path / f"{self.path.name}_0.mcap"
        self.metadata_path = self.path / "metadata.yaml"
        self._check_target()
        self._store: DefinitionStore = DEFAULT_STORE
        self._lock = threading.RLock()
        self._state = "new"  # new -> open -> closed, or open -> failed -> closed (abandon)
        self._file: IO[bytes] | None = None
        self._writer: ChunkedMcap | None = None
        self._schemas: dict[str, int] = {}
        self._stats = BagStats()
        self._last_flush = 0.0
        self._flushed_count = 0  # messages in the bag at the last flush
        #: The storage fault that stopped the recorder, if any.
        self.fault: OSError | None = None

    def __repr__(self) -> str:
        """Show directory and state."""
        return f"BagRecorder({str(self.path)!r}, state={self._state})"

    # -- state -----------------------------------------------------------------------------

    @property
    def is_open(self) -> bool:
        """True between :meth:`open` and :meth:`close` (and not failed)."""
        return self._state == "open"

    @property
    def closed(self) -> bool:
        """True once :meth:`close` (or :meth:`abandon`) has ended the recording."""
        return self._state == "closed"

    @property
    def failed(self) -> bool:
        """True once a storage fault stopped the recorder (see :meth:`abandon`)."""
        return self.fault is not None

    @property
    def message_count(self) -> int:
        """Messages written so far, over all topics."""
        return self._stats.count

    def _check_target(self) -> None:
        if self.path.exists() or self.path.is_symlink():
            kind = "directory" if self.path.is_dir() else "path"
            msg = (
                f"bag {kind} {self.path} exists already; a bag is never overwritten: choose a "
                "new one (new_bag_path() makes a unique name)"
            )
            raise BagError(msg)

    def _require_open(self, action: str) -> ChunkedMcap:
        if self._state == "new":
            msg = (
                f"cannot {action}: bag {self.path} is not open; call open() first or use "
                "'with BagRecorder(...) as bag:'"
            )
            raise BagError(msg)
        if self._state == "failed":
            msg = f"cannot {action}: recording into {self.path} stopped after {self.fault}"
            raise StorageError(msg)
        if self._state == "closed" or self._writer is None:
            msg = (
                f"cannot {action}: bag {self.path} is closed; a bag cannot be reopened, "
                "record into a new BagRecorder(new_bag_path(...))"
            )
            raise BagError(msg)
        return self._writer

    def _storage_fault(self, action: str, err: OSError) -> StorageError:
        """Mark the recorder failed by ``err`` (under the lock) and describe it."""
        self.fault = err
        self._state = "failed"
        msg = f"{action} bag {self.path} failed: {err.strerror or err} (errno {err.errno})"
        return StorageError(msg)

    # -- lifecycle -------------------------------------------------------------------------

    def open(self) -> BagRecorder:
        """Create the directory and the MCAP file, write a provisional ``metadata.yaml``.

        Returns:
            self, so that ``bag = BagRecorder(path).open()`` works.

        Raises:
            BagError: Already opened, the directory appeared meanwhile, or it cannot be
                created.
        """
        with self._lock:
            if self._state != "new":
                msg = (
                    f"bag {self.path} was opened before; open() works once per BagRecorder, "
                    "record into a new BagRecorder(new_bag_path(...))"
                )
                raise BagError(msg)
            self._check_target()
            try:
                self.path.mkdir(parents=True)
                self._file = self.mcap_path.open("xb", buffering=0)
            except FileExistsError:
                msg = (
                    f"bag directory {self.path} was created by someone else meanwhile; choose "
                    "a new one (new_bag_path() makes a unique name)"
                )
                raise BagError(msg) from None
            except OSError as err:
                msg = f"cannot create bag {self.path}: {err}; check the path and permissions"
                raise StorageError(msg) from err
            self._writer = ChunkedMcap(self._file.fileno(), chunk_size=self.CHUNK_SIZE)
            self._state = "open"
            try:
                self._writer.start(profile="ros2", library=self.LIBRARY)
                metadata = bag_metadata(self.mcap_path.name, self._stats)
                self._writer.add_metadata("rosbag2", serialized_metadata(metadata))
            except OSError as err:
                raise self._storage_fault("writing", err) from err
            self._flush_locked()
        return self

    def close(self) -> None:
        """Finish the MCAP (summary, indexes, footer), fsync it, write the final metadata.

        Idempotent; a no-op for a recorder that was never opened or has failed (see
        :meth:`abandon`).

        Raises:
            StorageError: Writing failed (e.g. disk full); then call :meth:`abandon`, which
                finishes in place what reached the disk.
        """
        with self._lock:
            if self._state != "open":
                return
            writer, stream = self._writer, self._file
            assert writer is not None
            assert stream is not None
            try:
                writer.seal()
                metadata = bag_metadata(self.mcap_path.name, self._stats)
                writer.add_metadata("rosbag2", serialized_metadata(metadata))
                writer.finish()
                os.fsync(stream.fileno())
                stream.close()
                write_atomically(self.metadata_path, dump_yaml(metadata), fsync=True)
            except OSError as err:
                raise self._storage_fault("closing", err) from err
            self._writer = self._file = None
            self._state = "closed"

    def abandon(self) -> str:
        """End a recording that cannot go on (after a :class:`StorageError`, or any time):
        close the file without writing through the mcap writer again, then finish the bag in
        place with :func:`recover_bag`. Idempotent.

        Returns:
            One sentence saying what is left on disk (for the node's single error line).
        """
        with self._lock:
            if self._state in ("new", "closed"):
                return f"bag {self.path} is closed"
            stream, self._writer, self._file = self._file, None, None
            self._state = "closed"
            if stream is not None:
                with suppress(OSError, ValueError):
                    stream.close()
            try:
                count = recover_bag(self.path)
            except LostMessagesError as err:
                return str(err)
            except BagError as err:
                return f"the bag is left as it is ({err})"
            return (
                f"{count} messages recorded before the fault are kept in {self.path} "
                "(finished in place)"
            )

    def __enter__(self) -> Self:
        """Open (if not open yet) and return the recorder."""
        if self._state == "new":
            self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc_val: BaseException | None,
        exc_tb: TracebackType | None,
    ) -> None:
        """Close, also when the block raised: the data written so far is kept."""
        if self.failed:
            self.abandon()
        else:
            self.close()

    # -- topics and messages ---------------------------------------------------------------

    def add_topic(self, topic: str, msg_type: str, *, qos: QosSpec | None = None) -> None:
        """Register ``topic`` with type ``pkg/msg/Type`` and the QoS its publisher offers.

        Looks up the full ``.msg`` definition (schema) and the type hash. Calling it again with
        the same type is a no-op (``qos=None`` keeps the registered profile).

        Raises:
            BagError: Bad topic or type name, the definition cannot be found, or the topic is
                registered with another type or another QoS.
            StorageError: Writing failed.
        """
        if not isinstance(topic, str) or not topic.startswith("/") or topic.endswith("/"):
            msg = (
                f"topic {topic!r} is not a fully qualified topic name; use the resolved name "
                "starting with '/', e.g. '/joint_trajectory' (node.resolve_topic_name())"
            )
            raise BagError(msg)
        if qos is not None and not isinstance(qos, QosSpec):
            msg = (
                f"qos must be a QosSpec, got {type(qos).__name__}; for an rclpy QoSProfile "
                "pass QosSpec.from_rclpy(profile)"
            )
            raise BagError(msg)
        if not isinstance(msg_type, str) or msg_type.count("/") != 2:
            msg = (
                f"message type {msg_type!r} for topic {topic} is not of the form "
                "'pkg/msg/Type'; e.g. 'trajectory_msgs/msg/JointTrajectory'"
            )
            raise BagError(msg)
        with self._lock:
            writer = self._require_open(f"add topic {topic}")
            if (known := self._stats.topics.get(topic)) is not None:
                if known.msg_type != msg_type:
                    msg = (
                        f"topic {topic} is registered with type {known.msg_type}, not "
                        f"{msg_type}; one topic has one type in a bag, use another topic name"
                    )
                    raise BagError(msg)
                if qos is not None and qos != known.qos_spec:
                    msg = (
                        f"topic {topic} is registered with QoS {known.qos_spec}, not {qos}; "
                        "register each topic once, with the QoS its publisher uses"
                    )
                    raise BagError(msg)
                return
            try:
                split_type(msg_type)
                definition = self._store.full_text(msg_type)
                type_hash = self._store.type_hash(msg_type)
            except DefinitionError as err:
                msg = f"cannot add topic {topic}: {err}"
                raise BagError(msg) from None
            spec = qos if qos is not None else QosSpec()
            try:
                if (schema_id := self._schemas.get(msg_type)) is None:
                    schema_id = writer.register_schema(
                        name=msg_type,
                        encoding="ros2msg",
                        data=definition.encode("utf-8"),
                    )
                    self._schemas[msg_type] = schema_id
                    writer.seal_if_full()
                channel_id = writer.register_channel(
                    topic=topic,
                    message_encoding="cdr",
                    schema_id=schema_id,
                    metadata={
                        "offered_qos_profiles": offered_qos_profiles_yaml([spec]),
                        "topic_type_hash": type_hash,
                    },
                )
                self._stats.topics[topic] = TopicInfo(
                    name=topic,
                    msg_type=msg_type,
                    qos=[spec.as_dict()],
                    qos_spec=spec,
                    type_hash=type_hash,
                    channel_id=channel_id,
                )
                writer.seal_if_full()
            except OSError as err:
                raise self._storage_fault("writing", err) from err

    def write(
        self,
        topic: str,
        data: bytes,
        *,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """Append one CDR-serialized message (with its 4-byte encapsulation header) to ``topic``.

        Args:
            topic: A topic registered with :meth:`add_topic`.
            data: The serialized message; stored unchanged.
            log_time_ns: Receive/record time in ns (rosbag2's ``recv_timestamp``); it orders
                playback and defines the bag's start and duration.
            publish_time_ns: Send time in ns; defaults to ``log_time_ns``.

        Raises:
            BagError: Bag not open, topic not added, data not CDR bytes, bad times.
            StorageError: Writing failed (the recorder is failed from then on).
        """
        log_time = _check_time("log_time_ns", log_time_ns)
        publish_time = (
            log_time if publish_time_ns is None else _check_time("publish_time_ns", publish_time_ns)
        )
        if not isinstance(data, (bytes, bytearray, memoryview)):
            msg = (
                f"data for {topic} must be CDR bytes, got {type(data).__name__}; for a message "
                "object use write_message()"
            )
            raise BagError(msg)
        head = bytes(data[:4])
        if len(head) < 4 or head[0] != 0 or head[1] not in (0, 1):
            msg = (
                f"data for {topic} is not CDR (it must start with the encapsulation header "
                f"00 01 00 00, got {head.hex(' ')!r}); serialize with "
                "rclpy.serialization.serialize_message() or use write_message()"
            )
            raise BagError(msg)
        with self._lock:
            writer = self._require_open(f"write to {topic}")
            if (info := self._stats.topics.get(topic)) is None:
                msg = (
                    f"topic {topic} was not added to bag {self.path}; call "
                    f"add_topic({topic!r}, 'pkg/msg/Type') before writing to it"
                )
                raise BagError(msg)
            writer.add_message(
                channel_id=info.channel_id,
                log_time=log_time,
                data=bytes(data),
                publish_time=publish_time,
                sequence=info.count,
            )
            self._stats.add(info, log_time)
            try:
                writer.seal_if_full()
            except OSError as err:  # the full chunk could not be written
                raise self._storage_fault("writing", err) from err
            if (not self._flushed_count
                    or time.monotonic() - self._last_flush >= self.FLUSH_INTERVAL_S):
                self._flush_locked()

    def write_message(
        self,
        topic: str,
        msg: object,
        *,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """Serialize an rclpy message exactly (see the module docstring) and :meth:`write` it.

        Raises:
            BagError: As :meth:`write`; also when the message's type is not the topic's type,
                rclpy is not importable, or the type has a ``wstring`` field.
        """
        msg_type = _message_type_name(msg)
        with self._lock:
            self._require_open(f"write to {topic}")
            if (info := self._stats.topics.get(topic)) is None:
                text = (
                    f"topic {topic} was not added to bag {self.path}; call "
                    f"add_topic({topic!r}, {msg_type!r}) before writing to it"
                )
                raise BagError(text)
            if info.msg_type != msg_type:
                text = (
                    f"topic {topic} has type {info.msg_type} but the message is a {msg_type}; "
                    "publish the right type or register another topic"
                )
                raise BagError(text)
        try:
            from rclpy.serialization import serialize_message
        except ImportError as err:
            text = (
                f"write_message() needs rclpy ({err}); source ROS 2 (e.g. 'source "
                "/opt/ros/jazzy/setup.bash') or serialize yourself and call write()"
            )
            raise BagError(text) from None
        raw = serialize_message(msg)
        try:
            data = self._store.exact_cdr(msg_type, raw)
        except DefinitionError as err:
            text = f"cannot write {msg_type} to {topic}: {err}"
            raise BagError(text) from None
        self.write(topic, data, log_time_ns=log_time_ns, publish_time_ns=publish_time_ns)

    def flush(self) -> None:
        """Close the current chunk, hand all bytes to the OS, refresh ``metadata.yaml``.

        After a flush, a killed process loses nothing written before it (see
        :func:`recover_bag`). It does not fsync. A no-op on a closed bag.

        Raises:
            BagError: The bag was never opened. StorageError: writing failed.
        """
        with self._lock:
            if self._state == "closed":
                return
            self._require_open("flush")
            self._flush_locked()

    def _flush_locked(self) -> None:
        assert self._writer is not None
        try:
            self._writer.seal()
            metadata = bag_metadata(self.mcap_path.name, self._stats)
            write_atomically(self.metadata_path, with_room(dump_yaml(metadata)), fsync=False)
        except OSError as err:
            raise self._storage_fault("flushing", err) from err
        self._last_flush = time.monotonic()
        self._flushed_count = self._stats.count


# -- helpers -----------------------------------------------------------------------------------


def new_bag_path(root: str | Path, node_name: str) -> Path:
    """A new bag directory ``root/<node_name>_<UTC YYYYmmddTHHMMSS_ffffff>`` that does not exist.

    If the name is taken (two calls in the same microsecond), the time is advanced by 1 us
    until it is free. The directory is not created (:meth:`BagRecorder.open` does that).

    Raises:
        BagError: ``node_name`` is empty or contains a path separator.
    """
    if not node_name or "/" in node_name or os.sep in node_name or node_name in {".", ".."}:
        msg = f"node_name {node_name!r} is not usable in a directory name; pass e.g. 'planner'"
        raise BagError(msg)
    root = Path(root)
    stamp = datetime.now(UTC)
    while True:
        path = root / f"{node_name}_{stamp.strftime('%Y%m%dT%H%M%S_%f')}"
        if not path.exists():
            return path
        stamp += timedelta(microseconds=1)

