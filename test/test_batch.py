"""Batch planning on Ray (``flexarm batch``): the same results as the serial planner, a killed
run resumes without losing a finished item, an impossible item is recorded and the rest finish.

Ray starts inside this module (2 CPUs, no dashboard) and is shut down after it. The truth each
test compares with: :func:`flexarm_ros.planner.plan` called directly on the item's model and
motion; the journal and the trajectory files as written before the kill; the cycloidal drive's
peak rate 2 (end - start) / t_k against the limit.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from flexarm_ros.model import build_model
from flexarm_ros.planner import plan
from flexarm_ros.planner.library import Library, item_model, load_grid, plan_item, read_columns
from flexarm_ros.trajectory import JointTrajectory

ray = pytest.importorskip("ray")

# n = 2 and a 10 ms search step keep an item well under a second
CHEAP = {"n": 2, "presets": ["paper"], "overrides": {"method": "least-squares", "step": 0.01}}


def paper_grid(theta1_end: list, theta2_start: list, theta2_end: list, duration: list,
               payload: list | None = None) -> dict:
    """A ``grid:`` of the paper arm's family (config/robots/paper_arm/family.yaml), degrees."""
    return {"drives": {"theta1": {"start": [0.0], "end": theta1_end},
                       "theta2": {"start": theta2_start, "end": theta2_end}},
            "duration": duration, "payload": payload or [0.0]}


def write_grid(path: Path, grid: dict, **extra) -> Path:
    path.write_text(yaml.safe_dump({**CHEAP, **extra, "grid": paper_grid(**grid)}))
    return path


@pytest.fixture(scope="module")
def local_ray(tmp_path_factory):
    """A local Ray with 2 worker CPUs for this module; the kernels are compiled (and cached)
    in this process first, so the two workers load them instead of compiling both."""
    grid = load_grid(write_grid(tmp_path_factory.mktemp("warm") / "g.yaml", {
        "theta1_end": [30.0], "theta2_start": [45.0], "theta2_end": [46.0], "duration": [2.0]}))
    plan_item(build_model(grid.robot), grid.settings, grid.family, grid.items[0])
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    yield
    ray.shutdown()


def test_batch_on_ray_equals_the_serial_planner(local_ray, tmp_path):
    from flexarm_ros.planner.batch import run_batch

    grid = load_grid(write_grid(tmp_path / "g.yaml", {
        "theta1_end": [40.0, 120.0], "theta2_start": [40.0], "theta2_end": [50.0],
        "duration": [3.0], "payload": [0.0, 8.0]}))
    report = run_batch(grid, tmp_path / "lib", write=lambda line: None)
    assert (report.total, report.planned, report.failed) == (4, 4, [])
    # one warm-up per CPU of the module's Ray (2) before the items, timed apart from them
    assert report.workers == 2 and 0 < report.warm_up_time < report.wall_time
    cols = read_columns(tmp_path / "lib")
    assert sorted(cols["key"]) == sorted(it.key for it in grid.items)
    base = build_model(grid.robot)
    for item in grid.items:
        i = list(cols["key"]).index(item.key)
        p = item.parameters
        result = plan(item_model(base, p.payload), grid.family.motion(p), grid.settings["paper"])
        np.testing.assert_allclose(cols["knots_rad"][i], result.decisive_values["theta2"],
                                   rtol=1e-9, atol=1e-12)
        assert cols["objective_after"][i] == pytest.approx(result.objective_after, rel=1e-9)
        assert cols["objective_before"][i] == pytest.approx(result.objective_before, rel=1e-9)
        assert cols["payload_kg"][i] == p.payload
        saved = np.loadtxt(tmp_path / "lib" / str(cols["trajectory"][i]), delimiter=",",
                           skiprows=1)
        np.testing.assert_allclose(saved[:, 1:7], result.trajectory.positions, atol=1e-11)
        # formatted by the Ray worker: flexarm plan's trajectory.csv, as the reader takes it
        read = JointTrajectory.from_csv(tmp_path / "lib" / str(cols["trajectory"][i]))
        assert read.joint_names == result.trajectory.joint_names
        np.testing.assert_allclose(read.efforts, result.trajectory.efforts, atol=1e-11)
    # a re-run plans nothing
    again = run_batch(grid, tmp_path / "lib", write=lambda line: None)
    assert (again.skipped, again.planned) == (4, 0)


def test_an_impossible_item_is_recorded_and_the_rest_finish(local_ray, tmp_path):
    from flexarm_ros.planner.batch import run_batch

    vmax, tk = 1.0, 3.0
    ends = [60.0, 170.0]  # peak rates 2 * travel / t_k: 0.70 and 1.98 rad/s
    grid = load_grid(write_grid(tmp_path / "g.yaml", {
        "theta1_end": ends, "theta2_start": [45.0], "theta2_end": [48.0], "duration": [tk]},
        overrides={**CHEAP["overrides"], "max_velocity": vmax}))
    report = run_batch(grid, tmp_path / "lib", write=lambda line: None)
    assert report.planned == 2
    cols = read_columns(tmp_path / "lib")
    for end in ends:
        i = int(np.flatnonzero(np.isclose(cols["theta1_end_deg"], end))[0])
        possible = 2 * math.radians(end) / tk <= vmax
        assert cols["status"][i] == ("done" if possible else "failed")
        if possible:
            assert np.all(np.isfinite(cols["knots_rad"][i])) and cols["failure"][i] == ""
            assert (tmp_path / "lib" / str(cols["trajectory"][i])).is_file()
        else:
            assert "velocities of joint theta1" in cols["failure"][i]
            assert "exceeds the limit" in cols["failure"][i]
            assert np.isnan(cols["objective_after"][i]) and cols["trajectory"][i] == ""


def test_a_killed_batch_resumes_without_losing_a_finished_item(local_ray, tmp_path):
    from flexarm_ros.planner.batch import run_batch

    grid_file = write_grid(tmp_path / "g.yaml", {
        "theta1_end": [30.0, 50.0, 70.0, 90.0, 110.0, 130.0, 150.0, 170.0], "theta2_start": [45.0],
        "theta2_end": [50.0], "duration": [3.0]})
    out = tmp_path / "lib"
    proc = subprocess.Popen(
        [sys.executable, "-m", "flexarm_ros.cli", "batch", "--grid", str(grid_file), "--out",
         str(out), "--workers", "1"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True)  # its own process group: Ray's processes die with it
    journal = out / "items.jsonl"
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            if journal.is_file() and len(journal.read_text().splitlines()) >= 2:
                break
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    lines = journal.read_text().splitlines()
    before = {}
    for line in lines:
        try:
            r = json.loads(line)
        except json.JSONDecodeError:  # torn by the kill: not finished
            continue
        before[r["key"]] = r
    assert 2 <= len(before) < 8, "the kill came after 2 items and before the last"
    for r in before.values():  # the trajectory is written before the journal line
        assert (out / r["trajectory"]).is_file()

    grid = load_grid(grid_file)
    report = run_batch(grid, out, write=lambda line: None)
    assert report.skipped == len(before) and report.planned == 8 - len(before)
    records = Library.open(out).records()
    assert sorted(r["key"] for r in records) == sorted(it.key for it in grid.items)
    for r in records:
        assert r["status"] == "done"
        if r["key"] in before:  # kept as written before the kill, not planned again
            assert r == before[r["key"]]


@pytest.mark.parametrize("content, field", [
    ({"presets": ["fastest"], "grid": {}}, "presets"),
    ({"grid": paper_grid([90], [45], [50], [-1])}, "duration"),
    ({"sample": {"count": 3, "drives": {"theta1": {"travel": [90, 30]}}}}, "theta1.travel"),
    ({"sample": {"count": 3, "drives": {"wrist": {"start": [0, 1], "end": [0, 1]}}}}, "drives"),
    ({"grid": {}, "sample": {}}, "either"),
])
def test_bad_grids_exit_2_with_one_line_naming_the_field(tmp_path, content, field):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(content))
    run = subprocess.run([sys.executable, "-m", "flexarm_ros.cli", "batch", "--grid", str(bad),
                          "--out", str(tmp_path / "lib")], capture_output=True, text=True)
    assert run.returncode == 2
    line = run.stderr.strip().splitlines()[-1]
    assert line.startswith("flexarm: error: ") and field in line
    assert not (tmp_path / "lib").exists()


@pytest.mark.parametrize("address, said", [("127.0.0.1:{port}", "no Ray cluster answers"),
                                            ("ray://127.0.0.1:{port}", "no Ray cluster answers"),
                                            ("headnode", "not host:port")])
def test_a_cluster_address_nothing_answers_at_exits_2_naming_it(tmp_path, address, said):
    """ray.init retried a dead address for minutes; refused before any work, one line."""
    with socket.socket() as s:  # a port nothing listens at: bound, never listening
        s.bind(("127.0.0.1", 0))
        address = address.format(port=s.getsockname()[1])
        grid = write_grid(tmp_path / "g.yaml", {"theta1_end": [30.0], "theta2_start": [45.0],
                                                "theta2_end": [46.0], "duration": [2.0]})
        run = subprocess.run([sys.executable, "-m", "flexarm_ros.cli", "batch", "--grid",
                              str(grid), "--out", str(tmp_path / "lib"), "--address", address],
                             capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    line = run.stderr.strip().splitlines()[-1]
    assert line.startswith(f"flexarm: error: --address {address}") and said in line
    assert not (tmp_path / "lib").exists()


@pytest.mark.parametrize("robot", ["paper_arm", "ur5_flexible"])
def test_a_robots_family_is_its_data_and_holds_its_own_motion(robot):
    """Issue 20, knowledge as data: the grid of a robot varies the drives its family.yaml names
    (URDF joint names), keyed ``<joint>_start_deg``; the robot's own motion file is a member of
    its family (its parameters give that motion back, drive for drive); a motion whose held
    drive moves is refused naming that drive."""
    from dataclasses import replace

    from flexarm_ros.description.motion import load_motion
    from flexarm_ros.description.paths import default_config_dir
    from flexarm_ros.errors import ConfigError

    grid = load_grid(default_config_dir() / "grids" / (
        "full_small.yaml" if robot == "paper_arm" else "ur5_full_small.yaml"))
    family, model = grid.family, build_model(grid.robot)
    assert set(family.varied) < set(model.drive_names)
    keys = set(grid.items[0].parameters.degrees())
    assert keys == {f"{d}_{e}_deg" for d in family.varied for e in ("start", "end")} | {
        "duration_s", "payload_kg"}
    source = Path(family.source)
    motion = load_motion(source.parent / yaml.safe_load(source.read_text())["motion"],
                         drives=model.drive_names)
    member = replace(motion, simulated_time=motion.duration)
    p = family.parameters_of(member)
    assert family.motion(p).drives == member.drives
    held = next(d for d in model.drive_names if d not in family.varied)
    moved = replace(member, drives={**member.drives, held: replace(
        member.drives[held], law="cycloidal", end=member.drives[held].start + 0.1,
        duration=member.duration)})
    with pytest.raises(ConfigError, match=f"motion.drives.{held}: "):
        family.parameters_of(moved)
