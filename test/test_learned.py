"""The learned planner (``flexarm train``, ``flexarm plan --method learned``): trained on a
small library it beats no correction on motions it has never seen (re-simulated), it is refused
for another robot or format version, warns when it extrapolates, and ``learned+refine`` starts
the optimiser at the prediction.

The truth: new motions drawn inside the training ranges (not in the library), each predicted
trajectory executed again step-converged as :func:`flexarm_ros.planner.plan` scores its own;
the compensation problem's objective evaluated directly at the predicted decision vector.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import yaml

from flexarm_ros.cli import main
from flexarm_ros.description.spec import Payload, paper_config
from flexarm_ros.errors import ConfigError
from flexarm_ros.model import build_model
from flexarm_ros.planner.batch import run_serial
from flexarm_ros.planner.learned import LearnedPlanner, answer, refine, score
from flexarm_ros.planner.library import MotionParameters, family_motion, item_model, load_grid
from flexarm_ros.planner.problem import Problem

N = 2
RANGES = {"theta1_travel": [60.0, 120.0], "theta2_start": [40.0, 50.0],
          "theta2_end": [40.0, 50.0], "duration": [3.0, 4.0], "payload": [0.0, 10.0]}


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A library of 16 sampled motions (n = 2, the paper's formulation by least squares), and
    the planner trained on 12 of them by ``flexarm train``."""
    d = tmp_path_factory.mktemp("learned")
    (d / "grid.yaml").write_text(yaml.safe_dump({
        "n": N, "presets": ["paper"], "overrides": {"method": "least-squares", "step": 0.01},
        "sample": {"count": 16, "seed": 3, **RANGES}}))
    run_serial(load_grid(d / "grid.yaml"), d / "lib", write=lambda line: None)
    base = build_model(paper_config().with_flexible(n=N))
    path = d / "model.npz"
    assert main(["train", str(d / "lib"), "--out", str(path), "--n", str(N), "--held-out", "0.25",
                 "--evaluate", "2"]) == 0
    planner = LearnedPlanner.load(path)
    return base, planner, planner.meta["report"], path, d


def test_predictions_beat_no_correction_on_new_motions(trained):
    base, planner, report, path, _ = trained
    assert (report["train"], report["held_out"], report["evaluated"]) == (12, 4, 2)
    loaded = LearnedPlanner.load(path, base.config)
    rng = np.random.default_rng(11)
    settings = loaded.settings
    for _ in range(3):  # motions inside the trained ranges that are not in the library
        travel, start2, end2, tk, mass = rng.uniform(loaded.low, loaded.high)
        p = MotionParameters(0.0, math.radians(travel), math.radians(start2), math.radians(end2),
                             tk, mass)
        model, motion = item_model(base, p.payload), family_motion(p)
        a = answer(loaded, model, motion, p.payload)
        assert a.warnings == []
        learned, _ = score(model, motion, settings, a.trajectory)
        nominal, _ = score(model, motion, settings, a.nominal_trajectory)
        assert learned["objective"] < 0.5 * nominal["objective"]


def test_a_prediction_worse_than_no_correction_is_withheld(trained):
    """Issue 20: the learned planner checks its prediction by simulating it and no correction
    once each on the search's grid; a model predicting 10 deg on every decisive value (far off)
    publishes no correction, the trained one its prediction. Truth: the objective of both
    decision vectors evaluated directly on the compensation problem."""
    base, planner, *_ = trained
    p = MotionParameters(0.0, math.radians(90), math.radians(45), math.radians(47), 3.5, 5.0)
    model, motion = item_model(base, p.payload), family_motion(p)
    wild = np.zeros_like(planner.coefficients)
    wild[0] = math.radians(10.0)  # the constant monomial
    bad = LearnedPlanner(wild, planner.exponents, planner.low, planner.high, planner.meta)
    problem = Problem(model, motion, planner.settings)
    for learner, withheld in ((bad, True), (planner, False)):
        x = learner.predict(p)
        zero = np.zeros_like(x)
        assert (problem.objective(x) > problem.objective(zero)) is withheld
        a = answer(learner, model, motion, p.payload)
        assert a.withheld is withheld and a.summary()["prediction_withheld"] is withheld
        np.testing.assert_array_equal(a.decision, zero if withheld else x)
        if withheld:
            np.testing.assert_array_equal(a.trajectory.positions, a.nominal_trajectory.positions)


def test_learned_plus_refine_starts_the_optimiser_at_the_prediction(trained):
    base, planner, *_ = trained
    p = MotionParameters(0.0, math.radians(90), math.radians(45), math.radians(47), 3.5, 5.0)
    model, motion = item_model(base, p.payload), family_motion(p)
    result, a = refine(planner, model, motion, p.payload)
    first = result.history[0][1]
    assert first == pytest.approx(Problem(model, motion, planner.settings).objective(a.decision),
                                  rel=1e-12)
    assert result.search_objective <= first


def test_a_model_of_another_robot_or_version_is_refused_with_a_reason(trained, tmp_path):
    base, planner, _, path, _ = trained
    with pytest.raises(ConfigError, match=r"trained for robot .* this robot is .*n = 3"):
        LearnedPlanner.load(path, base.config.with_flexible(n=3))
    with pytest.raises(ConfigError, match="trained for robot"):  # another payload is no other robot
        LearnedPlanner.load(path, base.config.with_flexible(damping=0.01))
    LearnedPlanner.load(path, base.config.with_payload(Payload("P", 3.0)))
    newer = LearnedPlanner(planner.coefficients, planner.exponents, planner.low, planner.high,
                           {**planner.meta, "version": planner.meta["version"] + 1})
    newer.save(tmp_path / "v2.npz")
    with pytest.raises(ConfigError, match="format version 2, this flexarm reads version 1"):
        LearnedPlanner.load(tmp_path / "v2.npz", base.config)
    run = subprocess.run([sys.executable, "-m", "flexarm_ros.cli", "plan", "--method", "learned",
                          "--model", str(path), "--n", "3", "--out", str(tmp_path / "o")],
                         capture_output=True, text=True)
    assert run.returncode == 2
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flexarm: error: --model ")


def test_cli_plan_learned_writes_the_trajectory_and_warns_when_extrapolating(trained, capsys):
    _, _, _, path, d = trained
    motion = {"duration": 6.0, "drives": {  # t_k = 6 s: outside the trained 3-4 s
        "theta1": {"law": "cycloidal", "start": 0.0, "end": 90.0},
        "theta2": {"law": "cycloidal", "start": 45.0, "end": 48.0}, "theta4y": 135.0}}
    (d / "m.yaml").write_text(yaml.safe_dump(motion))
    out = d / "plan"
    assert main(["plan", "--method", "learned", "--model", str(path), "--n", str(N),
                 "--motion", str(d / "m.yaml"), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning: learned model extrapolates: duration_s = 6 outside the training range" in err
    result = json.loads((out / "result.json").read_text())
    assert result["method"] == "learned" and result["evaluations"] == 0
    rows = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    assert rows[-1, 0] == pytest.approx(6.0)
    # theta2 corrected at the knots by the predicted decisive values
    knots = np.asarray(result["knot_times_s"])
    np.testing.assert_allclose(np.interp(knots, rows[:, 0], rows[:, 2]) - np.interp(
        knots, rows[:, 0], np.loadtxt(out / "nominal_trajectory.csv", delimiter=",",
                                      skiprows=1)[:, 2]),
        np.radians(result["decisive_values_deg"]["theta2"]), atol=1e-9)
