"""Faults in the middle of recording (issue 24): a disk that fills at any point, an exception
raised at any point inside ``write_message``, a chunk that an older writer sealed without its
data. Every verdict comes from independent readers (rosbags, mcap), never from the recorder."""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import mcap.data_stream
import pytest
import rclpy.serialization
import yaml
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import String

from flexarm_ros.recorder import BagError, BagRecorder, StorageError, check_bag, recover_bag
from flexarm_ros.recorder import writer as writer_module

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def _rosbags_numbers(bag: Path) -> list[int]:
    """The leading number of every message's text, as rosbags reads (and strictly decodes) it."""
    with Reader(bag) as reader:
        return [int(TYPESTORE.deserialize_cdr(raw, conn.msgtype).data.split()[0])
                for conn, _, raw in reader.messages()]


def _mcap_numbers(bag: Path) -> list[int]:
    """The same, as mcap's seeking reader reads the raw CDR (a String's text starts at byte 8)."""
    (mcap_file,) = bag.glob("*.mcap")
    with mcap_file.open("rb") as stream:
        return [int(bytes(message.data[8:]).rstrip(b"\0").split()[0])
                for _, _, message in make_reader(stream).iter_messages(log_time_order=False)]


def _metadata_count(bag: Path) -> int:
    """``message_count`` of ``metadata.yaml``, which must parse as YAML (libyaml's parser)."""
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    info = yaml.load((bag / "metadata.yaml").read_text(), Loader=loader)
    return info["rosbag2_bagfile_information"]["message_count"]


def _assert_readable(bag: Path, kept: list[int], *, exact_count: bool = False) -> list[int]:
    """Both readers read the same messages, in order, each once, ``kept`` among them, and
    ``metadata.yaml`` parses and counts no more than they find (``exact_count``: as many)."""
    numbers = _rosbags_numbers(bag)
    assert _mcap_numbers(bag) == numbers
    assert numbers == sorted(set(numbers)), numbers
    assert set(kept) <= set(numbers), (kept, numbers)
    count = _metadata_count(bag)
    assert count == len(numbers) if exact_count else count <= len(numbers)
    return numbers


# -- a filling disk ------------------------------------------------------------------------------


@pytest.fixture
def tmpfs(tmp_path: Path) -> Iterator[Path]:
    """A 256 KiB tmpfs (root only), unmounted afterwards."""
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs to fill needs root (CI runs as root)")
    mount = tmp_path / "tmpfs"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mount)],
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def _fill(mount: Path, leave: int) -> None:
    """Fill the tmpfs with one file until ``leave`` bytes (0: not one page) are free."""
    stat = os.statvfs(mount)
    with (mount / "filler").open("wb", buffering=0) as filler:
        if leave:
            filler.write(b"\0" * max(stat.f_bavail * stat.f_frsize - leave, 0))
            return
        with pytest.raises(OSError, match="No space"):
            while True:
                filler.write(b"\0" * 4096)


def _record_until_full(path: Path, payload: int) -> tuple[BagRecorder, list[int], int]:
    """Record numbered messages (every 25th flushed) until the disk is full; returns the
    recorder, the numbers whose write returned and how many had been flushed explicitly."""
    returned: list[int] = []
    flushed = 0
    bag = BagRecorder(path)
    bag.FLUSH_INTERVAL_S = 3600.0  # no flush by the clock: the run is the same on any machine
    with pytest.raises(StorageError, match=r"errno 28"):
        bag.open()
        bag.add_topic("/count", "std_msgs/msg/String")
        for i in range(10_000):
            bag.write_message("/count", String(data=f"{i} " + "x" * payload), log_time_ns=i)
            returned.append(i)
            if i % 25 == 24:
                bag.flush()
                flushed = i + 1
    return bag, returned, flushed


def test_a_disk_filling_at_any_point_leaves_a_readable_bag(tmpfs: Path) -> None:
    """The disk fills at 40 points, page by page (tmpfs allocates 4 KiB pages) and at shifting
    places in the records: the bag stays readable, keeps every flushed message, and keeps data
    whenever a message was written at all."""
    for step in range(40):
        _fill(tmpfs, leave=4096 * step)
        bag, returned, flushed = _record_until_full(tmpfs / "bag", payload=600 + 37 * step)
        bag.abandon()
        if bag.mcap_path.exists() and (bag.path / "metadata.yaml").exists():
            numbers = _assert_readable(bag.path, kept=list(range(flushed)))
            assert numbers or not returned, f"{len(returned)} messages written, none kept"
        else:
            assert not returned, f"free {4096 * step} B: {len(returned)} written, no bag"
        shutil.rmtree(bag.path)
        (tmpfs / "filler").unlink()


def _killed_on_a_full_disk(tmpfs: Path, tmp_path: Path, *, payload: int,
                           room: bool) -> tuple[Path, BagRecorder]:
    """A bag killed after a flush that followed 8 topics added after the first flush (message
    ``k`` on ``/tk``, ``payload`` bytes more each), left on a full tmpfs with a cut record up
    to its page end (truncating frees none) and the first flush's ``metadata.yaml`` (``room``:
    with the room a flush keeps, else without). Returns the bag and the recorder that made it
    (closed: its own ``metadata.yaml`` is the complete one)."""
    source = BagRecorder(tmp_path / "src").open()
    source.add_topic("/t0", "std_msgs/msg/String")
    source.write_message("/t0", String(data="0"), log_time_ns=1)
    source.flush()
    last_flush = (source.path / "metadata.yaml").read_text()
    if not room:
        last_flush = last_flush.rstrip("\n") + "\n"
    for k in range(1, 9):  # later topics: a longer metadata.yaml
        source.add_topic(f"/t{k}", "std_msgs/msg/String")
        source.write_message(f"/t{k}", String(data=f"{k} " + "x" * payload), log_time_ns=1 + k)
    source.flush()
    killed = source.mcap_path.read_bytes()  # what a SIGKILL leaves after this flush
    source.close()
    bag = tmpfs / "killed"
    bag.mkdir()
    junk = 4096 - len(killed) % 4096
    (bag / "killed_0.mcap").write_bytes(killed + b"\x05" * (junk + (4096 if junk < 64 else 0)))
    (bag / "metadata.yaml").write_text(last_flush)
    _fill(tmpfs, leave=0)
    return bag, source


def test_metadata_yaml_is_never_left_cut_on_a_full_disk(tmpfs: Path, tmp_path: Path) -> None:
    """A recording killed on a full disk after it added topics: the recovered metadata.yaml is
    longer than the last flush's and needs a block the disk has not got (issue 24: it was
    rewritten in place and cut at 4096 bytes). It is complete, and every reader reads all."""
    bag, source = _killed_on_a_full_disk(tmpfs, tmp_path, payload=0, room=True)
    assert len((source.path / "metadata.yaml").read_bytes()) > 4096  # one block more
    recover_bag(bag)
    assert _metadata_count(bag) == 9  # the final one, complete: written in the room kept
    _assert_readable(bag, kept=list(range(9)))
    assert sorted(p.name for p in bag.iterdir()) == ["killed_0.mcap", "metadata.yaml"]


def test_a_full_disk_without_room_for_metadata_cuts_the_bag_back_to_what_it_lists(
        tmpfs: Path, tmp_path: Path) -> None:
    """The CI failure of 2026-12-18: a simulator bag on a full disk, whose last flush's
    metadata.yaml lists fewer topics than the MCAP holds and has no room for the final one.
    Left so, rosbags reads only the topics listed (it skipped /joint_states) while mcap reads
    them all. The bag is cut back until its metadata.yaml fits: both readers then read the
    same messages, as many as it counts."""
    bag, _ = _killed_on_a_full_disk(tmpfs, tmp_path, payload=3000, room=False)  # ~24 KiB chunk
    kept = recover_bag(bag)
    numbers = _assert_readable(bag, kept=[0], exact_count=True)
    assert kept == len(numbers)
    with Reader(bag) as reader:  # every topic of the MCAP is one metadata.yaml lists
        assert {c.topic for c in reader.connections} == {f"/t{n}" for n in numbers}


# -- an exception at any point inside write_message ----------------------------------------------


class _InterruptAt:
    """Raise KeyboardInterrupt at the ``k``-th call of any patched function (once)."""

    def __init__(self, k: int) -> None:
        self.k = k
        self.calls = 0

    def wrap(self, original: Callable[..., Any]) -> Callable[..., Any]:
        def patched(*args: Any, **kwargs: Any) -> Any:
            self.calls += 1
            if self.calls == self.k:
                raise KeyboardInterrupt
            return original(*args, **kwargs)
        return patched


def _patch_everything_the_writer_calls(monkeypatch: pytest.MonkeyPatch, hook: _InterruptAt) -> None:
    """Every function on the way from write_message to the disk that Python code calls:
    serialization, record building, CRCs, file writes, the metadata.yaml writer."""
    import zlib

    targets = [(mcap.data_stream.RecordBuilder, "write"), (zlib, "crc32"), (os, "pwrite"),
               (rclpy.serialization, "serialize_message"), (writer_module, "write_atomically")]
    for owner, name in targets:
        if hasattr(owner, name):
            monkeypatch.setattr(owner, name, hook.wrap(getattr(owner, name)))


def _interrupted_run(path: Path, monkeypatch: pytest.MonkeyPatch,
                     k: int) -> tuple[list[int], int, int]:
    """Write messages 0..9 (chunks of 1 KiB, a flush after 4) with an interrupt at call
    ``k``; returns the numbers whose write_message returned, the interrupts caught and the
    calls made."""
    bag = BagRecorder(path)
    bag.CHUNK_SIZE = 1024
    bag.FLUSH_INTERVAL_S = 3600.0
    bag.open()
    bag.add_topic("/count", "std_msgs/msg/String")
    hook = _InterruptAt(k)
    returned: list[int] = []
    interrupts = 0
    with monkeypatch.context() as patch:
        _patch_everything_the_writer_calls(patch, hook)
        for i in range(10):
            try:
                bag.write_message("/count", String(data=f"{i} " + "y" * 300), log_time_ns=i)
                returned.append(i)
                if i == 4:
                    bag.flush()
            except KeyboardInterrupt:
                interrupts += 1
    bag.close()
    return returned, interrupts, hook.calls


def test_an_interrupt_anywhere_inside_write_message_keeps_every_written_message(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Issue 24: a KeyboardInterrupt inside write_message sealed a chunk with no data. Here
    one lands at each call of every function the writer calls, in turn; the recorder goes on,
    and the closed bag holds every message whose write returned."""
    *_, calls = _interrupted_run(tmp_path / "dry", monkeypatch, k=0)
    assert calls > 100
    for k in range(1, calls + 1):
        bag = tmp_path / f"k{k}"
        returned, interrupts, _ = _interrupted_run(bag, monkeypatch, k)
        assert interrupts == 1, k
        _assert_readable(bag, kept=returned, exact_count=True)
        assert check_bag(bag).complete, (k, check_bag(bag).defect)


@contextmanager
def _written_by_mcap(bag: Path) -> Iterator[tuple[Writer, int]]:
    """mcap's own Writer (what the recorder used before) on ``bag``'s MCAP, with a String
    channel; finished on exit."""
    bag.mkdir()
    with (bag / f"{bag.name}_0.mcap").open("wb") as stream:
        writer = Writer(stream, chunk_size=1 << 20, compression=CompressionType.NONE)
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        yield writer, writer.register_channel("/count", "cdr", schema, {})
        writer.finish()


def _cdr(number: int) -> bytes:
    """A std_msgs/String with the text ``"<number> "`` as CDR."""
    text = f"{number} ".encode()
    return b"\x00\x01\x00\x00" + (len(text) + 1).to_bytes(4, "little") + text + b"\0"


def test_recover_bag_reports_the_messages_of_a_chunk_sealed_without_data(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    """What mcap's Writer left after a KeyboardInterrupt between taking a chunk's bytes and
    writing it (issue 24: 3132 messages lost, then recover_bag said "ok, 0"): recover_bag keeps
    what is left and says how many messages are gone."""
    import zlib

    bag = tmp_path / "bag"
    with _written_by_mcap(bag) as (writer, channel):
        for i in range(30):
            writer.add_message(channel, i, _cdr(i), i, i)
            if i == 19:
                with monkeypatch.context() as patch, pytest.raises(KeyboardInterrupt):
                    patch.setattr(zlib, "crc32", _InterruptAt(1).wrap(zlib.crc32))
                    writer.flush()  # the chunk builder has handed over its 20 messages
    with pytest.raises(BagError, match=r"recovered 10 messages .* but 20 more .* were lost"):
        recover_bag(bag)
    assert _assert_readable(bag, kept=[]) == list(range(20, 30))
    assert check_bag(bag).complete


def test_recover_bag_finds_a_half_record_in_a_chunk_with_a_valid_crc(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    """What a KeyboardInterrupt inside mcap's add_message left: the record's start in the
    chunk builder, sealed by finish() into a chunk whose CRC is valid."""
    import mcap.records

    def half_then_interrupt(self: Any, stream: Any) -> None:
        stream.start_record(mcap.records.Opcode.MESSAGE)
        stream.write2(self.channel_id)
        raise KeyboardInterrupt

    bag = tmp_path / "bag"
    with _written_by_mcap(bag) as (writer, channel):
        for i in range(5):
            writer.add_message(channel, 100 + i, _cdr(i), 100 + i, i)
        with monkeypatch.context() as patch, pytest.raises(KeyboardInterrupt):
            patch.setattr(mcap.records.Message, "write", half_then_interrupt)
            writer.add_message(channel, 105, _cdr(5), 105, 5)
    with (bag / "bag_0.mcap").open("rb") as stream:  # the summary says all is well ...
        assert make_reader(stream).get_summary().statistics.message_count == 6
    check = check_bag(bag)  # ... but the chunk holds a broken record
    assert not check.complete and "chunk at byte" in check.defect, check.defect
    assert recover_bag(bag) == 5
    assert _assert_readable(bag, kept=[0, 1, 2, 3, 4], exact_count=True) == [0, 1, 2, 3, 4]
    assert check_bag(bag).complete
    assert sorted(p.name for p in bag.iterdir()) == ["bag_0.mcap", "metadata.yaml"]


def test_a_chunk_write_cut_by_enospc_keeps_what_was_flushed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    """ENOSPC half-way through a chunk write: the half chunk is cut off, the message flushed
    with the bag's first one is kept."""
    bag = BagRecorder(tmp_path / "bag").open()
    bag.add_topic("/count", "std_msgs/msg/String")
    for i in range(10):
        bag.write_message("/count", String(data=f"{i}"), log_time_ns=i)
    real = os.pwrite

    def half_then_enospc(fd: int, data: Any, offset: int) -> int:
        monkeypatch.setattr(os, "pwrite", real)
        real(fd, bytes(data[: len(data) // 2]), offset)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "pwrite", half_then_enospc)
    with pytest.raises(StorageError, match="errno 28"):
        bag.flush()
    assert "kept in" in bag.abandon()
    assert _assert_readable(bag.path, kept=[0]) == [0]  # flushed with the first message
