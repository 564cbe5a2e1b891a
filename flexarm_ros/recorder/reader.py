"""Read the bags the recorder writes (or any rosbag2 MCAP bag): messages in log-time order.

Used by ``replay`` (which republishes the raw CDR bytes) and ``flexarm report`` (which decodes
them with rclpy's typesupport). Bad input fails with one clear :class:`BagError`: a missing path,
a directory without one ``.mcap`` file, a file that is not MCAP, or a truncated recording (whose
fix, :func:`~flexarm_ros.recorder.bag.recover_bag`, the message names).
"""

from __future__ import annotations

import importlib
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import make_reader

from flexarm_ros.recorder.bag import BagError


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: topic, type (``pkg/msg/Type``), times (ns) and its CDR bytes."""

    topic: str
    msg_type: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


def mcap_file(path: str | Path) -> Path:
    """The ``.mcap`` file of a bag directory (or the file itself)."""
    p = Path(path)
    if not p.exists():
        raise BagError(f"bag {str(p)!r} does not exist; give a bag directory under bags/ or a .mcap file")
    if p.is_file():
        return p
    files = sorted(p.glob("*.mcap"))
    if len(files) != 1:
        raise BagError(f"bag {str(p)!r}: expected one .mcap file in the directory, found {len(files)}")
    return files[0]


def bag_topics(path: str | Path) -> dict[str, str]:
    """Topic -> message type (the schema name, ``pkg/msg/Type`` as rosbag2 writes it)."""
    with mcap_file(path).open("rb") as fh:
        summary = _summary(fh, path)
        return {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}


def _summary(fh, path):
    try:
        summary = make_reader(fh).get_summary()
    except (McapError, ValueError, struct.error, EOFError, OSError) as exc:
        raise BagError(
            f"bag {str(path)!r} is not a complete MCAP file ({exc.__class__.__name__}: {exc}); if "
            "its recording was killed, repair it with "
            "`python -c 'from flexarm_ros.recorder import recover_bag; recover_bag(\"DIR\")'`"
        ) from exc
    if summary is None:
        raise BagError(f"bag {str(path)!r} has no summary section; repair it with recover_bag()")
    return summary


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Messages of ``topics`` (default all) in log-time order."""
    wanted = set(topics) if topics is not None else None
    with mcap_file(path).open("rb") as fh:
        _summary(fh, path)
        fh.seek(0)
        reader = make_reader(fh)
        try:
            for schema, channel, message in reader.iter_messages(topics=wanted, log_time_order=True):
                yield BagMessage(channel.topic, schema.name, message.log_time, message.publish_time,
                                 bytes(message.data))
        except (McapError, ValueError, struct.error, EOFError, OSError) as exc:
            raise BagError(f"bag {str(path)!r} is damaged ({exc}); repair it with recover_bag()") from exc


def message_class(msg_type: str) -> Any:
    """The rclpy message class of ``pkg/msg/Type``."""
    pkg, kind, name = msg_type.split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ImportError, AttributeError) as exc:
        raise BagError(f"message type {msg_type!r} is not installed (source the ROS environment "
                       "or install its interface package)") from exc


def decode(message: BagMessage) -> Any:
    """The message as an rclpy object (needs the type's Python package)."""
    from rclpy.serialization import deserialize_message

    return deserialize_message(message.data, message_class(message.msg_type))
