"""A trajectory library: many compensation problems (eqs. 7-9) of a robot's motion family,
planned once and stored for reuse and for training the learned planner (the paper's conclusion:
the optimisation is too slow for control, but can train a network that is fast enough).

ROS-free and Ray-free: a *grid* (``GRID.yaml``, :func:`load_grid`) lists the items; one item is
a motion of the robot's family (:mod:`flexarm_ros.planner.family`, declared as data in
``config/robots/<robot>/family.yaml``: for the paper arm cycloidal theta1 and theta2 over the
motion time t_k as in section 2) with a payload at P and a planner preset; :func:`plan_item`
plans it with :func:`flexarm_ros.planner.plan` and returns the record to store or the reason it
failed. :class:`Library` is the directory on disk:

* ``library.json``: what the library is (robot fingerprint, motion family, the settings of
  every preset, the format version); a directory of another robot, family or settings is
  refused;
* ``items.jsonl``: the journal, one JSON record per finished item, appended and flushed to disk
  as each finishes (a killed run loses at most the items in flight; a torn last line is ignored);
* ``trajectories/<key>.csv``: the published trajectory of each planned item (written before
  its journal line; the columns of ``flexarm plan``'s trajectory.csv);
* ``library.npz``: the same records as one **columnar** file (numpy's zip of named arrays, no
  pickles: ``numpy.load(path)`` reads it anywhere), rewritten from the journal at the end of a run.

Items are keyed by a hash of their parameters, their preset's settings and the robot
(:func:`item_key`): a re-run skips the finished ones. See docs/planner.md ("Trajectory library").
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from flexarm_ros.description.fields import Fields, finite_number, read_yaml
from flexarm_ros.description.motion import Motion
from flexarm_ros.description.spec import ManipulatorConfig
from flexarm_ros.errors import ConfigError
from flexarm_ros.model.rfe import RfeModel
from flexarm_ros.planner.family import (
    MotionFamily,
    MotionParameters,
    drive_ranges,
    family_from_dict,
    item_payload,
    load_family,
    payload_at_p,  # noqa: F401 (the payload axis: callers import it from the library)
    payload_mass,  # noqa: F401
    sample,
)
from flexarm_ros.planner.files import read_npz
from flexarm_ros.planner.library_format import (
    LIBRARY_FORMAT,
    LIBRARY_VERSION,
    MAX_COLUMNS_BYTES,
    SCALAR_COLUMNS,
    SUMMARY_COLUMNS,
    checked_columns,
    read_header,
    record_problem,
)
from flexarm_ros.planner.search import plan
from flexarm_ros.planner.settings import (
    PRESETS,
    PlanSettings,
    corrected_drives,
    settings_to_dict,
    settings_with_overrides,
)
from flexarm_ros.trajectory import JointTrajectory, validate

MAX_GRID_ITEMS = 10_000
"""Most items (motions x presets) one grid may have, checked before any item is built: the
benchmark library has 500; 10 000 items are hours to days of planning. A larger library is
several grids, each into its own directory."""

MAX_GRID_FILE_BYTES = 2**20
"""Largest grid file read (bytes; a grid is lists and ranges, a few hundred bytes)."""

OVERRIDES = ("method", "knots", "max_evaluations", "tolerance", "step", "sample_rate",
             "max_velocity", "max_acceleration")
"""What a grid may override for every preset: PlanSettings fields, and uniform drive limits
(rad/s, rad/s^2) that the published trajectory must keep."""


@dataclass(frozen=True)
class LibraryItem:
    """A motion and the preset that plans it; ``key`` identifies it in a library."""

    parameters: MotionParameters
    preset: str
    key: str


@dataclass(frozen=True)
class Grid:
    """A parsed grid file: the robot, the settings of each preset, and the items."""

    robot: ManipulatorConfig
    settings: dict[str, PlanSettings]
    items: tuple[LibraryItem, ...]
    family: MotionFamily
    source: str = "<grid>"


# --------------------------------------------------------------------------------------------
# The motion family and the robot
# --------------------------------------------------------------------------------------------
def item_model(base: RfeModel, payload: float) -> RfeModel:
    """``base`` (the robot as its spec has it, its own payload included, :func:`parse_grid`)
    carrying ``payload`` kg more as a point mass at P (:func:`item_payload`; the base itself
    for 0): the model's payload variant, built once per payload."""
    if payload == 0.0:
        return base
    return base.with_payload(item_payload(base.config, payload))


def robot_fingerprint(cfg: ManipulatorConfig) -> str:
    """A hash of everything that defines the arm's dynamics (URDF text, beams, discretisation,
    integrator, gravity, P, the robot's own payload), without where the files were read from
    (the family's payload at P is a parameter of each item): a library or a learned model is
    for this fingerprint only. An arm without an own payload hashes as before the own payload
    joined the base model (its libraries and models keep their meaning); one with it does not
    (a library or model made when the base dropped it is refused as another robot)."""
    return hashlib.sha256(repr(replace(cfg, urdf_source="")).encode()).hexdigest()[:16]


def settings_hash(settings: PlanSettings) -> str:
    return hashlib.sha256(json.dumps(settings_to_dict(settings), sort_keys=True).encode()
                          ).hexdigest()[:16]


def item_key(p: MotionParameters, preset: str, settings: PlanSettings, robot: str) -> str:
    """The identity of an item: a hash of its parameters (rounded to 1e-9), its preset's
    settings and the robot fingerprint."""
    data = {"parameters": [round(float(v), 9) for v in p.values()],
            "preset": preset, "settings": settings_hash(settings), "robot": robot}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


# --------------------------------------------------------------------------------------------
# Grid files
# --------------------------------------------------------------------------------------------
def _values(f: Fields, key: str, default: Sequence[float] | None = None) -> list[float]:
    where = f"{f.path}.{key}"
    values = f.data.get(key, default)
    if values is None:
        raise ConfigError(f"{where}: missing; give a list of values")
    if not isinstance(values, list):
        values = [values]
    if not values:
        raise ConfigError(f"{where}: empty; give at least one value")
    return [finite_number(v, f"{where}.{i}") for i, v in enumerate(values)]


def _check(p: MotionParameters, where: str) -> MotionParameters:
    if not p.duration > 0:
        raise ConfigError(f"{where}.duration: {p.duration!r} must be > 0 s")
    if p.payload < 0:
        raise ConfigError(f"{where}.payload: {p.payload!r} must be >= 0 kg")
    return p


def _bounded(motions: int, presets: int, where: str, what: str) -> None:
    """Refuse ``motions`` x ``presets`` items beyond :data:`MAX_GRID_ITEMS` (before building)."""
    if motions * presets > MAX_GRID_ITEMS:
        raise ConfigError(f"{where}: {what} x {presets} preset(s) = {motions * presets} items, "
                          f"more than MAX_GRID_ITEMS = {MAX_GRID_ITEMS}; split it into grids "
                          "of fewer items, each with its own --out")


def _grid_motions(data: Any, where: str, family: MotionFamily, presets: int = 1,
                  ) -> list[MotionParameters]:
    """The Cartesian product of the listed values: ``drives: {NAME: {start: [...], end:
    [...]}}`` for every varied drive of ``family`` (degrees), ``duration`` (s), ``payload`` (kg);
    at most :data:`MAX_GRID_ITEMS` items with ``presets`` presets (counted before building)."""
    f = Fields(data, where, ("drives", "duration", "payload"))
    given = f.data.get("drives")
    if not isinstance(given, dict) or sorted(given) != sorted(family.varied):
        raise ConfigError(f"{where}.drives: give start and end lists (degrees) for each of the "
                          f"family's varied drives {list(family.varied)}")
    lists = []
    for d in family.varied:
        g = Fields(given[d], f"{where}.drives.{d}", ("start", "end"))
        lists += [[math.radians(v) for v in _values(g, "start")],
                  [math.radians(v) for v in _values(g, "end")]]
    lists += [_values(f, "duration"), _values(f, "payload", [0.0])]
    _bounded(math.prod(map(len, lists)), presets, where,
             " x ".join(str(len(v)) for v in lists) + " values")
    k = len(family.varied)
    return [_check(MotionParameters(family.varied, tuple(c[0:2 * k:2]), tuple(c[1:2 * k:2]),
                                    c[-2], c[-1]), where)
            for c in itertools.product(*lists)]


def _sampled_motions(data: Any, where: str, family: MotionFamily, presets: int = 1,
                     ) -> list[MotionParameters]:
    """``count`` motions drawn uniformly (seeded) from the family's ranges, each replaced by
    the grid's where it gives one (:func:`~flexarm_ros.planner.family.drive_ranges`); at most
    :data:`MAX_GRID_ITEMS` items with ``presets`` presets (checked before drawing)."""
    f = Fields(data, where, ("count", "seed", "drives", "duration", "payload"))
    count = f.integer("count", 0, minimum=1)
    _bounded(count, presets, f"{where}.count", f"{count} motions")
    ranges = drive_ranges(data, where, family.varied, family.ranges)
    return [_check(p, where) for p in sample(family, ranges, count,
                                             f.integer("seed", 0, minimum=0))]


def parse_grid(data: Any, where: str = "grid", base: Path | None = None) -> Grid:
    """A :class:`Grid` from a grid mapping (see docs/planner.md, "Trajectory library"):
    ``robot`` (a robot directory; default the paper arm), ``family`` (its motion family file;
    default ``family.yaml`` in the robot directory), ``n``, ``presets`` (list of
    :data:`PRESETS` names), ``overrides`` (:data:`OVERRIDES` applied to every preset) and either
    ``grid`` (lists: every combination) or ``sample`` (``count``, ``seed``, and ranges that
    replace the family's)."""
    from flexarm_ros.description.paths import default_config_dir
    from flexarm_ros.description.spec import PAPER_ARM, load_manipulator

    f = Fields(data, where, ("description", "robot", "family", "n", "presets", "overrides",
                              "grid", "sample"))

    def relative(value: Any) -> Path:
        path = Path(str(value))
        return path if path.is_absolute() or base is None else base / path

    robot_dir = (relative(f.data["robot"]) if f.has("robot") else
                 (default_config_dir() / PAPER_ARM).parent)
    robot_dir = robot_dir if robot_dir.is_dir() else robot_dir.parent
    cfg = load_manipulator(robot_dir / "flexible.yaml")  # its own payload is part of the arm
    if f.has("n"):
        cfg = cfg.with_flexible(n=f.integer("n", 0, minimum=0))
    presets = f.data.get("presets", ["paper"])
    presets = [presets] if isinstance(presets, str) else presets
    if not isinstance(presets, list) or not presets or any(p not in PRESETS for p in presets):
        raise ConfigError(f"{where}.presets: {presets!r} must be a list of {sorted(PRESETS)}")
    o = Fields(f.sub("overrides") or {}, f"{where}.overrides", OVERRIDES)
    given: dict[str, Any] = {
        "method": o.data.get("method"),
        "knots": o.integer("knots", 0, minimum=2) if o.has("knots") else None,
        "max_evaluations": o.integer("max_evaluations", 0, minimum=1)
        if o.has("max_evaluations") else None,
        **{k: o.optional_number(k, positive=True) for k in (
            "tolerance", "step", "sample_rate", "max_velocity", "max_acceleration")}}
    from flexarm_ros.model import build_model

    robot_model = build_model(cfg)  # the drives each preset corrects, by name (stored so)
    family = load_family(robot_dir, tuple(robot_model.drive_names),
                         tuple(robot_model.prismatic_drives),
                         relative(f.data["family"]) if f.has("family") else None)
    try:
        settings = {p: settings_with_overrides(PRESETS[p], {
            **given, "drives": corrected_drives(robot_model, PRESETS[p])}) for p in presets}
    except ConfigError as exc:
        raise ConfigError(f"{where}.overrides: {exc}") from exc
    if f.has("grid") == f.has("sample"):
        raise ConfigError(f"{where}: give either 'grid' (lists of values) or 'sample' (ranges)")
    motions = (_grid_motions(f.sub("grid"), f"{where}.grid", family, len(presets))
               if f.has("grid") else
               _sampled_motions(f.sub("sample"), f"{where}.sample", family, len(presets)))
    fp = robot_fingerprint(cfg)
    items = tuple(LibraryItem(m, p, item_key(m, p, settings[p], fp))
                  for m, p in itertools.product(motions, presets))
    return Grid(cfg, settings, items, family)


def load_grid(path: str | Path) -> Grid:
    """:func:`parse_grid` of a grid YAML file (a relative ``robot`` is relative to the file)."""
    p = Path(path)
    if p.is_file() and p.stat().st_size > MAX_GRID_FILE_BYTES:
        raise ConfigError(f"--grid: {str(p)!r} has {p.stat().st_size} bytes, more than "
                          f"MAX_GRID_FILE_BYTES = {MAX_GRID_FILE_BYTES}; a grid lists values "
                          "and ranges, split a larger one")
    grid = parse_grid(read_yaml(p, "grid file"), where=f"grid({p.name})", base=p.parent)
    return replace(grid, source=str(p))


# --------------------------------------------------------------------------------------------
# One item
# --------------------------------------------------------------------------------------------
def gauss_newton_hessian(model: RfeModel, motion: Motion, settings: PlanSettings, x: np.ndarray,
                         ) -> np.ndarray:
    """J^T J at the decision vector ``x``: J the Jacobian of the residual vector (the objective
    F = |r|^2 of eqs. 8-9 on the search's grid, limit penalties included) by the forward
    sensitivities (:meth:`Problem.jacobian`, one pass). Near the optimum x*,
    F(x) - F(x*) ~ (x - x*)^T J^T J (x - x*): the metric in which the learned planner's error
    costs objective (:func:`flexarm_ros.planner.learned.fit`); directions the objective does not
    see, along which the optimiser's x* wanders from motion to motion, weigh nothing."""
    from flexarm_ros.planner.problem import Problem

    J = Problem(model, motion, settings, rigid=model.rigid).jacobian(np.asarray(x, float))
    return J.T @ J


@dataclass
class ItemOutcome:
    """What planning one item gives: its record (plain data, see :func:`plan_item`) and the
    published trajectory (None if it failed)."""

    record: dict[str, Any]
    trajectory: JointTrajectory | None = None
    trajectory_csv: str | None = None  # the trajectory's CSV text, made by a batch's worker


def plan_item(base: RfeModel, settings: Mapping[str, PlanSettings], family: MotionFamily,
              item: LibraryItem) -> ItemOutcome:
    """Plan ``item`` (a motion of ``family``) on ``base`` (its payload at P on top of the robot's own) with
    ``settings[item.preset]`` and check
    the published trajectory against the drive limits. Never raises for a bad item: the record
    then has ``status: failed`` and the ``failure`` reason (exception type and message).

    The record: ``key``, ``preset``, ``status``, ``failure``, the parameters in degrees/s/kg,
    ``wall_time_s`` (of this item, planning and scoring), and for a planned item the
    ``summary`` of :meth:`PlanResult.summary` (knot times, decisive values, objective and
    metrics before/after, all of the step-converged, re-simulated published trajectories),
    ``knots_rad`` (the decision vector: the decisive values drive by drive) and
    ``knot_times_s``."""
    start = time.perf_counter()
    record: dict[str, Any] = {"key": item.key, "preset": item.preset,
                              **item.parameters.degrees()}
    try:
        s = settings[item.preset]
        model, motion = item_model(base, item.parameters.payload), family.motion(item.parameters)
        result = plan(model, motion, s)
        validate(result.trajectory, s.limits)
    except Exception as exc:  # a failed item is recorded, never ends the batch
        record.update(status="failed", failure=f"{type(exc).__name__}: {exc}",
                      wall_time_s=time.perf_counter() - start)
        return ItemOutcome(record)
    x = np.concatenate([result.decisive_values[d] for d in s.drives])
    record.update(status="done", failure="", knots_rad=x.tolist(),
                  knot_times_s=result.knot_times.tolist(), summary=result.summary(),
                  gauss_newton_hessian=gauss_newton_hessian(model, motion, s, x).tolist(),
                  wall_time_s=time.perf_counter() - start)
    return ItemOutcome(record, result.trajectory)


# --------------------------------------------------------------------------------------------
# The library directory
# --------------------------------------------------------------------------------------------
@dataclass
class Library:
    """A library directory (see the module docstring): :meth:`open` it for a grid, :meth:`add`
    each finished item, :meth:`write_columns` at the end; :meth:`records` reads the journal."""

    path: Path
    finished: dict[str, dict[str, Any]] = field(default_factory=dict)
    dropped: int = 0  # bytes of a torn last journal line moved to items.torn at open

    @property
    def journal(self) -> Path:
        return self.path / "items.jsonl"

    @property
    def columns_file(self) -> Path:
        return self.path / "library.npz"

    @classmethod
    def open(cls, path: str | Path, grid: Grid | None = None) -> Library:
        """The library at ``path`` (created for ``grid`` if new). With a ``grid``, a library of
        another robot or other settings for a preset is refused, and a torn last journal line
        (a run killed while writing it) is moved to ``items.torn`` (:attr:`dropped` says how
        many bytes) so that the next record starts on a line of its own. Any library of
        another format version, or whose ``library.json`` or journal is not one, is refused
        with one :class:`ConfigError` line."""
        p = Path(path)
        header_file = p / "library.json"
        if grid is not None:
            header = {"format": LIBRARY_FORMAT, "version": LIBRARY_VERSION,
                      "robot": robot_fingerprint(grid.robot), "family": grid.family.to_dict(),
                      "robot_source": grid.robot.urdf_source,
                      "settings": json.loads(json.dumps(
                          {k: settings_to_dict(v) for k, v in grid.settings.items()}))}
            if header_file.exists():
                old = read_header(p, "--out")
                if old["robot"] != header["robot"]:
                    raise ConfigError(f"--out {p}: holds a library of robot {old['robot']!r}, "
                                      f"this grid's is {header['robot']!r}; use another directory")
                if family_from_dict(old["family"]).fingerprint() != grid.family.fingerprint():
                    raise ConfigError(f"--out {p}: holds a library of another motion family "
                                      f"({old['family'].get('source')}); use another directory")
                for preset, s in header["settings"].items():
                    if preset in old["settings"] and old["settings"][preset] != s:
                        raise ConfigError(f"--out {p}: its preset {preset!r} was planned with "
                                          "other settings; use another directory")
                header["settings"] = {**old["settings"], **header["settings"]}
            p.mkdir(parents=True, exist_ok=True)
            (p / "trajectories").mkdir(exist_ok=True)
            tmp = header_file.with_suffix(".tmp")
            tmp.write_text(json.dumps(header, indent=2))
            os.replace(tmp, header_file)
        elif not header_file.exists():
            raise ConfigError(f"library {p}: no library.json; make one with flexarm batch")
        else:
            read_header(p)
        lib = cls(p)
        if grid is not None:
            lib.dropped = lib._drop_torn_tail()
        lib.finished = {r["key"]: r for r in lib.records()}
        return lib

    def header(self) -> dict[str, Any]:
        """``library.json``, checked (:func:`read_header`)."""
        return read_header(self.path)

    def records(self) -> list[dict[str, Any]]:
        """The journal's records, in the order they finished (the last of equal keys wins). A
        line that is not JSON (torn by a killed run) is skipped: its item is planned again. A
        line that is JSON but not a record (:func:`record_problem`) is refused with one
        :class:`ConfigError` line naming it."""
        if not self.journal.is_file():
            return []
        out: dict[str, dict[str, Any]] = {}
        with open(self.journal, "rb") as fh:
            for number, line in enumerate(fh, 1):
                try:
                    r = json.loads(line)
                except (ValueError, RecursionError):
                    continue
                problem = record_problem(r)
                if problem:
                    raise ConfigError(f"library {self.path}: items.jsonl line {number}: "
                                      f"{problem}; delete that line (flexarm batch plans its "
                                      "item again)")
                out[r["key"]] = r
        return list(out.values())

    def _drop_torn_tail(self) -> int:
        """Cut the journal after its last newline; the bytes cut (a line torn by a kill) are
        appended to ``items.torn``. Returns their number (0: nothing torn)."""
        if not self.journal.is_file():
            return 0
        with open(self.journal, "rb+") as fh:
            end = fh.seek(0, os.SEEK_END)
            if end == 0 or (fh.seek(end - 1), fh.read(1))[1] == b"\n":
                return 0
            keep = end
            while keep > 0:  # back to the last newline, 64 kB at a time
                start = max(0, keep - 65536)
                fh.seek(start)
                i = fh.read(keep - start).rfind(b"\n")
                keep = start + i + 1 if i >= 0 else start
                if i >= 0:
                    break
            fh.seek(keep)
            torn = fh.read()
            with open(self.path / "items.torn", "ab") as side:
                side.write(torn + b"\n")
                side.flush()
                os.fsync(side.fileno())
            fh.truncate(keep)
            fh.flush()
            os.fsync(fh.fileno())
        return len(torn)

    def trajectory_path(self, key: str) -> Path:
        return self.path / "trajectories" / f"{key}.csv"

    def add(self, outcome: ItemOutcome) -> None:
        """Store a finished item: its trajectory (written to a temporary file and renamed),
        then its journal line, flushed and synced to disk."""
        r = dict(outcome.record)
        if outcome.trajectory is not None or outcome.trajectory_csv is not None:
            final = self.trajectory_path(r["key"])
            tmp = final.with_suffix(".tmp")
            text = (outcome.trajectory_csv if outcome.trajectory_csv is not None
                    else outcome.trajectory.csv_text())
            with open(tmp, "w", newline="") as fh:
                fh.write(text)
            os.replace(tmp, final)
            r["trajectory"] = str(final.relative_to(self.path))
        with open(self.journal, "ab+") as fh:  # on a line of its own, whatever came before
            end = fh.seek(0, os.SEEK_END)
            torn = end > 0 and (fh.seek(end - 1), fh.read(1))[1] != b"\n"
            fh.write((b"\n" if torn else b"") + json.dumps(r).encode() + b"\n")
            fh.flush()
            os.fsync(fh.fileno())
        self.finished[r["key"]] = r

    def write_columns(self) -> Path:
        """Rewrite ``library.npz`` from the journal: one array per column, one row per item
        (:func:`columns`)."""
        cols = columns(self.records())
        tmp = self.path / "library.tmp.npz"
        np.savez_compressed(tmp, **cols)
        os.replace(tmp, self.columns_file)
        return self.columns_file


def columns(records: Iterable[dict[str, Any]]) -> dict[str, np.ndarray]:
    """The records as columns: strings ``key``, ``preset``, ``status``, ``failure``,
    ``trajectory`` and ``summary_json``; floats :data:`SCALAR_COLUMNS` and the parameters
    (``<drive>_start_deg``, ``<drive>_end_deg``),
    :data:`SUMMARY_COLUMNS` (NaN for a failed item) and ``before.<metric>``/``after.<metric>``
    (the summary's metrics_before/after); ``knots_rad`` and ``knot_times_s`` as 2-D arrays padded
    with NaN to the widest item; ``gauss_newton_hessian`` (items, width, width) likewise."""
    records = list(records)
    n = len(records)
    out: dict[str, np.ndarray] = {
        k: np.array([str(r.get(k, "")) for r in records], dtype=str)
        for k in ("key", "preset", "status", "failure", "trajectory")}
    out["summary_json"] = np.array([json.dumps(r.get("summary")) for r in records], dtype=str)
    params = sorted({k for r in records for k in r if k.endswith(("_start_deg", "_end_deg"))})
    for k in (*SCALAR_COLUMNS, *params):
        out[k] = np.array([float(r.get(k, np.nan)) for r in records], dtype=float)
    for k in SUMMARY_COLUMNS:
        out[k] = np.array([float(r["summary"][k]) if r.get("summary") else np.nan
                           for r in records], dtype=float)
    for side in ("before", "after"):
        names = sorted({m for r in records if r.get("summary")
                        for m in r["summary"][f"metrics_{side}"]})
        for m in names:
            out[f"{side}.{m}"] = np.array(
                [float(r["summary"][f"metrics_{side}"].get(m, np.nan)) if r.get("summary")
                 else np.nan for r in records], dtype=float)
    for k in ("knots_rad", "knot_times_s"):
        width = max([len(r.get(k, [])) for r in records] + [0])
        a = np.full((n, width), np.nan)
        for i, r in enumerate(records):
            v = r.get(k, [])
            a[i, :len(v)] = v
        out[k] = a
    width = out["knots_rad"].shape[1]
    H = np.full((n, width, width), np.nan)
    for i, r in enumerate(records):
        h = np.asarray(r.get("gauss_newton_hessian", []), dtype=float)
        if h.ndim == 2 and h.size:
            H[i, :len(h), :len(h)] = h
    out["gauss_newton_hessian"] = H
    return out


def read_columns(path: str | Path) -> dict[str, np.ndarray]:
    """The columns of a library directory's ``library.npz``, rebuilt from the journal first if
    the journal is newer (e.g. after a killed run) or the file is not a library's columns
    (truncated, edited); without a journal such a file is refused in one line."""
    lib = Library.open(path)
    has_journal = lib.journal.is_file()
    if not lib.columns_file.is_file() or (
            has_journal and lib.columns_file.stat().st_mtime < lib.journal.stat().st_mtime):
        lib.write_columns()
    where = f"library {lib.path}: library.npz"
    fix = "delete it (flexarm batch rebuilds it from items.jsonl)"
    try:
        return checked_columns(read_npz(lib.columns_file, where, MAX_COLUMNS_BYTES, fix),
                                where, fix)
    except ConfigError:
        if not has_journal:
            raise
    lib.write_columns()
    return checked_columns(read_npz(lib.columns_file, where, MAX_COLUMNS_BYTES, fix), where, fix)


