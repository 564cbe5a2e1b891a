"""The ``~/parameters`` snapshots of a bag: a long text parameter once per value (no ROS imports).

Every node records its parameters as a JSON object on ``~/parameters`` at start and after every
successful set (:mod:`.recording`). A ``robot_description`` of megabytes written again into each
snapshot made a bag grow by its size at every set of any parameter; so a text longer than
:data:`INLINE_TEXT_CHARS` is written only when its value differs from the previous snapshot's,
and later snapshots hold a reference (:func:`unchanged_text`). Readers take the snapshots in
order through :func:`merged_parameters`.
"""

from __future__ import annotations

from typing import Any

INLINE_TEXT_CHARS = 4096
"""A text parameter longer than this is written into a ``~/parameters`` snapshot only when its
value differs from the previous snapshot's (see :func:`unchanged_text`)."""


def unchanged_text(digest: str, chars: int) -> dict[str, Any]:
    """What a snapshot holds for a long text parameter whose value is the previous snapshot's
    (a ``robot_description`` set again, or another parameter set): a reference, not the text."""
    return {"unchanged": True, "sha256": digest, "chars": chars}


def merged_parameters(previous: dict[str, Any], snapshot: dict[str, Any]) -> dict[str, Any]:
    """The parameters a ``~/parameters`` snapshot stands for: its values, with a long text
    recorded as unchanged taken from the ``previous`` (merged) snapshot."""
    def unchanged(v: Any) -> bool:
        return isinstance(v, dict) and v.get("unchanged") is True and "sha256" in v
    return {k: previous.get(k) if unchanged(v) else v for k, v in snapshot.items()}
