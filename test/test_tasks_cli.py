"""``flexarm plan --task``: result.json with the path metrics, trajectories, the 3-D figure."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import yaml

from flexarm_ros.cli import main

SHORT_LIN = {
    "description": "short LIN for the test",
    "start": {"position": [2.6, -0.2, 1.8]},
    "motions": [{"type": "LIN", "goal": {"position": [2.6, 0.2, 1.8]}, "duration": 1.5,
                 "profile": "cycloidal"}],
    "hold": 0.5,
}


def test_plan_task_writes_metrics_trajectory_and_figure(tmp_path, capsys):
    task = tmp_path / "lin.yaml"
    task.write_text(yaml.safe_dump(SHORT_LIN))
    out = tmp_path / "out"
    assert main(["plan", "--task", str(task), "--n", "2", "--step", "0.01", "--knots", "8",
                 "--max-evaluations", "300", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "full:" in printed and "static:" in printed and "uncompensated:" in printed
    result = json.loads((out / "result.json").read_text())
    m = result["path_metrics"]
    for name in ("uncompensated", "static", "full"):
        assert {"max_3d_error_m", "rms_3d_error_m", "peak_residual_P_vibration_m",
                "step_s"} <= set(m[name])
    assert m["full"]["rms_3d_error_m"] < m["static"]["rms_3d_error_m"] < m["uncompensated"][
        "rms_3d_error_m"]
    assert result["planning_time_s"] > 0
    rows = list(csv.DictReader((out / "trajectory.csv").open()))
    t = np.array([float(r["t_s"]) for r in rows])
    assert t[0] == 0.0 and t[-1] == pytest.approx(result["approach_s"] + 1.5)
    assert (out / "task_path_3d.png").stat().st_size > 10_000
    assert (out / "static_trajectory.csv").is_file() and (out / "nominal_trajectory.csv").is_file()


def test_plan_task_refuses_a_bad_task_with_one_line(tmp_path, capsys):
    task = tmp_path / "bad.yaml"
    task.write_text(yaml.safe_dump({**SHORT_LIN, "motions": [
        {"type": "CIRC", "goal": {"position": [2.6, 0.2, 1.8]}, "interim": [2.6, 0.0, 1.8],
         "duration": 2.0}]}))
    with pytest.raises(SystemExit) as exc:
        main(["plan", "--task", str(task), "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "collinear" in err[0] and err[0].startswith("flexarm: error:")
