"""The bag's MCAP file, written so that no exception leaves the file or the writer half-done.

mcap's own ``Writer`` changes its state while it writes: its chunk builder hands over its bytes
(``end()``) before the chunk record reaches the file and is reset only afterwards, and a
message is counted and indexed before its record is built. An exception in between (the
``KeyboardInterrupt`` of Python's default SIGINT handler, a ``MemoryError``, an ``OSError`` of
the stream) left a writer whose chunk had lost its data but still listed it: issue 24 saw
``close()`` seal a chunk with none of its 3132 messages, under a summary that said all was well.

:class:`ChunkedMcap` writes the same bytes as mcap-python's ``Writer`` with the options the
recorder uses (chunked, uncompressed, all indexes, schemas and channels repeated in the summary,
statistics, summary offsets, CRCs; mcap's record classes serialize every record), as
transactions:

* a record is built completely in memory before anything changes (an exception while building
  changes nothing);
* the open chunk is a list of complete records; adding a record is one ``list.append``;
* the file is written with ``os.pwrite`` at :attr:`ChunkedMcap.end`, the end of the last write
  that completed, and what it wrote (the new end, its index entries, an empty open chunk) is
  committed in one assignment after the write returned. A write that fails half-way (``ENOSPC``,
  ``KeyboardInterrupt``) commits nothing: it leaves bytes beyond :attr:`end` that the next write
  overwrites and :meth:`ChunkedMcap.finish` truncates, and the open chunk is written again by the
  next :meth:`ChunkedMcap.seal`. A file cut there holds complete records and then one cut off,
  which :func:`~flexarm_ros.recorder.checking.recover_bag` removes.

Nothing is buffered in Python: a sealed chunk is in the OS's hands when :meth:`seal` returns.
"""

from __future__ import annotations

import dataclasses
import os
import struct
import zlib
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Final

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

if TYPE_CHECKING:
    from collections.abc import Iterable

    from mcap.records import McapRecord

__all__ = ["MAGIC", "ChunkedMcap"]

MAGIC: Final = b"\x89MCAP0\r\n"


def _record(record: McapRecord) -> bytes:
    """The bytes of one record, built apart from everything else (no shared builder to spoil)."""
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


@dataclass(frozen=True)
class _Written:
    """What reached the file (replaced as a whole after each write): its end, what the summary
    needs of it, and the open chunk's records ``(record, channel id or None, log time)``."""

    end: int = 0
    chunk_indexes: tuple[ChunkIndex, ...] = ()
    metadata_indexes: tuple[MetadataIndex, ...] = ()
    message_count: int = 0
    message_start_time: int = 0
    message_end_time: int = 0
    channel_counts: dict[int, int] = field(default_factory=dict)  # never changed once built
    open_chunk: list[tuple[bytes, int | None, int]] = field(default_factory=list)


class ChunkedMcap:
    """An MCAP file written record by record into the file descriptor ``fd`` (see the module
    docstring): :meth:`start`, then schemas, channels, messages and metadata, :meth:`seal` to
    close the chunk in progress, :meth:`finish` for the summary and the footer.

    Args:
        fd: A file descriptor open for writing, of an empty file; it is not closed here.
        chunk_size: The open chunk is sealed by :meth:`seal_if_full` once its records are
            longer than this many bytes (as mcap's ``Writer`` does).
    """

    def __init__(self, fd: int, chunk_size: int) -> None:
        """Nothing is written before :meth:`start`."""
        self._fd = fd
        self._chunk_size = chunk_size
        self._written = _Written()
        self._open_bytes = 0  # length of the open chunk's records (decides when to seal)
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}

    @property
    def end(self) -> int:
        """The file offset after the last complete write."""
        return self._written.end

    def _write(self, data: bytes) -> int:
        """Write ``data`` at :attr:`end` and return the offset after it; commits nothing."""
        view = memoryview(data)
        offset = self._written.end
        done = 0
        while done < len(view):
            done += os.pwrite(self._fd, view[done:], offset + done)
        return offset + done

    def start(self, profile: str, library: str) -> None:
        """Write the magic and the Header record."""
        end = self._write(MAGIC + _record(Header(profile=profile, library=library)))
        self._written = dataclasses.replace(self._written, end=end)

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Add a Schema record to the open chunk; returns its id."""
        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._add(_record(schema), None, 0)
        self._schemas[schema.id] = schema
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str]) -> int:
        """Add a Channel record to the open chunk; returns its id."""
        channel = Channel(id=len(self._channels) + 1, topic=topic, schema_id=schema_id,
                          message_encoding=message_encoding, metadata=metadata)
        self._add(_record(channel), None, 0)
        self._channels[channel.id] = channel
        return channel.id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int) -> None:
        """Add a Message record to the open chunk (call :meth:`seal_if_full` after it)."""
        message = Message(channel_id=channel_id, log_time=log_time, data=data,
                          publish_time=publish_time, sequence=sequence)
        self._add(_record(message), channel_id, log_time)

    def _add(self, record: bytes, channel_id: int | None, log_time: int) -> None:
        self._written.open_chunk.append((record, channel_id, log_time))  # the commit
        self._open_bytes += len(record)

    def seal_if_full(self) -> None:
        """Seal the open chunk if it has grown past ``chunk_size``."""
        if self._open_bytes > self._chunk_size:
            self.seal()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a Metadata record (outside the open chunk, as mcap's ``Writer`` does)."""
        record = _record(Metadata(name=name, metadata=data))
        index = MetadataIndex(offset=self._written.end, length=len(record), name=name)
        end = self._write(record)
        self._written = dataclasses.replace(
            self._written, end=end, metadata_indexes=(*self._written.metadata_indexes, index))

    def seal(self) -> None:
        """Write the open chunk and its message indexes, if it holds a message."""
        written = self._written
        indexes: dict[int, list[tuple[int, int]]] = {}
        at = 0
        for record, channel_id, log_time in written.open_chunk:
            if channel_id is not None:
                indexes.setdefault(channel_id, []).append((log_time, at))
            at += len(record)
        if not indexes:
            return  # schemas and channels alone stay open, as in mcap's Writer
        times = [t for entries in indexes.values() for t, _ in entries]
        records = b"".join(record for record, _, _ in written.open_chunk)
        chunk = _record(Chunk(compression="", data=records, message_start_time=min(times),
                              message_end_time=max(times), uncompressed_crc=zlib.crc32(records),
                              uncompressed_size=len(records)))
        index_start = written.end + len(chunk)
        offsets: dict[int, int] = {}
        message_indexes = bytearray()
        for channel_id, entries in indexes.items():
            offsets[channel_id] = index_start + len(message_indexes)
            message_indexes += _record(MessageIndex(channel_id=channel_id, records=entries))
        chunk_index = ChunkIndex(
            message_start_time=min(times), message_end_time=max(times),
            chunk_start_offset=written.end, chunk_length=len(chunk),
            message_index_offsets=offsets, message_index_length=len(message_indexes),
            compression="", compressed_size=len(records), uncompressed_size=len(records))
        counts = dict(written.channel_counts)
        for channel_id, entries in indexes.items():
            counts[channel_id] = counts.get(channel_id, 0) + len(entries)
        end = self._write(chunk + message_indexes)
        self._written = _Written(
            end=end,
            chunk_indexes=(*written.chunk_indexes, chunk_index),
            metadata_indexes=written.metadata_indexes,
            message_count=written.message_count + len(times),
            message_start_time=(min(times) if not written.message_count
                                else min(written.message_start_time, *times)),
            message_end_time=max(written.message_end_time, *times),
            channel_counts=counts,
        )
        self._open_bytes = 0

    def finish(self) -> None:
        """Seal the open chunk, write DataEnd, the summary, the footer and the closing magic,
        and cut the file there (after a failed write it may be longer)."""
        self.seal()
        written = self._written
        data_end = _record(DataEnd(data_section_crc=0))
        summary_start = written.end + len(data_end)
        builder = RecordBuilder()
        groups: list[SummaryOffset] = []

        def group(opcode: int, records: Iterable[McapRecord]) -> None:
            start = builder.count
            for record in records:
                record.write(builder)
            groups.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                        group_length=builder.count - start))

        statistics = Statistics(
            message_count=written.message_count, schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=0,
            metadata_count=len(written.metadata_indexes),
            chunk_count=len(written.chunk_indexes),
            message_start_time=written.message_start_time,
            message_end_time=written.message_end_time,
            channel_message_counts=written.channel_counts)
        group(Opcode.SCHEMA, self._schemas.values())
        group(Opcode.CHANNEL, self._channels.values())
        group(Opcode.STATISTICS, [statistics])
        group(Opcode.CHUNK_INDEX, written.chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, written.metadata_indexes)
        offsets_start = summary_start + builder.count
        for offset in groups:
            offset.write(builder)
        summary = builder.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offsets_start),
                         zlib.crc32(summary))
        footer = _record(Footer(summary_start=summary_start, summary_offset_start=offsets_start,
                                summary_crc=crc))
        end = self._write(data_end + summary + footer + MAGIC)
        os.ftruncate(self._fd, end)
        self._written = dataclasses.replace(written, end=end)
