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
* ``metadata.yaml`` version 9. Note: in version 9, ``offered_qos_profiles`` in
  ``metadata.yaml`` is a YAML *list* of profile maps, not a string (rosbag2's ``yaml.hpp``
  encodes it as a sequence for ``version >= 9`` and refuses a string when decoding it); only the
  MCAP channel metadata carries the string form.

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
like rosbag2's default). :meth:`BagRecorder.flush` closes the chunk in progress (mcap's
``Writer.flush`` can finish a partial chunk), hands all bytes to the OS and refreshes
``metadata.yaml``; :meth:`BagRecorder.write` does that by itself once
:attr:`BagRecorder.FLUSH_INTERVAL_S` has passed since the last flush. A flush does not fsync:
it protects against the process dying, not against power loss; :meth:`BagRecorder.close`
fsyncs. A killed process (SIGKILL, crash) leaves an ``.mcap`` that holds everything up to the
last flush as complete records (plus perhaps a later 256 KiB chunk, or a cut-off record at the
end), but no summary and no footer, and a ``metadata.yaml`` with the counts of the last flush.
What reads that:

* mcap's ``NonSeekingReader`` / ``StreamReader`` (linear read): every flushed message, then an
  exception (``mcap.exceptions.EndOfFile`` when the file ends where a flush ended; catch it).
* mcap's ``SeekingReader`` (``make_reader`` on a file, ``mcap_ros2.reader.read_ros2_messages``)
  and ``rosbags.rosbag2.Reader``: nothing; both need the footer ("File end magic is invalid").
* rosbag2 itself reads MCAPs without summary by a fallback linear scan (untested here).
* :func:`recover_bag` rewrites such a file into a complete one plus a final ``metadata.yaml``,
  after which every reader above reads it.

Operations are serialized by one lock, so a record is always complete in its chunk before
another operation (or ``close``) starts. What no recorder survives is an exception raised
*inside* one of its operations by someone else (``KeyboardInterrupt`` from Python's default
SIGINT handler landing in the middle of mcap's ``add_message``: the half record would be sealed
into the next chunk with a valid CRC). The nodes therefore never let a signal raise once a bag
is open (:mod:`flexarm_ros.nodes.process`: the handler only asks the executor to stop, and the
bag is closed from the main thread after the spin), and :func:`recover_bag` parses every record
inside every chunk, so such a broken record is found even in a chunk whose CRC is valid.

Storage faults: an ``OSError`` from any write, flush, chunk seal or close (``ENOSPC``,
``EACCES``, ``EIO``) raises :class:`StorageError` and marks the recorder failed: nothing more
goes through the mcap writer, whose state is then unknown. :meth:`BagRecorder.abandon` closes
the file and finishes the bag in place with :func:`recover_bag`, which needs no free space for
that (it cuts the file after its last complete record and appends a footer).
"""

from __future__ import annotations

import mmap
import os
import struct
import threading
import time
import zlib
from collections.abc import Sequence
from contextlib import suppress
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, ClassVar, Final, Self

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Header, Message, Metadata, Schema
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from .msgdefs import DEFAULT_STORE, DefinitionError, DefinitionStore, split_type

if TYPE_CHECKING:
    from types import TracebackType

__all__ = [
    "BagError",
    "BagRecorder",
    "QosSpec",
    "StorageError",
    "new_bag_path",
    "recover_bag",
]

#: rosbag2 metadata format written (Jazzy).
METADATA_VERSION: Final = 9
#: ``rmw_time_t`` of RMW_DURATION_INFINITE, as Jazzy records "no deadline/lifespan/lease".
INFINITE: Final = (9223372036, 854775807)
#: rosbag2's "no messages yet" starting time (INT64_MAX nanoseconds).
NO_START: Final = 2**63 - 1
_UINT64_LIMIT: Final = 2**63  # rosbag2 stores times as int64 nanoseconds


class BagError(Exception):
    """Raised for every recorder misuse or failure; the message names the problem and the fix."""


class StorageError(BagError):
    """Writing the bag failed in the file system (disk full, permission, I/O error)."""


# -- QoS ---------------------------------------------------------------------------------------

_HISTORY = ("keep_last", "keep_all", "system_default", "unknown")
_RELIABILITY = ("reliable", "best_effort", "system_default", "best_available", "unknown")
_DURABILITY = ("volatile", "transient_local", "system_default", "best_available", "unknown")
_LIVELINESS = ("automatic", "manual_by_topic", "system_default", "best_available", "unknown")


@dataclass(frozen=True)
class QosSpec:
    """The QoS a topic's publisher offers, as rosbag2 records it (policy names as in rmw).

    The defaults are rclpy's default publisher profile (``QoSProfile(depth=10)``) as a Fast DDS
    DataWriter reports it: keep_last 10, reliable, volatile, automatic liveliness, infinite
    deadline/lifespan/lease. Durations are ``(sec, nsec)`` pairs.
    """

    history: str = "keep_last"
    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline: tuple[int, int] = INFINITE
    lifespan: tuple[int, int] = INFINITE
    liveliness: str = "automatic"
    liveliness_lease_duration: tuple[int, int] = INFINITE
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self) -> None:
        """Reject values rosbag2 could not read back."""
        for name, allowed in (
            ("history", _HISTORY),
            ("reliability", _RELIABILITY),
            ("durability", _DURABILITY),
            ("liveliness", _LIVELINESS),
        ):
            if getattr(self, name) not in allowed:
                msg = f"QosSpec.{name}={getattr(self, name)!r} is invalid; use one of {allowed}"
                raise BagError(msg)
        if isinstance(self.depth, bool) or not isinstance(self.depth, int) or self.depth < 0:
            msg = f"QosSpec.depth={self.depth!r} is invalid; use an int >= 0"
            raise BagError(msg)
        for name in ("deadline", "lifespan", "liveliness_lease_duration"):
            value = getattr(self, name)
            if (
                not isinstance(value, tuple)
                or len(value) != 2
                or not all(isinstance(v, int) and v >= 0 for v in value)
            ):
                msg = f"QosSpec.{name}={value!r} is invalid; use a (sec, nsec) pair of ints >= 0"
                raise BagError(msg)

    @classmethod
    def from_rclpy(cls, profile: Any) -> QosSpec:
        """Convert an ``rclpy.qos.QoSProfile`` to what its publisher offers on the graph.

        ``SYSTEM_DEFAULT`` policies become the DDS DataWriter defaults (keep_last, reliable,
        volatile, automatic) and zero (= unspecified) durations become infinite: that is what
        rosbag2 would record from ``ros2 topic info -v`` for such a publisher.
        """

        def policy(value: Any, default: str) -> str:
            name = str(getattr(value, "name", value)).lower()
            return default if name == "system_default" else name

        def duration(value: Any) -> tuple[int, int]:
            nanoseconds = int(getattr(value, "nanoseconds", value))
            if nanoseconds <= 0:
                return INFINITE
            return divmod(nanoseconds, 1_000_000_000)

        return cls(
            history=policy(profile.history, "keep_last"),
            depth=int(profile.depth),
            reliability=policy(profile.reliability, "reliable"),
            durability=policy(profile.durability, "volatile"),
            deadline=duration(profile.deadline),
            lifespan=duration(profile.lifespan),
            liveliness=policy(profile.liveliness, "automatic"),
            liveliness_lease_duration=duration(profile.liveliness_lease_duration),
            avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
        )

    def as_dict(self) -> dict[str, Any]:
        """The profile as the map rosbag2 writes (key order as in its ``qos.cpp``)."""
        return {
            "history": self.history,
            "depth": self.depth,
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": {"sec": self.deadline[0], "nsec": self.deadline[1]},
            "lifespan": {"sec": self.lifespan[0], "nsec": self.lifespan[1]},
            "liveliness": self.liveliness,
            "liveliness_lease_duration": {
                "sec": self.liveliness_lease_duration[0],
                "nsec": self.liveliness_lease_duration[1],
            },
            "avoid_ros_namespace_conventions": self.avoid_ros_namespace_conventions,
        }


def offered_qos_profiles_yaml(profiles: Sequence[QosSpec]) -> str:
    """The ``offered_qos_profiles`` string of MCAP channel metadata, as yaml-cpp dumps it."""
    if not profiles:
        return "[]"
    lines: list[str] = []
    for qos in profiles:
        item: list[str] = []
        for key, value in qos.as_dict().items():
            if isinstance(value, dict):
                item.append(f"{key}:")
                item += [f"  {k}: {v}" for k, v in value.items()]
            elif isinstance(value, bool):
                item.append(f"{key}: {'true' if value else 'false'}")
            else:
                item.append(f"{key}: {value}")
        lines += [("- " if i == 0 else "  ") + line for i, line in enumerate(item)]
    return "\n".join(lines)


# -- metadata ----------------------------------------------------------------------------------


@dataclass
class _Topic:
    """What the recorder tracks per topic."""

    name: str
    msg_type: str
    qos: list[dict[str, Any]]
    qos_spec: QosSpec | None
    type_hash: str
    channel_id: int
    count: int = 0


@dataclass
class _Stats:
    """Message count and log-time range over all topics."""

    start_ns: int = NO_START
    end_ns: int = 0
    topics: dict[str, _Topic] = field(default_factory=dict)

    @property
    def count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def add(self, topic: _Topic, log_time_ns: int) -> None:
        topic.count += 1
        self.start_ns = min(self.start_ns, log_time_ns)
        self.end_ns = max(self.end_ns, log_time_ns)


def _ros_distro() -> str:
    return os.environ.get("ROS_DISTRO") or "jazzy"


def _bag_metadata(file_name: str, stats: _Stats) -> dict[str, Any]:
    """The ``metadata.yaml`` content, laid out exactly as rosbag2 Jazzy writes it."""
    count = stats.count
    start = stats.start_ns if count else NO_START
    duration = stats.end_ns - stats.start_ns if count else 0
    return {
        "rosbag2_bagfile_information": {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": topic.name,
                        "type": topic.msg_type,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": topic.qos,
                        "type_description_hash": topic.type_hash,
                    },
                    "message_count": topic.count,
                }
                for topic in stats.topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [file_name],
            "files": [
                {
                    "path": file_name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": count,
                },
            ],
            "custom_data": None,
            "ros_distro": _ros_distro(),
        },
    }


class _YamlCppStyleDumper(yaml.SafeDumper):
    """Dump YAML the way yaml-cpp does for rosbag2: indented lists, ``~``, ``""``."""

    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        """Indent list items below their key, as yaml-cpp does."""
        super().increase_indent(flow, False)


def _represent_none(dumper: yaml.SafeDumper, _: None) -> yaml.ScalarNode:
    return dumper.represent_scalar("tag:yaml.org,2002:null", "~")


def _represent_str(dumper: yaml.SafeDumper, value: str) -> yaml.ScalarNode:
    style = '"' if value == "" or "\n" in value else None
    return dumper.represent_scalar("tag:yaml.org,2002:str", value, style=style)


_YamlCppStyleDumper.add_representer(type(None), _represent_none)
_YamlCppStyleDumper.add_representer(str, _represent_str)


def _dump_yaml(data: dict[str, Any]) -> str:
    return yaml.dump(
        data,
        Dumper=_YamlCppStyleDumper,
        sort_keys=False,
        default_flow_style=False,
        allow_unicode=True,
        width=1_000_000,
    )


def _serialized_metadata(metadata: dict[str, Any]) -> dict[str, str]:
    """The key/values of the MCAP ``rosbag2`` Metadata record for ``metadata``."""
    return {"serialized_metadata": _dump_yaml(metadata["rosbag2_bagfile_information"]).rstrip()}


def _write_atomically(path: Path, text: str, *, fsync: bool) -> None:
    """Replace ``path`` by ``text`` so that readers see either the old or the new file."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        with tmp.open("w", encoding="utf-8") as out:
            out.write(text)
            out.flush()
            if fsync:
                os.fsync(out.fileno())
        tmp.replace(path)
    except BaseException:
        with suppress(OSError):
            tmp.unlink()
        raise


def _write_in_place(path: Path, text: str) -> None:
    """Overwrite ``path`` with ``text`` in its own blocks (no second file: works on a full disk
    when the new text is not longer than the old)."""
    data = text.encode("utf-8")
    with path.open("r+b" if path.exists() else "wb") as out:
        out.write(data)
        out.truncate(len(data))
        out.flush()
        os.fsync(out.fileno())


def _check_time(name: str, value: object) -> int:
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
    CHUNK_SIZE: ClassVar[int] = 256 * 1024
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
        self._writer: Writer | None = None
        self._schemas: dict[str, int] = {}
        self._stats = _Stats()
        self._last_flush = 0.0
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

    @property
    def topics(self) -> dict[str, str]:
        """Registered topics: name -> ``pkg/msg/Type``."""
        return {name: t.msg_type for name, t in self._stats.topics.items()}

    def _check_target(self) -> None:
        if self.path.exists() or self.path.is_symlink():
            kind = "directory" if self.path.is_dir() else "path"
            msg = (
                f"bag {kind} {self.path} exists already; a bag is never overwritten: choose a "
                "new one (new_bag_path() makes a unique name)"
            )
            raise BagError(msg)

    def _require_open(self, action: str) -> Writer:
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
                self._file = self.mcap_path.open("xb")
            except FileExistsError:
                msg = (
                    f"bag directory {self.path} was created by someone else meanwhile; choose "
                    "a new one (new_bag_path() makes a unique name)"
                )
                raise BagError(msg) from None
            except OSError as err:
                msg = f"cannot create bag {self.path}: {err}; check the path and permissions"
                raise StorageError(msg) from err
            self._writer = Writer(
                self._file,
                chunk_size=self.CHUNK_SIZE,
                compression=CompressionType.NONE,
            )
            self._state = "open"
            try:
                self._writer.start(profile="ros2", library=self.LIBRARY)
                metadata = _bag_metadata(self.mcap_path.name, self._stats)
                self._writer.add_metadata("rosbag2", _serialized_metadata(metadata))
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
                writer.flush()
                metadata = _bag_metadata(self.mcap_path.name, self._stats)
                writer.add_metadata("rosbag2", _serialized_metadata(metadata))
                writer.finish()
                stream.flush()
                os.fsync(stream.fileno())
                stream.close()
                _write_atomically(self.metadata_path, _dump_yaml(metadata), fsync=True)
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
                    stream.close()  # may flush a partial record: recover_bag cuts it off
            try:
                count = recover_bag(self.path)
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
                channel_id = writer.register_channel(
                    topic=topic,
                    message_encoding="cdr",
                    schema_id=schema_id,
                    metadata={
                        "offered_qos_profiles": offered_qos_profiles_yaml([spec]),
                        "topic_type_hash": type_hash,
                    },
                )
            except OSError as err:
                raise self._storage_fault("writing", err) from err
            self._stats.topics[topic] = _Topic(
                name=topic,
                msg_type=msg_type,
                qos=[spec.as_dict()],
                qos_spec=spec,
                type_hash=type_hash,
                channel_id=channel_id,
            )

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
            try:
                writer.add_message(
                    channel_id=info.channel_id,
                    log_time=log_time,
                    data=bytes(data),
                    publish_time=publish_time,
                    sequence=info.count,
                )
            except OSError as err:  # a full chunk was sealed and its write failed
                raise self._storage_fault("writing", err) from err
            self._stats.add(info, log_time)
            if time.monotonic() - self._last_flush >= self.FLUSH_INTERVAL_S:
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
            self._writer.flush()
            metadata = _bag_metadata(self.mcap_path.name, self._stats)
            _write_atomically(self.metadata_path, _dump_yaml(metadata), fsync=False)
        except OSError as err:
            raise self._storage_fault("flushing", err) from err
        self._last_flush = time.monotonic()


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


# -- checking and recovering a bag ------------------------------------------------------------

_MAGIC: Final = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_METADATA, _OP_DATA_END = 0x0C, 0x0F
_RECORD_HEAD: Final = struct.Struct("<BQ")  # opcode, length
_MESSAGE_HEAD: Final = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD: Final = struct.Struct("<QQQI")  # start time, end time, uncompressed size, crc


class _DefectError(Exception):
    """Where and why an MCAP stops being valid; ``good``: the valid records of a broken
    chunk that came before its defect."""

    def __init__(self, text: str, good: list[Any] | None = None) -> None:
        super().__init__(text)
        self.good = good or []


@dataclass
class BagCheck:
    """The valid prefix of an MCAP file, record by record.

    ``records``: the data-section records in order (Header, Schema, Channel, Message, Metadata;
    messages from inside chunks); ``end``: the offset just after the last valid record (before
    the first defect); ``defect``: why the scan stopped early (``None`` when the file ended with
    a valid footer); ``complete``: a valid footer was reached and nothing was wrong before it.
    """

    records: list[Any] = field(default_factory=list)
    end: int = 0
    defect: str | None = None
    complete: bool = False
    chunks: int = 0


def _read_string(body: memoryview, pos: int) -> tuple[str, int]:
    (length,) = struct.unpack_from("<I", body, pos)
    end = pos + 4 + length
    if end > len(body):
        raise _DefectError("a string runs past the end of its record")
    return bytes(body[pos + 4:end]).decode("utf-8"), end


def _read_map(body: memoryview, pos: int) -> tuple[dict[str, str], int]:
    (length,) = struct.unpack_from("<I", body, pos)
    end = pos + 4 + length
    if end > len(body):
        raise _DefectError("a map runs past the end of its record")
    out: dict[str, str] = {}
    pos += 4
    while pos < end:
        key, pos = _read_string(body, pos)
        out[key], pos = _read_string(body, pos)
    if pos != end:
        raise _DefectError("a map's entries do not fill it")
    return out, end


def _parse_record(op: int, body: memoryview, channels: dict[int, Channel],
                  schemas: set[int]) -> Any:
    """One data record, checked field by field (``None`` for records that are only skipped)."""
    try:
        if op == _OP_MESSAGE:
            if len(body) < _MESSAGE_HEAD.size:
                raise _DefectError(f"a message record of {len(body)} bytes is shorter than its header")
            channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(body, 0)
            if channel_id not in channels:
                raise _DefectError(f"a message refers to channel {channel_id}, never defined")
            return Message(channel_id=channel_id, sequence=sequence, log_time=log_time,
                           publish_time=publish_time, data=bytes(body[_MESSAGE_HEAD.size:]))
        if op == _OP_SCHEMA:
            (schema_id,) = struct.unpack_from("<H", body, 0)
            name, pos = _read_string(body, 2)
            encoding, pos = _read_string(body, pos)
            (length,) = struct.unpack_from("<I", body, pos)
            if pos + 4 + length != len(body):
                raise _DefectError(f"schema {name!r} does not fill its record")
            schemas.add(schema_id)
            return Schema(id=schema_id, name=name, encoding=encoding,
                          data=bytes(body[pos + 4:]))
        if op == _OP_CHANNEL:
            channel_id, schema_id = struct.unpack_from("<HH", body, 0)
            topic, pos = _read_string(body, 4)
            encoding, pos = _read_string(body, pos)
            metadata, pos = _read_map(body, pos)
            if pos != len(body):
                raise _DefectError(f"channel {topic!r} does not fill its record")
            if schema_id and schema_id not in schemas:
                raise _DefectError(f"channel {topic!r} refers to schema {schema_id}, never defined")
            channel = Channel(id=channel_id, schema_id=schema_id, topic=topic,
                              message_encoding=encoding, metadata=metadata)
            channels[channel_id] = channel
            return channel
        if op == _OP_METADATA:
            name, pos = _read_string(body, 0)
            metadata, pos = _read_map(body, pos)
            return Metadata(name=name, metadata=metadata)
    except (struct.error, UnicodeDecodeError) as err:
        raise _DefectError(f"a record (opcode {op:#04x}) is malformed ({err})") from None
    return None


def _scan_mcap(data: memoryview) -> BagCheck:
    """Check an MCAP file record by record, and every record inside every chunk."""
    scan = BagCheck()
    channels: dict[int, Channel] = {}
    schemas: set[int] = set()
    if bytes(data[:8]) != _MAGIC:
        scan.defect = "the file does not start with the MCAP magic"
        return scan
    pos = scan.end = 8
    started = False
    while True:
        if pos + _RECORD_HEAD.size > len(data):
            scan.defect = f"the file ends at byte {len(data)} without a footer"
            return scan
        op, length = _RECORD_HEAD.unpack_from(data, pos)
        body_start = pos + _RECORD_HEAD.size
        if body_start + length > len(data):
            scan.defect = f"the record at byte {pos} (opcode {op:#04x}) is cut off"
            return scan
        body = data[body_start:body_start + length]
        try:
            if not started and op != _OP_HEADER:
                raise _DefectError("the first record is not a header")
            if op == _OP_HEADER:
                profile, at = _read_string(body, 0)
                library, _ = _read_string(body, at)
                scan.records.append(Header(profile=profile, library=library))
                started = True
            elif op == _OP_CHUNK:
                scan.records += _scan_chunk(body, pos, channels, schemas)
                scan.chunks += 1
            elif op in (_OP_DATA_END, _OP_FOOTER):
                break  # the summary after DataEnd is rebuilt, not trusted
            else:
                record = _parse_record(op, body, channels, schemas)
                if record is not None:
                    scan.records.append(record)
        except _DefectError as err:
            scan.records += err.good  # a rewrite keeps them; finishing in place cuts before
            scan.defect = f"{err} (record at byte {pos})"
            return scan
        except struct.error as err:
            scan.defect = f"{err} (record at byte {pos})"
            return scan
        pos = scan.end = body_start + length
    scan.complete = _footer_is_valid(data)
    if not scan.complete:
        scan.defect = "the summary or footer is damaged"
    return scan


def _scan_chunk(body: memoryview, offset: int, channels: dict[int, Channel],
                schemas: set[int]) -> list[Any]:
    """The records of the chunk at ``offset``: CRC checked, then parsed one by one."""
    start, end, size, crc = _CHUNK_HEAD.unpack_from(body, 0)
    compression, pos = _read_string(body, _CHUNK_HEAD.size)
    (records_length,) = struct.unpack_from("<Q", body, pos)
    records = body[pos + 8:pos + 8 + records_length]
    if pos + 8 + records_length != len(body):
        raise _DefectError(f"chunk at byte {offset}: its records do not fill it")
    if compression:
        raise _DefectError(f"chunk at byte {offset} is compressed ({compression}), which the "
                      "recorder never writes")
    if size != len(records):
        raise _DefectError(f"chunk at byte {offset}: {len(records)} bytes of records, header says {size}")
    if crc and zlib.crc32(records) != crc:
        raise _DefectError(f"chunk at byte {offset}: CRC mismatch (its data was altered)")
    out: list[Any] = []
    at = 0
    while at < len(records):
        if at + _RECORD_HEAD.size > len(records):
            raise _DefectError(f"chunk at byte {offset} ends inside a record header", out)
        op, length = _RECORD_HEAD.unpack_from(records, at)
        if op not in (_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE):
            raise _DefectError(f"chunk at byte {offset} holds a record with opcode {op:#04x} at "
                               f"{at}, which a chunk cannot hold (a half-written record?)", out)
        body_start = at + _RECORD_HEAD.size
        if body_start + length > len(records):
            raise _DefectError(f"chunk at byte {offset}: the record at {at} runs past the chunk "
                               "(a half-written record)", out)
        try:
            out.append(_parse_record(op, records[body_start:body_start + length], channels,
                                     schemas))
        except _DefectError as err:
            raise _DefectError(f"chunk at byte {offset}: {err}", out) from None
        at = body_start + length
    return out


def _footer_is_valid(data: memoryview) -> bool:
    """The file ends with a footer whose summary mcap's own reader accepts."""
    import io

    try:
        summary = make_reader(io.BytesIO(bytes(data))).get_summary()
    except (McapError, ValueError, struct.error, EOFError):
        return False
    return summary is not None and summary.statistics is not None


def check_bag(directory: str | Path) -> BagCheck:
    """Parse every record of the bag's MCAP (see :func:`recover_bag`); nothing is changed."""
    source = _single_mcap(Path(directory))
    with source.open("rb") as infile:
        size = os.fstat(infile.fileno()).st_size
        if size == 0:
            return BagCheck(defect="the file is empty")
        with mmap.mmap(infile.fileno(), 0, access=mmap.ACCESS_READ) as mapped:
            view = memoryview(mapped)
            try:
                return _scan_mcap(view)
            finally:
                view.release()


def _single_mcap(path: Path) -> Path:
    files = sorted(path.glob("*.mcap"))
    if len(files) != 1:
        msg = (
            f"recover_bag({str(path)!r}) expects exactly one .mcap file in the directory, "
            f"found {len(files)}; pass the bag directory the recorder created"
        )
        raise BagError(msg)
    return files[0]


def recover_bag(directory: str | Path) -> int:
    """Finish (or repair) a bag whose recording did not end with :meth:`BagRecorder.close`.

    Every record of the MCAP is parsed, and every record inside every chunk (after checking
    the chunk's CRC), so a half-written record is found even inside a chunk with a valid CRC.
    A bag that is complete and valid is left unchanged. Otherwise everything before the first
    defect is kept:

    * rewritten as a complete MCAP (summary, indexes, footer) in place of the old file, plus a
      final ``metadata.yaml``, when the disk has room for the copy;
    * else (disk full) finished in place: the file is cut after its last valid record (which
      frees space) and a DataEnd and a footer without summary are appended (readers then scan
      the file linearly: mcap's readers, mcap_ros2 and rosbags do); ``metadata.yaml`` is
      rewritten in its own blocks.

    No temporary file is left behind. Only call it when the recording process is gone.

    Returns:
        The number of messages in the bag afterwards.

    Raises:
        BagError: No single ``.mcap`` file in the directory, no valid MCAP header, or the
            bag could be finished neither way (the message says why).
    """
    path = Path(directory)
    source = _single_mcap(path)
    scan = check_bag(path)
    messages = [r for r in scan.records if isinstance(r, Message)]
    if scan.complete:
        return len(messages)
    if not scan.records or not isinstance(scan.records[0], Header):
        msg = f"{source} has no MCAP header; it is empty or not a bag file ({scan.defect})"
        raise BagError(msg)
    stats, metadata = _recovered_metadata(source.name, scan.records)
    tmp = source.with_name(source.name + ".tmp")
    try:
        _rewrite(tmp, scan.records, stats, metadata)
        tmp.replace(source)
        _write_atomically(path / "metadata.yaml", _dump_yaml(metadata), fsync=True)
        return stats.count
    except OSError as err:
        with suppress(OSError):
            tmp.unlink()
        copy_error = err
    try:
        _finish_in_place(source, scan.end)
        _write_in_place(path / "metadata.yaml", _dump_yaml(metadata))
    except OSError as err:
        msg = (
            f"cannot recover {path}: a rewritten copy failed ({copy_error.strerror}) and "
            f"finishing the file in place failed too ({err.strerror}); free some space (a few "
            "kB are enough) and run recover_bag again"
        )
        raise BagError(msg) from err
    return stats.count


def _recovered_metadata(file_name: str, records: list[Any]) -> tuple[_Stats, dict[str, Any]]:
    """Statistics and ``metadata.yaml`` content of the valid records."""
    stats = _Stats()
    schema_names: dict[int, str] = {}
    channel_topics: dict[int, _Topic] = {}
    for record in records:
        if isinstance(record, Schema):
            schema_names[record.id] = record.name
        elif isinstance(record, Channel) and record.id not in channel_topics:
            qos_text = record.metadata.get("offered_qos_profiles", "")
            try:
                qos = yaml.safe_load(qos_text) if qos_text else []
            except yaml.YAMLError:
                qos = []
            topic = _Topic(
                name=record.topic,
                msg_type=schema_names.get(record.schema_id, ""),
                qos=qos if isinstance(qos, list) else [],
                qos_spec=None,
                type_hash=record.metadata.get("topic_type_hash", ""),
                channel_id=record.id,
            )
            channel_topics[record.id] = topic
            stats.topics.setdefault(record.topic, topic)
        elif isinstance(record, Message):
            stats.add(channel_topics[record.channel_id], record.log_time)
    return stats, _bag_metadata(file_name, stats)


def _rewrite(target: Path, records: list[Any], stats: _Stats, metadata: dict[str, Any]) -> None:
    """Write ``records`` as a complete MCAP into ``target``."""
    schema_map: dict[int, int] = {}
    channel_map: dict[int, int] = {}
    with target.open("wb") as outfile:
        writer = Writer(outfile, chunk_size=BagRecorder.CHUNK_SIZE,
                        compression=CompressionType.NONE)
        for record in records:
            if isinstance(record, Header):
                writer.start(profile=record.profile, library=record.library)
            elif isinstance(record, Schema) and record.id not in schema_map:
                schema_map[record.id] = writer.register_schema(record.name, record.encoding,
                                                               record.data)
            elif isinstance(record, Channel) and record.id not in channel_map:
                channel_map[record.id] = writer.register_channel(
                    record.topic, record.message_encoding, schema_map.get(record.schema_id, 0),
                    dict(record.metadata))
            elif isinstance(record, Message):
                writer.add_message(channel_map[record.channel_id], record.log_time, record.data,
                                   record.publish_time, record.sequence)
            elif isinstance(record, Metadata) and record.name != "rosbag2":
                writer.add_metadata(record.name, dict(record.metadata))
        writer.add_metadata("rosbag2", _serialized_metadata(metadata))
        writer.finish()
        outfile.flush()
        os.fsync(outfile.fileno())


def _finish_in_place(source: Path, end: int) -> None:
    """Cut ``source`` after its last valid record and append DataEnd + footer (no summary)."""
    tail = bytearray()
    for op, body in ((_OP_DATA_END, struct.pack("<I", 0)),
                     (_OP_FOOTER, struct.pack("<QQI", 0, 0, 0))):
        tail += _RECORD_HEAD.pack(op, len(body)) + body
    tail += _MAGIC
    with source.open("r+b") as out:
        out.truncate(end)
        out.seek(end)
        out.write(bytes(tail))
        out.flush()
        os.fsync(out.fileno())
