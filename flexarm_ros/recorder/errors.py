"""The recorder's error types: one base whose messages name the problem and the fix.

:class:`BagError` is what callers catch (the CLI and the nodes do); :class:`StorageError` is its
file-system case, :class:`LostMessagesError` the verdict of a repair that could not get back
every message the file listed. :class:`DefectError` stays inside the recorder: the MCAP scanner
(:mod:`~flexarm_ros.recorder.checking`) raises it where a file stops being valid, and its callers
turn it into a :class:`~flexarm_ros.recorder.checking.BagCheck` verdict or a :class:`BagError`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["BagError", "DefectError", "LostMessagesError", "StorageError"]


class BagError(Exception):
    """Raised for every recorder misuse or failure; the message names the problem and the fix."""


class StorageError(BagError):
    """Writing the bag failed in the file system (disk full, permission, I/O error)."""


class LostMessagesError(BagError):
    """A bag was repaired, but its own indexes list ``lost`` messages that are in no chunk;
    ``kept``: the messages it holds now."""

    def __init__(self, kept: int, lost: int, path: Path, chunks: list[int]) -> None:
        where = f"the chunks at bytes {chunks}" if chunks else "its chunks"
        super().__init__(
            f"recovered {kept} messages of {path}, but {lost} more that its indexes list were "
            f"lost ({where} hold none of them: sealed without their data); the bag is readable "
            "without them, record again to get them"
        )
        self.kept = kept
        self.lost = lost


class DefectError(Exception):
    """Where and why an MCAP stops being valid; ``good``: the valid records of a broken
    chunk that came before its defect."""

    def __init__(self, text: str, good: list[Any] | None = None) -> None:
        super().__init__(text)
        self.good = good or []
