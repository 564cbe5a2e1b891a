"""Files as an attacker would write them (issue 24, the file side): every bad learned-model file
is refused by :meth:`LearnedPlanner.load` with one ConfigError line naming the file and the
field, and by ``flexarm plan --method learned`` with exit 2 and one line; a FIFO does not block
and a zip bomb is refused before it inflates.

The truth: a valid model file built here (the paper arm at n = 2, a linear map) that loads; each
bad file is that file with one thing broken; memory is counted by tracemalloc (numpy's and
zlib's buffers are traced), not by time.
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
import tracemalloc
import zipfile
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flexarm_ros.cli import main
from flexarm_ros.description.spec import paper_config
from flexarm_ros.errors import ConfigError
from flexarm_ros.planner.learned import FORMAT, LEARNED_VERSION, LearnedPlanner
from flexarm_ros.planner.library import robot_fingerprint
from flexarm_ros.planner.settings import PRESETS, settings_to_dict

N = 2


@pytest.fixture(scope="module")
def cfg():
    return paper_config().with_flexible(n=N)


def valid_arrays(cfg) -> dict[str, Any]:
    """The arrays of a valid model file: a linear map (7 monomials of the paper family's 6
    inputs) to the 5 decisive values of the paper preset (theta2, n3 = 5)."""
    from flexarm_ros.model import build_model
    from flexarm_ros.planner.family import load_family

    model = build_model(cfg)
    family = load_family(Path(cfg.urdf_source).parent, tuple(model.drive_names))
    settings = replace(PRESETS["paper"], drives=("theta2",))
    meta = {"format": FORMAT, "version": LEARNED_VERSION, "robot": robot_fingerprint(cfg),
            "robot_source": cfg.urdf_source, "n": N, "preset": "paper",
            "settings": settings_to_dict(settings), "family": family.to_dict(),
            "features": family.feature_names(), "report": {"validation_rms_deg": 0.1}}
    return {"coefficients": np.full((7, 5), 1e-3),
            "exponents": np.vstack([np.zeros(6), np.eye(6)]).astype(np.int64),
            "low": np.array([0.0, 60.0, 40.0, -10.0, 3.0, 0.0]),
            "high": np.array([0.0, 120.0, 50.0, 10.0, 4.0, 10.0]), "meta": meta}


def write_npz(path: Path, arrays: dict[str, Any]) -> Path:
    """``arrays`` as a model file (``meta``: JSON of a dict or list, or an array as given)."""
    out = dict(arrays)
    if "meta" in out and not isinstance(out["meta"], np.ndarray):
        out["meta"] = np.array(json.dumps(out["meta"]))
    with open(path, "wb") as fh:
        np.savez(fh, **out)
    return path


def write_zip(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name, data)
    return path


def npy_bytes(array: np.ndarray, shape: tuple[int, ...] | None = None) -> bytes:
    """``array`` as .npy bytes; with ``shape`` the header claims that shape instead."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": np.lib.format.dtype_to_descr(
        array.dtype), "fortran_order": False, "shape": shape or array.shape})
    return buf.getvalue() + array.tobytes()


def with_meta(cfg, **changes: Any) -> dict[str, Any]:
    a = valid_arrays(cfg)
    a["meta"] = {**a["meta"], **changes}
    return a


def bad_files(d: Path, cfg) -> dict[str, tuple[Path, str]]:
    """Each bad file and a word its refusal must name (the field or the problem)."""
    good = write_npz(d / "good.npz", valid_arrays(cfg))
    raw = good.read_bytes()
    files: dict[str, tuple[Path, str]] = {}

    def add(name: str, path: Path, word: str) -> None:
        files[name] = (path, word)

    (d / "empty.npz").write_bytes(b"")
    add("empty", d / "empty.npz", "not a readable .npz")
    (d / "truncated.npz").write_bytes(raw[: len(raw) // 2])
    add("truncated", d / "truncated.npz", "not a readable .npz")
    (d / "text.npz").write_text("coefficients: [1, 2]\n")
    add("text", d / "text.npz", "not a readable .npz")
    (d / "dir.npz").mkdir()
    add("directory", d / "dir.npz", "is a directory")
    os.mkfifo(d / "fifo.npz")
    add("fifo", d / "fifo.npz", "is not a regular file")
    add("missing", d / "missing.npz", "cannot open")
    a = valid_arrays(cfg)
    a["meta"] = [1, 2]
    add("meta list", write_npz(d / "meta_list.npz", a), "meta: a JSON list")
    a = valid_arrays(cfg)
    del a["meta"]["settings"]
    add("no settings", write_npz(d / "no_settings.npz", a), "meta.settings")
    add("settings list", write_npz(d / "settings_list.npz", with_meta(cfg, settings=[1])),
        "meta.settings")
    bad = {**valid_arrays(cfg)["meta"]["settings"], "knots": 1}
    add("settings invalid", write_npz(d / "settings_bad.npz", with_meta(cfg, settings=bad)),
        "meta.settings")
    add("version 99", write_npz(d / "v99.npz", with_meta(cfg, version=99)), "version 99")
    add("format", write_npz(d / "format.npz", with_meta(cfg, format="pickle")), "meta.format")
    add("robot", write_npz(d / "robot.npz", with_meta(cfg, robot=7)), "meta.robot")
    add("report", write_npz(d / "report.npz", with_meta(cfg, report=[1])), "meta.report")
    a = valid_arrays(cfg)
    a["meta"] = np.array("{not json")
    add("meta not json", write_npz(d / "meta_text.npz", a), "meta: not JSON")
    a = valid_arrays(cfg)
    a["meta"] = np.array("[" * 100_000 + "]" * 100_000)
    add("meta deep", write_npz(d / "meta_deep.npz", a), "meta: not JSON")
    a = valid_arrays(cfg)
    del a["meta"]
    add("no meta", write_npz(d / "no_meta.npz", a), "'meta'")
    for name, key, value, word in [
        ("coefficients columns", "coefficients", np.zeros((7, 4)), "coefficients: shape"),
        ("coefficients 1-D", "coefficients", np.zeros(30), "coefficients: shape"),
        ("exponents rows", "exponents", np.zeros((7, 5), dtype=np.int64), "exponents: shape"),
        ("low shape", "low", np.zeros(4), "low: shape"),
        ("nan", "coefficients", np.full((6, 5), np.nan), "coefficients: 30 values are NaN"),
        ("inf range", "high", np.array([1.0, 1.0, 1.0, np.inf, 1.0, 1.0]),
         "high: 1 values are NaN"),
        ("negative exponents", "exponents", -np.ones((6, 5), dtype=np.int64), "exponents: range"),
        ("float exponents", "exponents", np.zeros((6, 5)), "exponents: dtype"),
        ("text coefficients", "coefficients", np.full((6, 5), "x"), "coefficients: dtype"),
        ("low > high", "low", np.full(6, 1e3), "low/high"),
    ]:
        a = valid_arrays(cfg)
        a[key] = value
        add(name, write_npz(d / f"{name.replace(' ', '_')}.npz", a), word)
    a = valid_arrays(cfg)
    a["coefficients"] = np.array([None, 1], dtype=object)
    with open(d / "pickle.npz", "wb") as fh:
        np.savez(fh, **{k: (np.array(json.dumps(v)) if k == "meta" else v) for k, v in a.items()})
    add("object dtype", d / "pickle.npz", "dtype object")
    # 40 MB of zeros in a 40 kB member: refused by its declared size, before inflating
    add("zip bomb", write_zip(d / "bomb.npz", {"coefficients.npy": npy_bytes(
        np.zeros(5_000_000))}), "inflates to")
    # a header claiming 10^12 values over 8 bytes of data: refused before numpy allocates
    add("lying header", write_zip(d / "lying.npz", {"coefficients.npy": npy_bytes(
        np.zeros(1), shape=(10**12,))}), "coefficients: shape (1000000000000,) needs")
    add("not npy member", write_zip(d / "member.npz", {"evil.py": b"import os"}), "'evil.py'")
    return files


@pytest.fixture(scope="module")
def hostile(tmp_path_factory, cfg):
    d = tmp_path_factory.mktemp("hostile_models")
    return d, bad_files(d, cfg)


def test_the_valid_model_file_loads(hostile, cfg):
    d, _ = hostile
    model = LearnedPlanner.load(d / "good.npz", cfg)
    assert model.coefficients.shape == (7, 5) and model.settings.knots == 5


def test_every_bad_model_file_is_one_config_error_naming_the_file_and_field(hostile, cfg):
    _, files = hostile
    assert len(files) >= 22
    for name, (path, word) in files.items():
        with pytest.raises(ConfigError) as info:
            LearnedPlanner.load(path, cfg)
        text = str(info.value)
        assert "\n" not in text, name
        assert text.startswith(f"--model {path}") and word in text, (name, text)
        assert "flexarm train" in text, (name, text)  # the fix


def test_the_cli_refuses_every_bad_model_file_with_exit_2_and_one_line(hostile, capsys, tmp_path):
    _, files = hostile
    for name, (path, word) in files.items():
        if name == "fifo":
            continue  # as a subprocess below: a blocking open would hang this test
        with pytest.raises(SystemExit) as info:
            main(["plan", "--method", "learned", "--model", str(path), "--n", str(N),
                  "--out", str(tmp_path / "o")])
        err = capsys.readouterr().err.strip().splitlines()
        assert info.value.code == 2, name
        assert len(err) == 1 and err[0].startswith(f"flexarm: error: --model {path}"), (name, err)
        assert word in err[0], (name, err)


def test_a_fifo_model_does_not_block_the_cli(hostile, tmp_path):
    _, files = hostile
    run = subprocess.run([sys.executable, "-m", "flexarm_ros.cli", "plan", "--method", "learned",
                          "--model", str(files["fifo"][0]), "--n", str(N), "--out",
                          str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 2 and len(lines) == 1, run.stderr
    assert lines[0].startswith("flexarm: error: --model ") and "not a regular file" in lines[0]


def test_a_zip_bomb_is_refused_before_it_inflates(hostile, cfg):
    _, files = hostile
    path = files["zip bomb"][0]
    assert path.stat().st_size < 100_000
    tracemalloc.start()
    try:
        with pytest.raises(ConfigError, match="inflates to 40000128 bytes"):
            LearnedPlanner.load(path, cfg)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 1_000_000  # the 40 MB were never allocated


# --------------------------------------------------------------------------------------------
# The library directory: journal, library.json, library.npz
# --------------------------------------------------------------------------------------------
CHEAP = {"n": N, "presets": ["paper"], "overrides": {"method": "least-squares", "step": 0.01}}


def small_grid(count: int):
    from flexarm_ros.planner.library import parse_grid

    ends = [30.0 + 10.0 * i for i in range(count)]
    return parse_grid({**CHEAP, "grid": paper_grid([0.0], ends, [45.0], [46.0], [2.0], [0.0])})


def fake_record(key: str) -> dict[str, Any]:
    """A record as :func:`plan_item` writes one for a planned item (numbers made up)."""
    metrics = {"F_paper_m2": 1e-4, "rms_3d_error_m": 1e-3, "step_s": 0.005}
    return {"key": key, "preset": "paper", "theta1_start_deg": 0.0, "theta1_end_deg": 30.0,
            "theta2_start_deg": 45.0, "theta2_end_deg": 46.0, "duration_s": 2.0,
            "payload_kg": 0.0, "status": "done", "failure": "", "wall_time_s": 0.5,
            "knots_rad": [0.01] * 5, "knot_times_s": [0.4, 0.8, 1.2, 1.6, 2.0],
            "gauss_newton_hessian": np.eye(5).tolist(),
            "summary": {"objective_before": 2.0, "objective_after": 1.0,
                        "reduction_percent": 50.0, "evaluations": 10, "search_time_s": 0.4,
                        "search_objective": 1.0, "metrics_before": metrics,
                        "metrics_after": metrics}}


def fake_library(path: Path, count: int = 3) -> Path:
    """A library directory of ``count`` made-up planned records (no planning)."""
    from flexarm_ros.planner.library import ItemOutcome, Library

    grid = small_grid(count)
    lib = Library.open(path, grid)
    for item in grid.items:
        lib.add(ItemOutcome(fake_record(item.key)))
    lib.write_columns()
    return path


def train_fails_with_one_line(capsys, library: Path, tmp_path: Path) -> str:
    with pytest.raises(SystemExit) as info:
        main(["train", str(library), "--out", str(tmp_path / "m.npz"), "--n", str(N)])
    err = capsys.readouterr().err.strip().splitlines()
    assert info.value.code == 2 and len(err) == 1 and err[0].startswith("flexarm: error: "), err
    return err[0]


def test_a_torn_last_journal_line_loses_no_later_record(tmp_path):
    """The issue's case (resume said 8 planned, library.npz held 47 of 48): the first record
    appended after a torn line was glued onto it and lost."""
    from flexarm_ros.planner.batch import run_serial
    from flexarm_ros.planner.library import Library, read_columns

    grid, out = small_grid(3), tmp_path / "lib"
    first = run_serial(grid, out, write=lambda line: None)
    assert first.planned == 3
    journal = out / "items.jsonl"
    text = journal.read_bytes()
    torn = text[: text.rstrip(b"\n").rfind(b"\n") + 1 + 40]  # the last record cut after 40 bytes
    journal.write_bytes(torn)
    lines = []
    again = run_serial(grid, out, write=lines.append)
    assert (again.skipped, again.planned) == (2, 1)
    cols = read_columns(out)
    assert sorted(cols["key"]) == sorted(it.key for it in grid.items)  # 3 of 3, none lost
    assert len(Library.open(out).records()) == 3
    assert any("items.jsonl" in line and "40 bytes" in line for line in lines), lines
    assert (out / "items.torn").read_bytes() == torn[-40:] + b"\n"  # what was dropped, kept


def test_an_append_after_a_torn_line_starts_a_line_of_its_own(tmp_path):
    from flexarm_ros.planner.library import ItemOutcome, Library

    lib = Library.open(fake_library(tmp_path / "lib", 1))
    with open(lib.journal, "ab") as fh:
        fh.write(b'{"key": "torn')  # torn after this process opened the library
    lib.add(ItemOutcome(fake_record("next")))
    assert [r["key"] for r in Library.open(lib.path).records()][-1] == "next"


@pytest.mark.parametrize("line, field", [
    ("[1, 2]", "a JSON list"), ('"text"', "a JSON str"), ("null", "a JSON NoneType"),
    ('{"key": 3}', "key: 3"), ('{"key": "k", "preset": "paper", "failure": ""}', "status"),
    ('{"key": "k", "preset": "paper", "failure": "", "status": "done"}', "duration_s"),
    (json.dumps({**fake_record("k"), "theta1_end_deg": "x"}), "theta1_end_deg"),
    (json.dumps({**fake_record("k"), "gauss_newton_hessian": [[1]]}), "gauss_newton_hessian"),
    (json.dumps({**fake_record("k"), "summary": [1]}), "summary"),
    (json.dumps({**fake_record("k"), "knots_rad": "x"}), "knots_rad"),
])
def test_a_journal_line_that_is_json_but_not_a_record_is_one_line(tmp_path, capsys, line, field):
    lib = fake_library(tmp_path / "lib")
    with open(lib / "items.jsonl", "a") as fh:
        fh.write(line + "\n")
    message = train_fails_with_one_line(capsys, lib, tmp_path)
    assert "items.jsonl line 4: " in message and field in message, message


@pytest.mark.parametrize("header, field", [
    ("[1, 2]", "a JSON list"), ("{not json", "not JSON"), ('{"version": 2}', "'family'"),
    (None, "version 99"), ("", "not JSON"),
])
def test_a_bad_library_json_is_one_line(tmp_path, capsys, header, field):
    lib = fake_library(tmp_path / "lib")
    if header is None:  # a library of a format version this flexarm does not know
        data = json.loads((lib / "library.json").read_text())
        header = json.dumps({**data, "version": 99})
    (lib / "library.json").write_text(header)
    message = train_fails_with_one_line(capsys, lib, tmp_path)
    assert "library.json" in message and field in message, message


def test_a_truncated_library_npz_is_rebuilt_from_the_journal_or_refused(tmp_path, capsys):
    from flexarm_ros.planner.library import read_columns

    lib = fake_library(tmp_path / "lib")
    npz = lib / "library.npz"
    npz.write_bytes(npz.read_bytes()[:100])
    os.utime(npz, (2e9, 2e9))  # newer than the journal: only its content says it is bad
    assert len(read_columns(lib)["key"]) == 3  # rebuilt from items.jsonl
    npz.write_bytes(npz.read_bytes()[:100])
    (lib / "items.jsonl").unlink()  # nothing to rebuild it from
    with pytest.raises(ConfigError, match=r"library\.npz: not a readable \.npz .*delete it"):
        read_columns(lib)
    message = train_fails_with_one_line(capsys, lib, tmp_path)
    assert "library.npz" in message


# --------------------------------------------------------------------------------------------
# Grids: the item count bounded before any item is built
# --------------------------------------------------------------------------------------------
TEN = [float(v) for v in range(30, 40)]
RANGES = {"drives": {"theta1": {"start": [0.0, 0.0], "travel": [60.0, 120.0]},
                     "theta2": {"start": [40.0, 50.0], "end": [40.0, 50.0]}},
          "duration": [3.0, 4.0]}


def paper_grid(theta1_start: list, theta1_end: list, theta2_start: list, theta2_end: list,
               duration: list, payload: list) -> dict:
    """A ``grid:`` of the paper arm's family (config/robots/paper_arm/family.yaml), degrees."""
    return {"drives": {"theta1": {"start": theta1_start, "end": theta1_end},
                       "theta2": {"start": theta2_start, "end": theta2_end}},
            "duration": duration, "payload": payload}


@pytest.mark.parametrize("content", [
    pytest.param({"grid": paper_grid(TEN, TEN, TEN, TEN, TEN, TEN)}, id="1e6"),
    pytest.param({"sample": {"count": 10**8, **RANGES}}, id="count 1e8"),
    pytest.param({"grid": paper_grid([0.0], TEN, TEN, TEN, TEN, [0.0, 1.0])},
                 id="just over grid"),
    pytest.param({"sample": {"count": 10_001, **RANGES}}, id="just over count"),
    pytest.param({"presets": ["paper", "full"], "sample": {"count": 5001, **RANGES}},
                 id="just over presets"),
])
def test_a_grid_beyond_max_grid_items_is_refused_before_building_items(content):
    from flexarm_ros.planner.library import MAX_GRID_ITEMS, parse_grid

    tracemalloc.start()
    try:
        with pytest.raises(ConfigError, match=f"MAX_GRID_ITEMS = {MAX_GRID_ITEMS}") as info:
            parse_grid({**CHEAP, **content})
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert "\n" not in str(info.value) and "split it" in str(info.value)
    assert peak < 20_000_000  # the model built for the presets, no items


def test_flexarm_batch_refuses_a_huge_grid_in_one_line(tmp_path, capsys):
    import yaml

    bad = tmp_path / "huge.yaml"
    bad.write_text(yaml.safe_dump({**CHEAP, "sample": {"count": 100_000_000, **RANGES}}))
    with pytest.raises(SystemExit) as info:
        main(["batch", "--grid", str(bad), "--out", str(tmp_path / "lib"), "--workers", "0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert info.value.code == 2 and len(err) == 1, err
    assert "sample.count" in err[0] and "MAX_GRID_ITEMS" in err[0]
    assert not (tmp_path / "lib").exists()


# --------------------------------------------------------------------------------------------
# Signals: flexarm ends on SIGTERM as on Ctrl-C, and takes the Ray it started with it
# --------------------------------------------------------------------------------------------
def session_processes(sid: int) -> dict[int, str]:
    """The command lines of the live processes of session ``sid`` by pid (a run started with
    ``start_new_session``: its pid; Ray's processes stay in the driver's session)."""
    out = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            if os.getsid(int(entry)) != sid:
                continue
            stat = Path(f"/proc/{entry}/stat").read_text()
            if stat.rsplit(")", 1)[1].split()[0] == "Z":
                continue  # a zombie is gone, only its exit status is left
            out[int(entry)] = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (ProcessLookupError, FileNotFoundError, PermissionError):
            continue
    return out


def signalled_run(args: list[str], started: Callable[[str], bool], sig: int, log: Path,
                  ) -> tuple[int, list[str], int]:
    """Run ``flexarm ARGS`` in a session of its own (stderr into ``log``), send ``sig`` to it
    (its pid only) once ``started(stderr so far)``, and return its exit code, stderr lines and
    its session's process count at that moment; then wait (up to 20 s) for the session to
    empty, and kill and fail on what is left."""
    with open(log, "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "flexarm_ros.cli", *args],
                                stdout=subprocess.DEVNULL, stderr=err, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while proc.poll() is None and not started(log.read_text()) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before the signal"
        running = len(session_processes(proc.pid))
        proc.send_signal(sig)
        proc.wait(timeout=120)
        return proc.returncode, log.read_text().strip().splitlines(), running
    finally:
        for _ in range(200):  # Ray's processes leave within a few seconds of the driver
            if not session_processes(proc.pid):
                break
            time.sleep(0.1)
        else:
            left = session_processes(proc.pid)
            for pid in left:  # this run's own processes, by pid
                os.kill(pid, signal.SIGKILL)
            pytest.fail(f"processes of the run left 20 s after it (exit {proc.returncode}): "
                        f"{[c.strip()[:80] for c in left.values()]}; its stderr ended "
                        f"{log.read_text()[-3000:]}")


@pytest.mark.parametrize("sig, code, word", [(signal.SIGTERM, 143, "terminated")])
def test_a_signalled_batch_shuts_down_the_ray_it_started(tmp_path, sig, code, word):
    """SIGTERM (SIGINT takes the same way out, and did on 08c2785: one Ray start each, ~20 s,
    so only SIGTERM is run here; add (signal.SIGINT, 130, "interrupted") to check it)."""
    pytest.importorskip("ray")
    import yaml

    grid = tmp_path / "g.yaml"
    grid.write_text(yaml.safe_dump({**CHEAP, "grid": paper_grid(
        [0.0], [30.0 + 10.0 * i for i in range(12)], [45.0], [50.0], [3.0], [0.0])}))
    journal = tmp_path / "lib" / "items.jsonl"
    rc, err, running = signalled_run(
        ["batch", "--grid", str(grid), "--out", str(tmp_path / "lib"), "--workers", "1"],
        lambda _: journal.is_file() and journal.read_bytes().count(b"\n") >= 1, sig,
        tmp_path / "err.txt")
    assert running >= 4  # the driver, gcs_server, raylet, a worker: Ray was up
    assert rc == code and err[-1] == f"flexarm: {word}", err[-5:]
    assert 1 <= journal.read_bytes().count(b"\n") < 12  # mid-run, finished items kept


def test_sigterm_ends_flexarm_plan_like_ctrl_c(tmp_path):
    motion = tmp_path / "m.yaml"
    motion.write_text("duration: 3.0\ndrives:\n  theta1: {law: cycloidal, start: 0, end: 90}\n"
                      "  theta2: {law: cycloidal, start: 45, end: 50}\n  theta4y: 135.0\n")
    rc, err, running = signalled_run(
        ["plan", "--motion", str(motion), "--n", "2", "--no-baseline", "--preset", "paper",
         "--max-evaluations", "100000", "--out", str(tmp_path / "plan")],
        lambda text: "evaluation" in text, signal.SIGTERM, tmp_path / "err.txt")
    assert running >= 2  # flexarm and its figure processes
    assert rc == 143 and err[-1] == "flexarm: terminated", err[-5:]
    assert not any("Traceback" in line for line in err)

# --------------------------------------------------------------------------------------------
# Tasks: a position of 1e308 m
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("field, task", [
    ("motions[0].goal.position", {"start": {"position": [2.3, -0.5, 1.8]}, "motions": [
        {"type": "LIN", "goal": {"position": [1e308, 0.5, 1.8]}, "duration": 4.0}]}),
    ("start.position", {"start": {"position": [2.3, "1e308", 1.8]}, "motions": [
        {"type": "LIN", "goal": {"position": [2.3, 0.5, 1.8]}, "duration": 4.0}]}),
    ("motions[0].interim", {"start": {"position": [2.3, -0.5, 1.8]}, "motions": [
        {"type": "CIRC", "interim": [-1e308, 0.0, 1.8], "goal": {"position": [2.3, 0.5, 1.8]},
         "duration": 4.0}]}),
])
def test_a_task_position_of_1e308_is_refused_in_one_line_naming_the_field(tmp_path, capsys,
                                                                          field, task):
    import yaml

    path = tmp_path / "far.yaml"
    path.write_text(yaml.safe_dump(task))
    with pytest.raises(SystemExit) as info:
        main(["plan", "--task", str(path), "--n", str(N), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert info.value.code == 2 and len(err) == 1, err
    assert f"task(far.yaml).{field}" in err[0] and "1000 m" in err[0], err


def test_a_path_waypoint_of_1e308_is_refused_naming_it():
    from flexarm_ros.planner.tasks import TaskError, task_from_points

    with pytest.raises(TaskError, match=r"path\.poses\[1\]\.pose\.position: .* beyond 1000 m"):
        task_from_points(np.array([[2.3, 0.0, 1.8], [1e308, 0.0, 1.8]]), max_trans_vel=1.0,
                         max_trans_acc=1.0)
