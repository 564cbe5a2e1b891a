"""Checking and recovering a bag's MCAP, record by record (no trust in a file that was cut off).

A recording that did not end with :meth:`~flexarm_ros.recorder.writer.BagRecorder.close` (the
process was killed, or the disk filled) leaves an ``.mcap`` that holds everything up to the last
flush as complete records (plus perhaps a later chunk, or a cut-off record at the end), but no
summary and no footer, and a ``metadata.yaml`` with the counts of the last flush. What reads that:

* mcap's ``NonSeekingReader`` / ``StreamReader`` (linear read): every flushed message, then an
  exception (``mcap.exceptions.EndOfFile`` when the file ends where a flush ended; catch it).
* mcap's ``SeekingReader`` (``make_reader`` on a file, ``mcap_ros2.reader.read_ros2_messages``)
  and ``rosbags.rosbag2.Reader``: nothing; both need the footer ("File end magic is invalid").
* rosbag2 itself reads MCAPs without summary by a fallback linear scan (untested here).
* :func:`recover_bag` rewrites such a file into a complete one plus a final ``metadata.yaml``,
  after which every reader above reads it.

:func:`check_bag` parses every record, and every record inside every chunk (after its CRC), so
a half-written record sealed into a chunk with a valid CRC is found too; :func:`scan_chunk` is
also what :func:`~flexarm_ros.recorder.reader.verify_bag` checks each chunk with before a replay.
"""

from __future__ import annotations

import mmap
import os
import struct
import zlib
from collections import Counter
from contextlib import suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Header, Message, Metadata, Schema
from mcap.summary import Summary
from mcap.writer import CompressionType, Writer

from .errors import BagError, DefectError, LostMessagesError
from .mcapfile import MAGIC
from .metadata import (
    BagStats,
    TopicInfo,
    bag_metadata,
    dump_yaml,
    replace_file,
    serialized_metadata,
)

__all__ = [
    "CHUNK_SIZE",
    "MAGIC",
    "RECORD_HEAD",
    "BagCheck",
    "check_bag",
    "recover_bag",
    "scan_chunk",
]

#: Chunk size in bytes of every MCAP written here, the recorder's and a recovered rewrite
#: (uncompressed, like rosbag2's default); a flush also closes the chunk in progress.
CHUNK_SIZE: Final = 256 * 1024
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_MESSAGE_INDEX, _OP_METADATA, _OP_DATA_END = 0x07, 0x0C, 0x0F
#: At most this many bytes of valid records are dropped from the end of a bag finished in place
#: on a full disk, to make room for its final ``metadata.yaml`` (four chunks).
_MOST_DROPPED: Final = 4 * CHUNK_SIZE
RECORD_HEAD: Final = struct.Struct("<BQ")  # opcode, length
_MESSAGE_HEAD: Final = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD: Final = struct.Struct("<QQQI")  # start time, end time, uncompressed size, crc


@dataclass
class BagCheck:
    """The valid prefix of an MCAP file, record by record.

    ``records``: the data-section records in order (Header, Schema, Channel, Message, Metadata;
    messages from inside chunks; when the summary is valid, its Schemas and Channels right
    after the Header, so that the messages of a chunk that lost its definitions resolve);
    ``end``: the offset just after the last valid record (before the first defect); ``defect``:
    why the scan stopped early (``None`` when the file ended with a valid footer);
    ``complete``: a valid footer was reached and nothing was wrong before it;
    ``lost``: messages that the file's own message indexes or statistics list but no chunk holds
    (a chunk sealed without its data, as mcap's ``Writer`` did after an exception inside it),
    ``lost_in``: the offsets of the chunks whose indexes list more messages than they hold;
    ``cuts``: ``(offset, records)`` after each valid top-level record: where the file can be cut
    and how many of ``records`` precede that point (a full disk may need an earlier cut).
    """

    records: list[Any] = field(default_factory=list)
    end: int = 0
    cuts: list[tuple[int, int]] = field(default_factory=list)
    defect: str | None = None
    complete: bool = False
    lost: int = 0
    lost_in: list[int] = field(default_factory=list)


def _read_string(body: memoryview, pos: int) -> tuple[str, int]:
    (length,) = struct.unpack_from("<I", body, pos)
    end = pos + 4 + length
    if end > len(body):
        raise DefectError("a string runs past the end of its record")
    return bytes(body[pos + 4:end]).decode("utf-8"), end


def _read_map(body: memoryview, pos: int) -> tuple[dict[str, str], int]:
    (length,) = struct.unpack_from("<I", body, pos)
    end = pos + 4 + length
    if end > len(body):
        raise DefectError("a map runs past the end of its record")
    out: dict[str, str] = {}
    pos += 4
    while pos < end:
        key, pos = _read_string(body, pos)
        out[key], pos = _read_string(body, pos)
    if pos != end:
        raise DefectError("a map's entries do not fill it")
    return out, end


def _parse_record(op: int, body: memoryview, channels: dict[int, Channel],
                  schemas: set[int]) -> Any:
    """One data record, checked field by field (``None`` for records that are only skipped)."""
    try:
        if op == _OP_MESSAGE:
            if len(body) < _MESSAGE_HEAD.size:
                raise DefectError(f"a message record of {len(body)} bytes is shorter than its header")
            channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(body, 0)
            if channel_id not in channels:
                raise DefectError(f"a message refers to channel {channel_id}, never defined")
            return Message(channel_id=channel_id, sequence=sequence, log_time=log_time,
                           publish_time=publish_time, data=bytes(body[_MESSAGE_HEAD.size:]))
        if op == _OP_SCHEMA:
            (schema_id,) = struct.unpack_from("<H", body, 0)
            name, pos = _read_string(body, 2)
            encoding, pos = _read_string(body, pos)
            (length,) = struct.unpack_from("<I", body, pos)
            if pos + 4 + length != len(body):
                raise DefectError(f"schema {name!r} does not fill its record")
            schemas.add(schema_id)
            return Schema(id=schema_id, name=name, encoding=encoding,
                          data=bytes(body[pos + 4:]))
        if op == _OP_CHANNEL:
            channel_id, schema_id = struct.unpack_from("<HH", body, 0)
            topic, pos = _read_string(body, 4)
            encoding, pos = _read_string(body, pos)
            metadata, pos = _read_map(body, pos)
            if pos != len(body):
                raise DefectError(f"channel {topic!r} does not fill its record")
            if schema_id and schema_id not in schemas:
                raise DefectError(f"channel {topic!r} refers to schema {schema_id}, never defined")
            channel = Channel(id=channel_id, schema_id=schema_id, topic=topic,
                              message_encoding=encoding, metadata=metadata)
            channels[channel_id] = channel
            return channel
        if op == _OP_METADATA:
            name, pos = _read_string(body, 0)
            metadata, pos = _read_map(body, pos)
            return Metadata(name=name, metadata=metadata)
    except (struct.error, UnicodeDecodeError) as err:
        raise DefectError(f"a record (opcode {op:#04x}) is malformed ({err})") from None
    return None


def _scan_mcap(data: memoryview) -> BagCheck:
    """Check an MCAP file record by record, and every record inside every chunk."""
    scan = BagCheck()
    summary = _valid_summary(data)
    channels: dict[int, Channel] = {}
    schemas: set[int] = set()
    if bytes(data[:8]) != MAGIC:
        scan.defect = "the file does not start with the MCAP magic"
        return scan
    pos = scan.end = 8
    started = False
    chunk_counts: Counter[int] | None = None  # messages per channel of the chunk just read
    while True:
        if pos + RECORD_HEAD.size > len(data):
            scan.defect = f"the file ends at byte {len(data)} without a footer"
            return scan
        op, length = RECORD_HEAD.unpack_from(data, pos)
        body_start = pos + RECORD_HEAD.size
        if body_start + length > len(data):
            scan.defect = f"the record at byte {pos} (opcode {op:#04x}) is cut off"
            return scan
        body = data[body_start:body_start + length]
        try:
            if not started and op != _OP_HEADER:
                raise DefectError("the first record is not a header")
            if op == _OP_HEADER:
                profile, at = _read_string(body, 0)
                library, _ = _read_string(body, at)
                scan.records.append(Header(profile=profile, library=library))
                started = True
                if summary is not None:  # a chunk that lost its definitions still resolves
                    scan.records += [*summary.schemas.values(), *summary.channels.values()]
                    schemas.update(summary.schemas)
                    channels.update(summary.channels)
            elif op == _OP_CHUNK:
                records = scan_chunk(body, pos, channels, schemas)
                scan.records += records
                chunk_counts = Counter(r.channel_id for r in records if isinstance(r, Message))
                chunk_at = pos
            elif op == _OP_MESSAGE_INDEX and chunk_counts is not None:
                channel_id, entries = struct.unpack_from("<HI", body, 0)
                if (missing := entries // 16 - chunk_counts[channel_id]) > 0:
                    scan.lost += missing
                    scan.lost_in.append(chunk_at)
                    chunk_counts[channel_id] += missing  # counted once
            elif op in (_OP_DATA_END, _OP_FOOTER):
                break  # the summary after DataEnd is rebuilt, not trusted
            else:
                record = _parse_record(op, body, channels, schemas)
                if record is not None:
                    scan.records.append(record)
        except DefectError as err:
            scan.records += err.good  # a rewrite keeps them; finishing in place cuts before
            scan.defect = f"{err} (record at byte {pos})"
            return scan
        except struct.error as err:
            scan.defect = f"{err} (record at byte {pos})"
            return scan
        if op not in (_OP_CHUNK, _OP_MESSAGE_INDEX):
            chunk_counts = None
        pos = scan.end = body_start + length
        scan.cuts.append((pos, len(scan.records)))
    counted = None if summary is None else summary.statistics.message_count
    found = sum(isinstance(r, Message) for r in scan.records)
    if counted is not None and counted - found > scan.lost:
        scan.lost = counted - found
    scan.complete = counted is not None and not scan.lost
    if counted is None:
        scan.defect = "the summary or footer is damaged"
    elif scan.lost:
        scan.defect = (f"{scan.lost} messages that the file's indexes list are in no chunk "
                       f"(lost from the chunks at bytes {scan.lost_in or '?'})")
    return scan


def scan_chunk(body: memoryview, offset: int, channels: dict[int, Channel],
                schemas: set[int]) -> list[Any]:
    """The records of the chunk at ``offset``: CRC checked, then parsed one by one."""
    start, end, size, crc = _CHUNK_HEAD.unpack_from(body, 0)
    compression, pos = _read_string(body, _CHUNK_HEAD.size)
    (records_length,) = struct.unpack_from("<Q", body, pos)
    records = body[pos + 8:pos + 8 + records_length]
    if pos + 8 + records_length != len(body):
        raise DefectError(f"chunk at byte {offset}: its records do not fill it")
    if compression:
        raise DefectError(f"chunk at byte {offset} is compressed ({compression}), which the "
                      "recorder never writes")
    if size != len(records):
        raise DefectError(f"chunk at byte {offset}: {len(records)} bytes of records, header says {size}")
    if crc and zlib.crc32(records) != crc:
        raise DefectError(f"chunk at byte {offset}: CRC mismatch (its data was altered)")
    out: list[Any] = []
    at = 0
    while at < len(records):
        if at + RECORD_HEAD.size > len(records):
            raise DefectError(f"chunk at byte {offset} ends inside a record header", out)
        op, length = RECORD_HEAD.unpack_from(records, at)
        if op not in (_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE):
            raise DefectError(f"chunk at byte {offset} holds a record with opcode {op:#04x} at "
                               f"{at}, which a chunk cannot hold (a half-written record?)", out)
        body_start = at + RECORD_HEAD.size
        if body_start + length > len(records):
            raise DefectError(f"chunk at byte {offset}: the record at {at} runs past the chunk "
                               "(a half-written record)", out)
        try:
            out.append(_parse_record(op, records[body_start:body_start + length], channels,
                                     schemas))
        except DefectError as err:
            raise DefectError(f"chunk at byte {offset}: {err}", out) from None
        at = body_start + length
    return out


def _valid_summary(data: memoryview) -> Summary | None:
    """The file's summary, if it ends with a footer whose summary (with statistics) mcap's own
    reader accepts."""
    import io

    try:
        summary = make_reader(io.BytesIO(bytes(data))).get_summary()
    except (McapError, ValueError, struct.error, EOFError):
        return None
    if summary is None or summary.statistics is None:
        return None
    return summary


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
    the chunk's CRC), so a half-written record is found even inside a chunk with a valid CRC,
    and the message indexes and statistics are compared with what the chunks hold, so a chunk
    sealed without its data is found too. A bag that is complete and valid is left unchanged.
    Otherwise everything before the first defect is kept:

    * rewritten as a complete MCAP (summary, indexes, footer) in place of the old file, when
      the disk has room for the copy;
    * else (disk full) finished in place: the file is cut after its last valid record (which
      frees space), ``metadata.yaml`` is written next (in that space, or in place in the room
      a flush left, which frees a block) and a DataEnd and a footer without summary are
      appended last (readers then scan the file linearly: mcap's readers, mcap_ros2 and
      rosbags do).

    ``metadata.yaml`` becomes the recovered one and is never left cut
    (:func:`~flexarm_ros.recorder.metadata.replace_file`). When the full disk has no room for
    it, the file is cut before its last chunk(s) until it has (:func:`_finish_in_place`): fewer
    messages, but a ``metadata.yaml`` that lists every topic kept (rosbags reads only the
    topics it lists). No temporary file is left behind. Only call it when the recording process is gone.

    Returns:
        The number of messages in the bag afterwards.

    Raises:
        LostMessagesError: The bag was repaired, but its own indexes list messages that are in
            no chunk (the message says how many, and where).
        BagError: No single ``.mcap`` file in the directory, no valid MCAP header, the bag
            could be finished neither way, or it has no ``metadata.yaml`` and none could be
            written (the message says why).
    """
    path = Path(directory)
    source = _single_mcap(path)
    scan = check_bag(path)
    if scan.complete:
        return sum(isinstance(r, Message) for r in scan.records)
    if not scan.records or not isinstance(scan.records[0], Header):
        msg = f"{source} has no MCAP header; it is empty or not a bag file ({scan.defect})"
        raise BagError(msg)
    stats, metadata = _recovered_metadata(source.name, scan.records)
    tmp = source.with_name(source.name + ".tmp")
    metadata_path = path / "metadata.yaml"
    try:
        _rewrite(tmp, scan.records, stats, metadata)
        tmp.replace(source)
    except OSError as copy_error:
        with suppress(OSError):
            tmp.unlink()
        try:
            stats, written = _finish_in_place(source, metadata_path, scan)
        except OSError as err:
            msg = (
                f"cannot recover {path}: a rewritten copy failed ({copy_error.strerror}) and "
                f"finishing the file in place failed too ({err.strerror}); free some space (a "
                "few kB are enough) and run recover_bag again"
            )
            raise BagError(msg) from err
    else:
        written = replace_file(metadata_path, dump_yaml(metadata))
    if not written and not metadata_path.exists():
        msg = (
            f"recovered {stats.count} messages in {source}, but {metadata_path} could not be "
            "written (no space left); free a few kB and run recover_bag again"
        )
        raise BagError(msg)
    if scan.lost:
        raise LostMessagesError(stats.count, scan.lost, path, scan.lost_in)
    return stats.count


def _finish_in_place(source: Path, metadata_path: Path, scan: BagCheck) -> tuple[BagStats, bool]:
    """Finish ``source`` in place on a full disk: cut it after its last valid record (which
    frees what a cut-off record held), write ``metadata.yaml`` (in that space, or in the room a
    flush left), then append DataEnd + footer. When the disk has no room for the final
    ``metadata.yaml`` or the footer, the file is cut before its last chunk, and so on back: the
    bag keeps fewer messages, and its ``metadata.yaml`` lists every topic they are on (a stale
    one from an earlier flush lacks later topics, whose messages rosbags then never yields).

    It gives up cutting after :data:`_MOST_DROPPED` bytes (something else is filling the disk):
    the file is then finished at the last cut tried, with the previous ``metadata.yaml``.

    Returns the statistics of what is kept and whether ``metadata.yaml`` holds them; raises
    ``OSError`` when not even the footer can be appended.
    """
    # the last cut is scan.end; the records it counts are those in the file before it (a
    # defective chunk's good records, which a rewrite keeps, are cut off here)
    cuts = [(end, kept) for end, kept in reversed(scan.cuts) if end >= scan.end - _MOST_DROPPED]
    fault: OSError | None = None
    stats = BagStats()
    for end, kept in cuts:
        os.truncate(source, end)
        stats, metadata = _recovered_metadata(source.name, scan.records[:kept])
        if not replace_file(metadata_path, dump_yaml(metadata)):
            continue
        try:
            _append_footer(source, end)
        except OSError as err:
            fault = err
            continue
        return stats, True
    if fault is not None:
        raise fault
    _append_footer(source, cuts[-1][0])
    return stats, False


def _recovered_metadata(file_name: str, records: list[Any]) -> tuple[BagStats, dict[str, Any]]:
    """Statistics and ``metadata.yaml`` content of the valid records."""
    stats = BagStats()
    schema_names: dict[int, str] = {}
    channel_topics: dict[int, TopicInfo] = {}
    for record in records:
        if isinstance(record, Schema):
            schema_names[record.id] = record.name
        elif isinstance(record, Channel) and record.id not in channel_topics:
            qos_text = record.metadata.get("offered_qos_profiles", "")
            try:
                qos = yaml.safe_load(qos_text) if qos_text else []
            except yaml.YAMLError:
                qos = []
            topic = TopicInfo(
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
    return stats, bag_metadata(file_name, stats)


def _rewrite(target: Path, records: list[Any], stats: BagStats, metadata: dict[str, Any]) -> None:
    """Write ``records`` as a complete MCAP into ``target``."""
    schema_map: dict[int, int] = {}
    channel_map: dict[int, int] = {}
    with target.open("wb") as outfile:
        writer = Writer(outfile, chunk_size=CHUNK_SIZE,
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
        writer.add_metadata("rosbag2", serialized_metadata(metadata))
        writer.finish()
        outfile.flush()
        os.fsync(outfile.fileno())


def _append_footer(source: Path, end: int) -> None:
    """Append DataEnd + footer (no summary) to ``source``, cut after its last valid record at
    ``end``: finished in place."""
    tail = bytearray()
    for op, body in ((_OP_DATA_END, struct.pack("<I", 0)),
                     (_OP_FOOTER, struct.pack("<QQI", 0, 0, 0))):
        tail += RECORD_HEAD.pack(op, len(body)) + body
    tail += MAGIC
    with source.open("r+b") as out:
        out.seek(end)
        out.write(bytes(tail))
        out.flush()
        os.fsync(out.fileno())
