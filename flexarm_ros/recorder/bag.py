"""A rosbag2-compatible MCAP bag recorder for ROS 2 Jazzy nodes, written with the ``mcap`` library.

There is no ``rosbag2`` (C++) inside our nodes, so each node records its own topics into a
normal rosbag2 bag directory that ``ros2 bag info/play``, rosbags and the MCAP tools read::

    bags/planner_20261213T012345_123456/
        metadata.yaml                          # rosbag2 metadata, version 9 (Jazzy)
        planner_20261213T012345_123456_0.mcap  # profile "ros2", chunked, uncompressed

Usage::

    with BagRecorder(new_bag_path("bags", "planner")) as bag:
        close_on_signals(bag)  # best before rclpy.init(), see close_on_signals()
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

SIGINT/SIGTERM: :func:`close_on_signals` installs handlers that close the bag, then pass the
signal on to the previous handler (so Ctrl-C still raises ``KeyboardInterrupt``, a default
SIGTERM still ends the process with that signal). The nodes also call ``close()`` in
``finally``; ``close()`` is idempotent.
"""

from __future__ import annotations

import atexit
import os
import shutil
import signal
import struct
import threading
import time
import weakref
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, ClassVar, Final, Self

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from .msgdefs import DEFAULT_STORE, DefinitionError, DefinitionStore, split_type

if TYPE_CHECKING:
    from types import FrameType, TracebackType

__all__ = [
    "BagError",
    "BagRecorder",
    "QosSpec",
    "close_on_signals",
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
_BAG_FILE_SUFFIXES: Final = (".mcap", ".db3", ".yaml", ".tmp", ".zstd")


class BagError(Exception):
    """Raised for every recorder misuse or failure; the message names the problem and the fix."""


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
    with tmp.open("w", encoding="utf-8") as out:
        out.write(text)
        out.flush()
        if fsync:
            os.fsync(out.fileno())
    tmp.replace(path)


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

    Thread-safe: writes may come from several executor threads. Use as a context manager, or
    call :meth:`open` and (in ``finally``) :meth:`close`.

    Args:
        directory: The bag directory to create, e.g. ``bags/planner_20261213T012345_000001``
            (see :func:`new_bag_path`). Its parents are created as needed.
        overwrite: Replace the directory if it exists. Only directories that hold nothing but
            bag files (``metadata.yaml``, ``*.mcap``, ``*.db3``, ...) are replaced.

    Raises:
        BagError: The directory exists (and ``overwrite`` is false), or is not a directory.
    """

    #: Chunk size of the MCAP writer in bytes (a chunk is also closed by every flush).
    CHUNK_SIZE: ClassVar[int] = 256 * 1024
    #: write() flushes by itself when this many seconds passed since the last flush.
    FLUSH_INTERVAL_S: ClassVar[float] = 1.0
    #: MCAP header ``library`` string.
    LIBRARY: ClassVar[str] = f"flexarm_ros.recorder ({LIBRARY_IDENTIFIER})"

    def __init__(self, directory: str | Path, *, overwrite: bool = False) -> None:
        """Check the target; nothing is created before :meth:`open`."""
        self.path = Path(directory)
        if not self.path.name or self.path.name in {".", ".."}:
            msg = f"bag directory {str(directory)!r} has no name; pass e.g. bags/planner_<time>"
            raise BagError(msg)
        self.overwrite = overwrite
        #: The MCAP file, named like rosbag2 names its first file.
        self.mcap_path = self.path / f"{self.path.name}_0.mcap"
        self.metadata_path = self.path / "metadata.yaml"
        self._check_target()
        self._store: DefinitionStore = DEFAULT_STORE
        self._lock = threading.RLock()
        self._owner: int | None = None
        self._depth = 0
        self._pending: list[Callable[[], None]] = []
        self._state = "new"  # new -> open -> closed
        self._file: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._schemas: dict[str, int] = {}
        self._stats = _Stats()
        self._last_flush = 0.0
        self._atexit: Callable[[], None] | None = None

    def __repr__(self) -> str:
        """Show directory and state."""
        return f"BagRecorder({str(self.path)!r}, state={self._state})"

    # -- state -----------------------------------------------------------------------------

    @property
    def is_open(self) -> bool:
        """True between :meth:`open` and :meth:`close`."""
        return self._state == "open"

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has finished the bag."""
        return self._state == "closed"

    @property
    def message_count(self) -> int:
        """Messages written so far, over all topics."""
        return self._stats.count

    @property
    def topics(self) -> dict[str, str]:
        """Registered topics: name -> ``pkg/msg/Type``."""
        return {name: t.msg_type for name, t in self._stats.topics.items()}

    def _check_target(self) -> None:
        if not self.path.exists() and not self.path.is_symlink():
            return
        if not self.path.is_dir():
            msg = f"bag path {self.path} exists and is not a directory; choose another path"
            raise BagError(msg)
        if not self.overwrite:
            msg = (
                f"bag directory {self.path} exists already; choose a new one (new_bag_path() "
                "makes a unique name) or pass overwrite=True to replace it"
            )
            raise BagError(msg)
        foreign = sorted(
            p.name
            for p in self.path.iterdir()
            if p.is_dir() or not p.name.endswith(_BAG_FILE_SUFFIXES)
        )
        if foreign:
            msg = (
                f"refusing to overwrite {self.path}: it holds entries that are not bag files "
                f"({', '.join(foreign[:5])}); remove them or pick another directory"
            )
            raise BagError(msg)

    @contextmanager
    def _guard(self) -> Iterator[None]:
        """Serialize operations; run signal-requested closes once the operation is done.

        A signal handler runs in the main thread between two bytecodes; if it interrupted
        this very thread inside an operation, closing there would corrupt the MCAP writer.
        Such closes are queued in ``_pending`` (only ever by the thread owning the lock) and
        run by that thread right after its outermost operation, also when it raised.
        """
        pending: list[Callable[[], None]] = []
        try:
            with self._lock:
                self._depth += 1
                self._owner = threading.get_ident()
                try:
                    yield
                finally:
                    self._depth -= 1
                    if self._depth == 0:
                        self._owner = None
                        pending, self._pending = self._pending, []
        finally:
            for callback in pending:
                callback()

    def _close_when_safe(self, then: Callable[[], None]) -> None:
        """Close now, or right after the interrupted operation; then call ``then``."""

        def close_then() -> None:
            try:
                self.close()
            finally:
                then()

        if self._owner == threading.get_ident():
            self._pending.append(close_then)
        else:
            close_then()

    def _require_open(self, action: str) -> Writer:
        if self._state == "new":
            msg = (
                f"cannot {action}: bag {self.path} is not open; call open() first or use "
                "'with BagRecorder(...) as bag:'"
            )
            raise BagError(msg)
        if self._state == "closed" or self._writer is None:
            msg = (
                f"cannot {action}: bag {self.path} is closed; a bag cannot be reopened, "
                "record into a new BagRecorder(new_bag_path(...))"
            )
            raise BagError(msg)
        return self._writer

    # -- lifecycle -------------------------------------------------------------------------

    def open(self) -> BagRecorder:
        """Create the directory and the MCAP file, write a provisional ``metadata.yaml``.

        Returns:
            self, so that ``bag = BagRecorder(path).open()`` works.

        Raises:
            BagError: Already opened, the directory appeared meanwhile, or it cannot be
                created.
        """
        with self._guard():
            if self._state != "new":
                msg = (
                    f"bag {self.path} was opened before; open() works once per BagRecorder, "
                    "record into a new BagRecorder(new_bag_path(...))"
                )
                raise BagError(msg)
            self._check_target()
            try:
                if self.overwrite and self.path.is_dir():
                    shutil.rmtree(self.path)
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
                raise BagError(msg) from err
            self._writer = Writer(
                self._file,
                chunk_size=self.CHUNK_SIZE,
                compression=CompressionType.NONE,
            )
            self._writer.start(profile="ros2", library=self.LIBRARY)
            self._state = "open"
            metadata = _bag_metadata(self.mcap_path.name, self._stats)
            self._writer.add_metadata("rosbag2", _serialized_metadata(metadata))
            self._flush_locked()
            ref = weakref.ref(self)
            self._atexit = lambda: _close_at_exit(ref)
            atexit.register(self._atexit)
        return self

    def close(self) -> None:
        """Finish the MCAP (summary, indexes, footer), fsync it, write the final metadata.

        Idempotent; a no-op for a recorder that was never opened.

        Raises:
            BagError: Writing failed (e.g. disk full); the bag is marked closed anyway and
                :func:`recover_bag` may rescue what reached the disk.
        """
        with self._guard():
            if self._state != "open":
                return
            self._state = "closed"
            writer, stream = self._writer, self._file
            self._writer = self._file = None
            if self._atexit is not None:
                atexit.unregister(self._atexit)
                self._atexit = None
            assert writer is not None
            assert stream is not None
            try:
                try:
                    writer.flush()
                    metadata = _bag_metadata(self.mcap_path.name, self._stats)
                    writer.add_metadata("rosbag2", _serialized_metadata(metadata))
                    writer.finish()
                    stream.flush()
                    os.fsync(stream.fileno())
                finally:
                    stream.close()
                _write_atomically(self.metadata_path, _dump_yaml(metadata), fsync=True)
            except OSError as err:
                msg = (
                    f"closing bag {self.path} failed: {err}; free disk space, then run "
                    f"recover_bag({str(self.path)!r}) to rescue the flushed data"
                )
                raise BagError(msg) from err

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
        self.close()

    # -- topics and messages ---------------------------------------------------------------

    def add_topic(self, topic: str, msg_type: str, *, qos: QosSpec | None = None) -> None:
        """Register ``topic`` with type ``pkg/msg/Type`` and the QoS its publisher offers.

        Looks up the full ``.msg`` definition (schema) and the type hash. Calling it again with
        the same type is a no-op (``qos=None`` keeps the registered profile).

        Raises:
            BagError: Bad topic or type name, the definition cannot be found, or the topic is
                registered with another type or another QoS.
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
        with self._guard():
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
        with self._guard():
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
        with self._guard():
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
            BagError: The bag was never opened, or writing failed.
        """
        with self._guard():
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
            msg = f"flushing bag {self.path} failed: {err}; check free disk space"
            raise BagError(msg) from err
        self._last_flush = time.monotonic()


def _close_at_exit(ref: weakref.ReferenceType[BagRecorder]) -> None:
    """Finish a bag the program forgot to close when the interpreter exits normally."""
    if (recorder := ref()) is not None:
        with suppress(BagError):
            recorder.close()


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


def close_on_signals(
    recorder: BagRecorder,
    signals: Sequence[int] = (signal.SIGINT, signal.SIGTERM),
) -> Callable[[], None]:
    """Close ``recorder`` on SIGINT/SIGTERM, then hand the signal to the previous handler.

    The previous handler then does what it did before: Python's default SIGINT handler raises
    ``KeyboardInterrupt``; a default (``SIG_DFL``) SIGTERM is re-raised, so the process still
    ends by that signal (right after the bag is complete; ``finally`` blocks do not run, as
    without this helper); ``SIG_IGN`` stays ignored; a Python handler is called. If the signal
    interrupts the recorder itself (a ``write`` in the main thread), the close runs right after
    that call returns. Several recorders chain. Must be called from the main thread (Python
    only lets it set handlers there).

    With rclpy (checked with Jazzy's rclpy in a node spinning a timer that records): called
    *before* ``rclpy.init()``, rclpy's own (C-level) handlers run first, shut rclpy down and
    then chain to this one. Called *after* ``rclpy.init()``, Python's ``signal.signal``
    replaces rclpy's handlers: Ctrl-C still raises ``KeyboardInterrupt`` out of ``spin`` but
    rclpy is not shut down by it (call ``rclpy.try_shutdown()`` in ``finally``). Either way the
    bag is closed completely. Prefer calling it before ``rclpy.init()``.

    Returns:
        A function that restores the previous handlers (for tests, or before re-installing).

    Raises:
        BagError: Not called from the main thread.
    """
    if threading.current_thread() is not threading.main_thread():
        msg = (
            "close_on_signals() must be called from the main thread (Python sets signal "
            "handlers only there); call it right after creating the recorder in main()"
        )
        raise BagError(msg)
    previous: dict[int, Any] = {}

    def handler(signum: int, frame: FrameType | None) -> None:
        def chain() -> None:
            prev = previous.get(signum)
            if callable(prev):
                prev(signum, frame)
            elif prev == signal.SIG_DFL:
                signal.signal(signum, signal.SIG_DFL)
                os.kill(os.getpid(), signum)

        recorder._close_when_safe(chain)

    for signum in signals:
        previous[signum] = signal.signal(signum, handler)

    def restore() -> None:
        for signum, prev in previous.items():
            if signal.getsignal(signum) is handler:
                signal.signal(signum, prev if prev is not None else signal.SIG_DFL)

    return restore


def recover_bag(directory: str | Path) -> int:
    """Finish a bag whose process died before :meth:`BagRecorder.close`.

    Reads the MCAP linearly up to the last complete record (chunk CRCs are checked, so a
    half-written chunk is dropped), writes a complete MCAP (summary, indexes, footer) in its
    place and a final ``metadata.yaml`` from what was found. A bag that is already complete
    (valid footer and summary) is left unchanged. Only call it when the recording process is
    gone: the file is replaced.

    Returns:
        The number of messages in the bag afterwards.

    Raises:
        BagError: No single ``.mcap`` file in the directory, or it is not an MCAP.
    """
    path = Path(directory)
    files = sorted(path.glob("*.mcap"))
    if len(files) != 1:
        msg = (
            f"recover_bag({str(path)!r}) expects exactly one .mcap file in the directory, "
            f"found {len(files)}; pass the bag directory the recorder created"
        )
        raise BagError(msg)
    source = files[0]
    with source.open("rb") as infile:
        try:
            summary = make_reader(infile).get_summary()
        except (McapError, ValueError, struct.error):
            summary = None  # no valid footer: the file needs recovering
    if summary is not None and summary.statistics is not None:
        return summary.statistics.message_count  # complete already
    tmp = source.with_name(source.name + ".tmp")
    stats = _Stats()
    schema_map: dict[int, tuple[int, str]] = {}  # old schema id -> (new id, type name)
    channel_map: dict[int, _Topic] = {}  # old channel id -> topic with new channel id
    complete = False
    with source.open("rb") as infile, tmp.open("wb") as outfile:
        writer = Writer(
            outfile,
            chunk_size=BagRecorder.CHUNK_SIZE,
            compression=CompressionType.NONE,
        )
        records = StreamReader(infile, validate_crcs=True).records
        started = False
        try:
            for record in records:
                if isinstance(record, Header):
                    writer.start(profile=record.profile, library=record.library)
                    started = True
                elif not started:
                    break
                elif isinstance(record, Schema) and record.id not in schema_map:
                    new_id = writer.register_schema(record.name, record.encoding, record.data)
                    schema_map[record.id] = (new_id, record.name)
                elif isinstance(record, Channel) and record.id not in channel_map:
                    new_schema, type_name = schema_map.get(record.schema_id, (0, ""))
                    new_channel = writer.register_channel(
                        record.topic,
                        record.message_encoding,
                        new_schema,
                        dict(record.metadata),
                    )
                    qos_text = record.metadata.get("offered_qos_profiles", "")
                    try:
                        qos = yaml.safe_load(qos_text) if qos_text else []
                    except yaml.YAMLError:
                        qos = []
                    topic = _Topic(
                        name=record.topic,
                        msg_type=type_name,
                        qos=qos if isinstance(qos, list) else [],
                        qos_spec=None,
                        type_hash=record.metadata.get("topic_type_hash", ""),
                        channel_id=new_channel,
                    )
                    channel_map[record.id] = topic
                    stats.topics.setdefault(record.topic, topic)
                elif isinstance(record, Message) and record.channel_id in channel_map:
                    topic = channel_map[record.channel_id]
                    writer.add_message(
                        topic.channel_id,
                        record.log_time,
                        record.data,
                        record.publish_time,
                        record.sequence,
                    )
                    stats.add(topic, record.log_time)
                elif isinstance(record, Metadata) and record.name != "rosbag2":
                    writer.add_metadata(record.name, dict(record.metadata))
                elif isinstance(record, Footer):
                    complete = True
        except (McapError, ValueError, struct.error, EOFError):
            pass  # the file ends inside (or right after) the last complete record
        if not started:
            tmp.unlink()
            msg = f"{source} has no MCAP header; it is empty or not a bag file"
            raise BagError(msg)
        if not complete:
            metadata = _bag_metadata(source.name, stats)
            writer.add_metadata("rosbag2", _serialized_metadata(metadata))
            writer.finish()
            outfile.flush()
            os.fsync(outfile.fileno())
    if complete:
        tmp.unlink()
        return stats.count
    tmp.replace(source)
    _write_atomically(path / "metadata.yaml", _dump_yaml(metadata), fsync=True)
    return stats.count
