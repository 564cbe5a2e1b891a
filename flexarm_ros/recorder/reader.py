"""Read the bags the recorder writes (or any rosbag2 MCAP bag): messages in log-time order.

Used by ``replay`` (which republishes the raw CDR bytes) and ``flexarm report`` (which decodes
them with rclpy's typesupport). Bad input fails with one clear :class:`BagError`: a missing path,
a directory without one ``.mcap`` file, a file that is not MCAP, or a truncated recording (whose
fix, :func:`~flexarm_ros.recorder.checking.recover_bag`, the message names).
"""

from __future__ import annotations

import importlib
import io
import mmap
import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader

from flexarm_ros.recorder.checking import MAGIC, RECORD_HEAD, scan_chunk
from flexarm_ros.recorder.errors import BagError, DefectError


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


@dataclass(frozen=True)
class VerifiedBag:
    """A bag's messages from the chunks that passed :func:`verify_bag`, and what was skipped.

    ``messages`` in log-time order; ``latched``: topics recorded as transient local;
    ``skipped``: one line per bad chunk left out (empty unless ``on_corrupt="skip"``).
    """

    messages: list[BagMessage]
    latched: set[str]
    skipped: list[str]


def verify_bag(path: str | Path, on_corrupt: str = "refuse") -> VerifiedBag:
    """Read a bag for republishing, trusting nothing that is not checked.

    The footer and the summary CRC are checked; then every chunk listed in the (now trusted)
    summary: its record must sit where the chunk index says with the length it says, its
    CRC must match, and every record inside it must parse (see
    :func:`flexarm_ros.recorder.checking.recover_bag`). The data-section CRC is checked when the
    writer stored one. Messages are taken from the verified chunk bytes themselves (not via
    the unprotected message indexes), and their number must equal the summary's statistics.

    Args:
        on_corrupt: ``"refuse"``: the first bad chunk raises :class:`BagError` naming it;
            ``"skip"``: bad chunks are left out and listed in :attr:`VerifiedBag.skipped`.

    Raises:
        BagError: The bag is incomplete or damaged (and ``on_corrupt`` is ``"refuse"``, or the
            damage is outside the chunks, where nothing can be skipped safely).
    """
    if on_corrupt not in ("refuse", "skip"):
        raise BagError(f"on_corrupt: {on_corrupt!r} is not 'refuse' or 'skip'")
    source = mcap_file(path)
    where = f"bag {str(path)!r}"
    with source.open("rb") as fh:
        if os.fstat(fh.fileno()).st_size < 8 + 2 * 37:
            raise BagError(f"{where} is too short to be a complete MCAP file")
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mapped:
            data = bytes(mapped)  # one copy; the checks below slice it
    footer_at = len(data) - 8 - 29
    if data[:8] != MAGIC or data[-8:] != MAGIC or data[footer_at] != 0x02:
        raise BagError(f"{where} has no valid MCAP footer; if its recording was killed, repair "
                       "it with recover_bag()")
    summary_start, _offsets_start, summary_crc = struct.unpack_from("<QQI", data, footer_at + 9)
    if not summary_start:
        raise BagError(f"{where} has no summary section, so its chunks cannot be checked; "
                       "rewrite it with recover_bag() (after deleting its footer) or record anew")
    if summary_crc and zlib.crc32(data[summary_start:footer_at + 9 + 16]) != summary_crc:
        raise BagError(f"{where}: the summary section's CRC does not match (the file was "
                       "altered); refusing to replay it")
    summary = _summary(io.BytesIO(data), path)
    data_end_at = summary_start - 9 - 4
    if data[data_end_at] == 0x0F:
        (data_crc,) = struct.unpack_from("<I", data, data_end_at + 9)
        if data_crc and zlib.crc32(data[:data_end_at]) != data_crc:
            raise BagError(f"{where}: the data section's CRC does not match (the file was "
                           "altered); refusing to replay it")
    channels = dict(summary.channels)
    schemas = set(summary.schemas)
    messages: list[BagMessage] = []
    skipped: list[str] = []
    indexes = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    for number, index in enumerate(indexes, start=1):
        offset = index.chunk_start_offset
        try:
            if offset + index.chunk_length > summary_start:
                raise DefectError("it lies beyond the data section")
            op, length = RECORD_HEAD.unpack_from(data, offset)
            if op != 0x06 or length + RECORD_HEAD.size != index.chunk_length:
                raise DefectError("its record header does not match the chunk index")
            body = memoryview(data)[offset + RECORD_HEAD.size:offset + index.chunk_length]
            start, end = struct.unpack_from("<QQ", body, 0)
            if (start, end) != (index.message_start_time, index.message_end_time):
                raise DefectError("its message times do not match the chunk index")
            records = scan_chunk(body, offset, dict(channels), set(schemas))
        except (DefectError, struct.error) as err:
            line = f"chunk {number} of {len(indexes)} at byte {offset} is damaged: {err}"
            if on_corrupt == "refuse":
                raise BagError(f"{where}: {line}; refusing to replay it (on_corrupt: skip "
                               "plays the other chunks)") from None
            skipped.append(line)
            continue
        for record in records:
            if type(record).__name__ == "Message":
                channel = channels[record.channel_id]
                messages.append(BagMessage(channel.topic, summary.schemas[channel.schema_id].name,
                                           record.log_time, record.publish_time, record.data))
    expected = summary.statistics.message_count if summary.statistics else len(messages)
    if not skipped and len(messages) != expected:
        raise BagError(f"{where}: the summary counts {expected} messages but the verified "
                       f"chunks hold {len(messages)}; refusing to replay it")
    messages.sort(key=lambda m: m.log_time_ns)
    latched = set()
    for channel in channels.values():
        try:
            profiles = yaml.safe_load(channel.metadata.get("offered_qos_profiles", "") or "[]")
        except yaml.YAMLError:
            profiles = []
        if any(isinstance(p, dict) and str(p.get("durability", "")).lower()
               in ("transient_local", "1") for p in profiles or []):
            latched.add(channel.topic)
    return VerifiedBag(messages, latched, skipped)
