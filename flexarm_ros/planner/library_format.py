"""What the files of a trajectory library directory are (:mod:`flexarm_ros.planner.library`),
and the checks that refuse, each in one :class:`ConfigError` line, files that are not: a
``library.json`` that is not this format's object, a journal line that is JSON but not a
record, a ``library.npz`` without a library's columns. A library directory is input like any
other: copied, edited, truncated by a full disk or written by another version.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from flexarm_ros.description.fields import shown
from flexarm_ros.errors import ConfigError
from flexarm_ros.planner.files import open_regular

LIBRARY_VERSION = 2
"""Format version of a library directory (``library.json``, the journal's records). Version 2:
the motion family is the robot's (``library.json``'s ``family``; parameters
``<drive>_start_deg``/``<drive>_end_deg`` by URDF joint name) and a planned record holds the
Gauss-Newton Hessian of its optimum (``gauss_newton_hessian``)."""

LIBRARY_FORMAT = "flexarm trajectory library"
MAX_HEADER_BYTES = 2**20
"""Largest ``library.json`` read (bytes; a header of a few presets is a few kB)."""
MAX_COLUMNS_BYTES = 2**30
"""Largest ``library.npz`` read, on disk and inflated (bytes; ~12 kB per item)."""

SCALAR_COLUMNS = ("duration_s", "payload_kg", "wall_time_s")
"""Numbers of every record; besides them ``<drive>_start_deg`` and ``<drive>_end_deg`` for each
varied drive of the library's family (:func:`parameter_columns`)."""
SUMMARY_COLUMNS = ("objective_before", "objective_after", "reduction_percent", "evaluations",
                   "search_time_s", "search_objective")


COLUMNS = ("key", "preset", "status", "failure", "trajectory", "summary_json", "knots_rad",
           "knot_times_s", "gauss_newton_hessian", *SCALAR_COLUMNS, *SUMMARY_COLUMNS)
"""The columns every ``library.npz`` has (:func:`flexarm_ros.planner.library.columns`)."""


def checked_columns(cols: dict[str, np.ndarray], where: str, fix: str) -> dict[str, np.ndarray]:
    """``cols`` if every column of :data:`COLUMNS` is there with one row per item."""
    missing = [k for k in COLUMNS if k not in cols]
    rows = {len(c) if c.ndim else -1 for c in cols.values()}
    if missing or len(rows) > 1:
        what = f"no column {missing[0]!r}" if missing else f"columns of {sorted(rows)} rows"
        raise ConfigError(f"{where}: {what}; {fix}")
    return cols


def read_header(path: Path, where: str = "library") -> dict[str, Any]:
    """The ``library.json`` of the library directory ``path``, refused in one
    :class:`ConfigError` line unless it is a bounded regular file holding a JSON object of
    this format and :data:`LIBRARY_VERSION` with a ``robot`` string and ``settings`` per
    preset."""
    at = f"{where} {path}: library.json"
    fix = "use another directory, or re-plan it with flexarm batch"
    with open_regular(path / "library.json", at, MAX_HEADER_BYTES, fix) as fh:
        raw = fh.read()
    try:
        header = json.loads(raw)
    except (ValueError, RecursionError) as exc:
        raise ConfigError(f"{at}: not JSON ({type(exc).__name__}: {exc}); {fix}") from None
    if not isinstance(header, dict):
        raise ConfigError(f"{at}: a JSON {type(header).__name__}, expected an object; {fix}")
    if header.get("format", LIBRARY_FORMAT) != LIBRARY_FORMAT:
        raise ConfigError(f"{at}: format {shown(header.get('format'))} is not a trajectory "
                          f"library; {fix}")
    if header.get("version") != LIBRARY_VERSION:
        raise ConfigError(f"{at}: format version {shown(header.get('version'))}, this flexarm "
                          f"reads version {LIBRARY_VERSION}; {fix}")
    settings = header.get("settings")
    if not isinstance(header.get("family"), dict):
        raise ConfigError(f"{at}: 'family' (the motion family, an object) missing; {fix}")
    if not isinstance(header.get("robot"), str) or not isinstance(settings, dict) or not all(
            isinstance(v, dict) for v in settings.values()):
        raise ConfigError(f"{at}: 'robot' (a string) and 'settings' (an object per preset) "
                          f"missing or of the wrong type; {fix}")
    return header


def _numbers(value: Any) -> bool:
    return isinstance(value, list) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)


def parameter_columns(varied: list[str]) -> list[str]:
    """The parameter columns of a family varying the drives ``varied``."""
    return [f"{d}_{end}_deg" for d in varied for end in ("start", "end")]


def record_problem(r: Any) -> str | None:
    """What makes ``r`` (a parsed journal line) not a record of :func:`plan_item`, or None:
    an object with string ``key``, ``preset`` and ``failure``, ``status`` done or failed,
    numbers :data:`SCALAR_COLUMNS`, and for a done item a ``summary`` with numbers
    :data:`SUMMARY_COLUMNS` and metrics objects, and lists of numbers ``knots_rad`` and
    ``knot_times_s``."""
    if not isinstance(r, dict):
        return f"a JSON {type(r).__name__}, not a record"
    for k in ("key", "preset", "failure"):
        if not isinstance(r.get(k), str):
            return f"{k}: {shown(r.get(k))} is not a string"
    if r.get("status") not in ("done", "failed"):
        return f"status: {shown(r.get('status'))} is not 'done' or 'failed'"
    bad = [k for k in (*SCALAR_COLUMNS, *(k for k in r if str(k).endswith(("_start_deg",
                                                                             "_end_deg"))))
           if not _numbers([r.get(k)])]
    if bad:
        return f"{bad[0]}: {shown(r.get(bad[0]))} is not a number"
    if r["status"] == "failed":
        return None
    summary = r.get("summary")
    if not isinstance(summary, dict) or not _numbers([summary.get(k) for k in SUMMARY_COLUMNS]):
        return "summary: missing or without the numbers " + ", ".join(SUMMARY_COLUMNS)
    for side in ("metrics_before", "metrics_after"):
        m = summary.get(side)
        if not isinstance(m, dict) or not _numbers(list(m.values())):
            return f"summary.{side}: {shown(m)} is not an object of numbers"
    for k in ("knots_rad", "knot_times_s"):
        if not _numbers(r.get(k)):
            return f"{k}: {shown(r.get(k))} is not a list of numbers"
    H, m = r.get("gauss_newton_hessian"), len(r["knots_rad"])
    if not (isinstance(H, list) and len(H) == m and all(_numbers(row) and len(row) == m
                                                         for row in H)):
        return f"gauss_newton_hessian: not a {m} x {m} list of numbers"
    return None
