"""The bag's metadata: QoS profiles, ``metadata.yaml`` (version 9, Jazzy) and the files holding it.

rosbag2 keeps the same metadata twice: as ``metadata.yaml`` next to the MCAP, and inside the MCAP
as the ``serialized_metadata`` of a Metadata record named ``rosbag2`` (the writer adds one at open
and one at close, readers take the last). :func:`bag_metadata` builds it as one literal dict laid
out like the file on disk, so reading the code is reading the format; :func:`dump_yaml` dumps it
the way yaml-cpp does for rosbag2 (checked against Jazzy's ``rosbag2_storage_mcap``
``mcap_storage.cpp``, ``qos.cpp`` and ``yaml.hpp``).

Note: in version 9, ``offered_qos_profiles`` in ``metadata.yaml`` is a YAML *list* of profile
maps, not a string (rosbag2's ``yaml.hpp`` encodes it as a sequence for ``version >= 9`` and
refuses a string when decoding it); only the MCAP channel metadata carries the string form
(:func:`offered_qos_profiles_yaml`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from contextlib import suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import yaml

from .errors import BagError

__all__ = [
    "INFINITE",
    "METADATA_ROOM",
    "METADATA_VERSION",
    "NO_START",
    "BagStats",
    "QosSpec",
    "TopicInfo",
    "bag_metadata",
    "dump_yaml",
    "offered_qos_profiles_yaml",
    "replace_file",
    "serialized_metadata",
    "with_room",
    "write_atomically",
]

#: rosbag2 metadata format written (Jazzy).
METADATA_VERSION: Final = 9
#: ``rmw_time_t`` of RMW_DURATION_INFINITE, as Jazzy records "no deadline/lifespan/lease".
INFINITE: Final = (9223372036, 854775807)
#: rosbag2's "no messages yet" starting time (INT64_MAX nanoseconds).
NO_START: Final = 2**63 - 1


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
class TopicInfo:
    """What the recorder tracks per topic (and recovery rebuilds from a channel record):
    ``qos`` as the profile maps of ``metadata.yaml``, ``qos_spec`` the registered
    :class:`QosSpec` (``None`` when rebuilt), ``count`` the messages written so far."""

    name: str
    msg_type: str
    qos: list[dict[str, Any]]
    qos_spec: QosSpec | None
    type_hash: str
    channel_id: int
    count: int = 0


@dataclass
class BagStats:
    """Message count and log-time range over all topics."""

    start_ns: int = NO_START
    end_ns: int = 0
    topics: dict[str, TopicInfo] = field(default_factory=dict)

    @property
    def count(self) -> int:
        """Messages over all topics."""
        return sum(t.count for t in self.topics.values())

    def add(self, topic: TopicInfo, log_time_ns: int) -> None:
        """Count one message of ``topic`` logged at ``log_time_ns``."""
        topic.count += 1
        self.start_ns = min(self.start_ns, log_time_ns)
        self.end_ns = max(self.end_ns, log_time_ns)


def _ros_distro() -> str:
    return os.environ.get("ROS_DISTRO") or "jazzy"


def bag_metadata(file_name: str, stats: BagStats) -> dict[str, Any]:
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


def dump_yaml(data: dict[str, Any]) -> str:
    """``data`` as YAML the way yaml-cpp writes rosbag2's files (key order kept, no wrapping)."""
    return yaml.dump(
        data,
        Dumper=_YamlCppStyleDumper,
        sort_keys=False,
        default_flow_style=False,
        allow_unicode=True,
        width=1_000_000,
    )


def serialized_metadata(metadata: dict[str, Any]) -> dict[str, str]:
    """The key/values of the MCAP ``rosbag2`` Metadata record for ``metadata``."""
    return {"serialized_metadata": dump_yaml(metadata["rosbag2_bagfile_information"]).rstrip()}


#: A provisional ``metadata.yaml`` (written by a flush) is padded with blank lines to one block
#: of this many bytes (the block size of common file systems) more than it needs: the room in
#: which :func:`replace_file` writes the final one in place on a full disk, and then the block
#: that this frees for the MCAP's footer (:func:`~flexarm_ros.recorder.checking.recover_bag`).
METADATA_ROOM: Final = 4096


def with_room(text: str) -> str:
    """``text`` and newlines up to a multiple of :data:`METADATA_ROOM` bytes, plus one block
    more (trailing blank lines: the same YAML for yaml-cpp, PyYAML and rosbags)."""
    return text + "\n" * (-len(text.encode("utf-8")) % METADATA_ROOM + METADATA_ROOM)


def write_atomically(path: Path, text: str, *, fsync: bool) -> None:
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


def replace_file(path: Path, text: str) -> bool:
    """Replace ``path`` by ``text`` without ever leaving it cut; returns whether it holds ``text``.

    Written atomically (:func:`write_atomically`, fsynced) when the disk has room for a second
    file. On a full disk, in place only when ``text`` fits in the blocks of the file it
    replaces (they are overwritten, none is needed: an in-place rewrite with a longer text was
    cut at the 4096-byte block boundary, issue 24; a flush leaves room, :func:`with_room`);
    otherwise the previous complete file is kept, whose counts are those of an earlier flush
    (readers then find more, never less).
    """
    try:
        write_atomically(path, text, fsync=True)
    except OSError:
        pass
    else:
        return True
    data = text.encode("utf-8")
    try:
        with path.open("r+b") as out:
            held = os.fstat(out.fileno())
            if len(data) > max(held.st_size, held.st_blocks * 512):
                return False  # it would need a block the disk has not got
            out.write(data)
            out.truncate(len(data))
            out.flush()
            os.fsync(out.fileno())
    except OSError:
        return False
    return True
