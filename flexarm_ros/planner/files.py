"""Reading the planner's own files (learned models, library columns) as untrusted input.

A file named by a user or a parameter may be anything: a FIFO (an ``open`` that never returns),
a directory, a device, a truncated or hand-edited archive, or a zip bomb (a few MB that inflate
to GB). :func:`open_regular` opens without blocking and refuses anything but a regular file of
bounded size; :func:`read_npz` reads a numpy ``.npz`` (a zip of ``.npy`` members) after checking
every member's declared uncompressed size and its array header against a budget, so that what
is allocated is bounded before anything is inflated. Every failure is one :class:`ConfigError`
line naming the file, what is wrong and the fix.
"""

from __future__ import annotations

import os
import stat
import zipfile
import zlib
from pathlib import Path
from typing import BinaryIO

import numpy as np

from flexarm_ros.description.fields import shown
from flexarm_ros.errors import ConfigError

ALLOWED_KINDS = "biufU"
"""dtype kinds an array of our files may have (bool, integers, floats, text; no objects)."""


def open_regular(path: str | Path, where: str, max_bytes: int, fix: str) -> BinaryIO:
    """``path`` opened for binary reading if it is a regular file of at most ``max_bytes``
    bytes; otherwise :class:`ConfigError` ``"{where}: ...; {fix}"`` (``where`` names the
    file). Opened with O_NONBLOCK
    and checked with fstat (the file opened is the file checked): a FIFO neither blocks the
    caller nor is read."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as exc:
        raise ConfigError(f"{where}: cannot open ({exc.strerror}); {fix}") from None
    info = os.fstat(fd)
    problem = None
    if not stat.S_ISREG(info.st_mode):
        problem = "is a directory" if stat.S_ISDIR(info.st_mode) else "is not a regular file"
    elif info.st_size > max_bytes:
        problem = f"has {info.st_size} bytes, more than the {max_bytes} allowed"
    if problem is not None:
        os.close(fd)
        raise ConfigError(f"{where}: {problem}; {fix}")
    os.set_blocking(fd, True)
    return os.fdopen(fd, "rb")


def _member_array(archive: zipfile.ZipFile, info: zipfile.ZipInfo, where: str,
                  fix: str) -> np.ndarray:
    """One ``.npy`` member, its header checked (dtype kind, data size within the member's
    declared size) before the array is allocated."""
    fmt = np.lib.format
    with archive.open(info) as fh:
        version = fmt.read_magic(fh)
        if version not in ((1, 0), (2, 0), (3, 0)):
            raise ValueError(f"npy format version {version}")
        header = (fmt.read_array_header_1_0 if version == (1, 0)
                  else fmt.read_array_header_2_0)(fh)
        shape, _, dtype = header
        if dtype.kind not in ALLOWED_KINDS or dtype.hasobject:
            raise ConfigError(f"{where}: {info.filename[:-4]}: dtype {dtype} is not stored by "
                              f"flexarm; {fix}")
        need = int(np.prod(shape, dtype=object)) * dtype.itemsize
        if need > info.file_size:
            raise ConfigError(f"{where}: {info.filename[:-4]}: shape {shape} needs {need} bytes, "
                              f"the member holds {info.file_size}; {fix}")
    with archive.open(info) as fh:
        return fmt.read_array(fh, allow_pickle=False)


def read_npz(path: str | Path, where: str, max_bytes: int, fix: str,
             ) -> dict[str, np.ndarray]:
    """The arrays of the ``.npz`` file ``path`` by name. Refused (one :class:`ConfigError`
    line): not a regular file, more than ``max_bytes`` on disk or inflated (the sum of the
    members' declared sizes, checked before inflating; zipfile stops at a member's declared
    size and checks its CRC), a member that is not ``.npy`` or whose array header asks for
    more than its data or an object dtype, and any corrupt or truncated archive."""
    with open_regular(path, where, max_bytes, fix) as fh:
        try:
            with zipfile.ZipFile(fh) as archive:
                members = archive.infolist()
                total = sum(m.file_size for m in members)
                if total > max_bytes:
                    raise ConfigError(f"{where}: inflates to {total} bytes, more than the "
                                      f"{max_bytes} allowed; {fix}")
                out: dict[str, np.ndarray] = {}
                for m in members:
                    if not m.filename.endswith(".npy") or m.filename[:-4] in out:
                        raise ConfigError(f"{where}: holds {shown(m.filename)}, not one numpy array; "
                                          f"{fix}")
                    out[m.filename[:-4]] = _member_array(archive, m, where, fix)
                return out
        except ConfigError:
            raise
        except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError,
                NotImplementedError, RuntimeError) as exc:
            reason = f"{type(exc).__name__}: {exc}".replace("\n", " ")
            raise ConfigError(f"{where}: not a readable .npz ({reason}); {fix}") from None
