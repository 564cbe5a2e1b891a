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
from dataclasses import replace

import numpy as np
import pytest
import yaml

from flexarm_ros.cli import main
from flexarm_ros.description.spec import Payload, paper_config
from flexarm_ros.errors import ConfigError
from flexarm_ros.model import build_model
from flexarm_ros.planner import plan
from flexarm_ros.planner.batch import run_serial
from flexarm_ros.planner.family import MotionParameters
from flexarm_ros.planner.learned import LearnedPlanner, answer, refine, score
from flexarm_ros.planner.learned_check import LINE_SEARCH_ABOVE
from flexarm_ros.planner.library import item_model, load_grid
from flexarm_ros.planner.problem import Problem

N = 2
RANGES = {"drives": {"theta1": {"start": [0.0, 0.0], "travel": [60.0, 120.0]},
                     "theta2": {"start": [40.0, 50.0], "end": [40.0, 50.0]}},
          "duration": [3.0, 4.0], "payload": [0.0, 10.0]}


def paper_motion(travel_deg: float, start2_deg: float, end2_deg: float, tk: float,
                 payload: float) -> MotionParameters:
    """A motion of the paper arm's family (config/robots/paper_arm/family.yaml)."""
    return MotionParameters(("theta1", "theta2"), (0.0, math.radians(start2_deg)),
                            (math.radians(travel_deg), math.radians(end2_deg)), tk, payload)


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
        _, travel, start2, travel2, tk, mass = rng.uniform(loaded.low, loaded.high)
        p = paper_motion(travel, start2, start2 + travel2, tk, mass)
        model, motion = item_model(base, p.payload), loaded.family.motion(p)
        a = answer(loaded, model, motion, p.payload)
        assert a.warnings == []
        learned, _ = score(model, motion, settings, a.trajectory)
        nominal, _ = score(model, motion, settings, a.nominal_trajectory)
        assert learned["objective"] < 0.5 * nominal["objective"]


def test_a_prediction_worse_than_no_correction_is_withheld(trained):
    """Issue 20: the learned planner checks its prediction by simulating it and no correction
    on a coarse grid; a model predicting 10 deg on every decisive value (far off) publishes no
    correction or a small multiple of its prediction, the trained one its prediction. Truth:
    the objective of the decision vectors evaluated directly on the compensation problem (the
    search's grid, four times finer than the check's)."""
    base, planner, *_ = trained
    p = paper_motion(90.0, 45.0, 47.0, 3.5, 5.0)
    model, motion = item_model(base, p.payload), planner.family.motion(p)
    wild = np.zeros_like(planner.coefficients)
    wild[0] = math.radians(10.0)  # the constant monomial
    bad = LearnedPlanner(wild, planner.exponents, planner.low, planner.high, planner.meta)
    problem = Problem(model, motion, planner.settings)
    zero = np.zeros(problem.size)
    f0 = problem.objective(zero)
    x = bad.predict(p)
    assert problem.objective(x) > f0
    a = answer(bad, model, motion, p.payload)
    assert a.scale < 0.5 and a.summary()["prediction_scale"] == a.scale
    np.testing.assert_allclose(a.decision, a.scale * x, rtol=1e-12)
    assert problem.objective(a.decision) <= f0 * (1 + 1e-3)
    if a.withheld:
        assert a.summary()["prediction_withheld"] and a.scale == 0.0
        np.testing.assert_array_equal(a.trajectory.positions, a.nominal_trajectory.positions)
    x = planner.predict(p)
    assert problem.objective(x) < 0.1 * f0  # a good prediction: kept as it is
    a = answer(planner, model, motion, p.payload)
    assert not a.withheld and a.scale == 1.0
    np.testing.assert_array_equal(a.decision, x)


def test_a_prediction_too_long_is_scaled_back_along_its_direction(trained):
    """A prediction twice the trained one's (the right direction, too long) falls short of
    :data:`LINE_SEARCH_ABOVE` of no correction; the line search publishes about half of it.
    Truth: the problem's objective on the search's grid at the published decision vector, lower
    than at the prediction and than without correction."""
    base, planner, *_ = trained
    p = paper_motion(150.0, 42.0, 48.0, 3.2, 8.0)
    model, motion = item_model(base, p.payload), planner.family.motion(p)
    double = LearnedPlanner(2.0 * planner.coefficients, planner.exponents, planner.low,
                            planner.high, planner.meta)
    problem = Problem(model, motion, planner.settings)
    x, f0 = double.predict(p), problem.objective(np.zeros(problem.size))
    assert problem.objective(x) > LINE_SEARCH_ABOVE * f0
    a = answer(double, model, motion, p.payload)
    assert 0.3 < a.scale < 0.7
    f = problem.objective(a.decision)
    assert f < problem.objective(x) and f < LINE_SEARCH_ABOVE * f0


def test_a_wild_prediction_falls_back_on_the_linear_fit(trained, tmp_path):
    """With a fallback fit (the linear one a model of higher degree carries), a prediction that
    falls short is searched around in the plane of both: a wild primary (10 deg on every
    decisive value) and the trained planner as the fallback publish about the trained one's
    prediction. Truth: the problem's objective on the search's grid at what is published,
    below no correction's and within 20 % of the trained prediction's; the fallback survives a
    save and load."""
    base, planner, *_ = trained
    p = paper_motion(100.0, 44.0, 49.0, 3.3, 6.0)
    model, motion = item_model(base, p.payload), planner.family.motion(p)
    wild = np.zeros_like(planner.coefficients)
    wild[0] = math.radians(10.0)
    both = LearnedPlanner(wild, planner.exponents, planner.low, planner.high, planner.meta,
                          planner.coefficients, planner.exponents)
    both = LearnedPlanner.load(both.save(tmp_path / "both.npz"))
    np.testing.assert_array_equal(both.predict_fallback(p.features())[0], planner.predict(p))
    problem = Problem(model, motion, planner.settings)
    f0, f_good = problem.objective(np.zeros(problem.size)), problem.objective(planner.predict(p))
    a = answer(both, model, motion, p.payload)
    assert abs(a.fallback_scale - 1.0) < 0.3 and abs(a.scale) < 0.2
    np.testing.assert_allclose(a.decision, a.scale * both.predict(p) + a.fallback_scale
                               * planner.predict(p), rtol=1e-12)
    f = problem.objective(a.decision)
    assert f < f0 and f < 1.2 * f_good


def test_a_bad_fallback_fit_is_refused_in_one_line(trained, tmp_path):
    """A model file whose fallback coefficients are not finite, or of the wrong shape, is
    refused naming the fallback and the field."""
    _, planner, *_ = trained
    for coefficients, field in ((np.full_like(planner.coefficients, np.nan), "NaN"),
                                (planner.coefficients[:, :3], "shape")):
        bad = LearnedPlanner(planner.coefficients, planner.exponents, planner.low, planner.high,
                             planner.meta, coefficients, planner.exponents)
        path = bad.save(tmp_path / "bad.npz")
        with pytest.raises(ConfigError, match=f"fallback: coefficients: .*{field}"):
            LearnedPlanner.load(path)


def test_learned_plus_refine_starts_the_optimiser_at_the_prediction(trained, monkeypatch):
    """learned+refine's first evaluation is the prediction; its sensitivity passes are counted
    in ``jacobians`` (truth: the calls of :meth:`Problem.jacobian` counted here); it ends no
    worse than the optimiser from its cold start."""
    base, planner, *_ = trained
    p = paper_motion(90.0, 45.0, 47.0, 3.5, 5.0)
    model, motion = item_model(base, p.payload), planner.family.motion(p)
    passes, jacobian = [], Problem.jacobian
    monkeypatch.setattr(Problem, "jacobian",
                        lambda self, *a, **k: passes.append(1) or jacobian(self, *a, **k))
    result, a = refine(planner, model, motion, p.payload)
    assert result.jacobians == len(passes) >= 1
    first = result.history[0][1]
    assert first == pytest.approx(Problem(model, motion, planner.settings).objective(a.decision),
                                  rel=1e-12)
    assert result.search_objective <= first
    # where its steps stop (the linearised residuals promise < 0.1 % of F), the optimiser
    # from its cold start finds no better objective than that (0.5 %: the two end on their
    # own tolerances)
    cold = plan(model, motion, planner.settings)
    assert result.search_objective <= 1.005 * cold.search_objective


def test_a_converged_start_is_published_as_it_is_and_never_worse_than_none(trained):
    """``plan(converged_start=True)`` (learned+refine's steps converged) simulates nothing on
    the search's grid: the start is published as it is when the step-converged scoring finds
    it better than no correction, and none is published when it is worse. Truth: the start's
    and no correction's trajectories re-simulated step-converged here."""
    base, planner, *_ = trained
    p = paper_motion(90.0, 45.0, 47.0, 3.5, 5.0)
    model, motion = item_model(base, p.payload), planner.family.motion(p)
    s, x = planner.settings, planner.predict(p)
    problem = Problem(model, motion, s)
    none, _ = score(model, motion, s, problem.trajectory(np.zeros(problem.size)))
    good = plan(model, motion, s, initial=lambda pr: x.copy(), converged_start=True)
    assert good.evaluations == 0 and not good.correction_withheld
    np.testing.assert_allclose(good.trajectory.positions, problem.trajectory(x).positions,
                               atol=1e-12)
    assert score(model, motion, s, problem.trajectory(x))[0]["objective"] < none["objective"]
    bad = plan(model, motion, s, initial=lambda pr: -2.0 * x, converged_start=True)
    assert bad.correction_withheld
    np.testing.assert_array_equal(bad.trajectory.positions, bad.nominal_trajectory.positions)
    assert score(model, motion, s, problem.trajectory(-2.0 * x))[0]["objective"] > \
        none["objective"]


def test_a_model_of_another_robot_or_version_is_refused_with_a_reason(trained, tmp_path):
    base, planner, _, path, _ = trained
    with pytest.raises(ConfigError, match=r"trained for robot .* this robot is .*n = 3"):
        LearnedPlanner.load(path, base.config.with_flexible(n=3))
    with pytest.raises(ConfigError, match="trained for robot"):  # another payload is no other robot
        LearnedPlanner.load(path, base.config.with_flexible(damping=0.01))
    with pytest.raises(ConfigError, match="trained for robot"):  # an own payload is part of it
        LearnedPlanner.load(path, base.config.with_payload(Payload("P", 3.0)))
    newer = LearnedPlanner(planner.coefficients, planner.exponents, planner.low, planner.high,
                           {**planner.meta, "version": planner.meta["version"] + 1})
    newer.save(tmp_path / "v2.npz")
    with pytest.raises(ConfigError, match="format version 3, this flexarm reads version 2"):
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


def test_the_gauss_newton_hessian_predicts_the_objective_near_the_optimum(trained):
    """The metric of the fit (library.gauss_newton_hessian, J^T J by forward sensitivities):
    the objective simulated at x* +- delta rises by delta^T H delta (the even part of F about
    x*, so the small gradient left at the search's tolerance cancels). Truth: the compensation
    problem's objective, simulated."""
    from flexarm_ros.planner.library import gauss_newton_hessian
    from flexarm_ros.planner.search import plan

    base, planner, *_ = trained
    p = paper_motion(90.0, 45.0, 47.0, 3.5, 5.0)
    model, motion = item_model(base, p.payload), planner.family.motion(p)
    s = planner.settings
    result = plan(model, motion, s)
    x = np.concatenate([result.decisive_values[d] for d in s.drives])
    H = gauss_newton_hessian(model, motion, s, x)
    problem = Problem(model, motion, s, rigid=model.rigid)
    F0 = problem.objective(x)
    rng = np.random.default_rng(2)
    for _ in range(2):
        delta = rng.normal(size=x.size) * math.radians(0.2)
        rise = 0.5 * (problem.objective(x + delta) + problem.objective(x - delta)) - F0
        assert rise == pytest.approx(delta @ H @ delta, rel=0.1)


def test_the_ur5_library_and_learned_planner_speak_its_joint_names(tmp_path):
    """Issue 20: the library and the learned planner on another robot, the UR5 with its
    flexible extension as shipped (its family: config/robots/ur5_flexible/family.yaml; its spec
    carries its own 0.5 kg payload at P, part of the base model, the family's payload axis a
    point mass at P on top): the library's columns are named by its URDF joints; a motion file
    carrying the spec's payload plus 0.2 kg at P is planned by ``flexarm plan --method learned``
    on the model ``flexarm plan`` simulates for it (its payload instead of the spec's); the
    prediction, executed again step-converged, beats no correction, and its trajectory passes
    joint_trajectory_controller's validation for the UR5's joints (test_jtc_rules' oracle)."""
    from test_jtc_rules import controller_message, execution_from_rest, validate_trajectory_msg

    from flexarm_ros.description.motion import load_motion
    from flexarm_ros.description.paths import default_config_dir
    from flexarm_ros.description.spec import load_manipulator
    from flexarm_ros.model.simulate import model_for
    from flexarm_ros.planner.learned_train import train
    from flexarm_ros.planner.library import payload_mass, read_columns

    robot = default_config_dir() / "robots" / "ur5_flexible"
    (tmp_path / "grid.yaml").write_text(yaml.safe_dump({
        "robot": str(robot), "n": 1, "presets": ["full"],
        "overrides": {"knots": 4, "step": 0.02},
        "sample": {"count": 8, "seed": 4, "drives": {
            "shoulder_pan_joint": {"start": [0.0, 0.0], "travel": [40.0, 60.0]},
            "shoulder_lift_joint": {"start": [-90.0, -90.0], "end": [-80.0, -70.0]},
            "elbow_joint": {"start": [90.0, 90.0], "end": [70.0, 80.0]}},
            "duration": [2.5, 3.0], "payload": [0.0, 0.4]}}))
    run_serial(load_grid(tmp_path / "grid.yaml"), tmp_path / "lib", write=lambda line: None)
    cols = read_columns(tmp_path / "lib")
    assert {"shoulder_pan_joint_end_deg", "elbow_joint_start_deg"} <= set(cols)
    assert not any(k.startswith("theta") for k in cols)
    cfg = load_manipulator(robot / "flexible.yaml").with_flexible(n=1)
    assert cfg.payload is not None and cfg.payload.mass > 0  # the UR5 as shipped
    base = build_model(cfg)
    planner, _ = train(tmp_path / "lib", base, held_out=0.0, evaluate=0)
    own = yaml.safe_load((robot / "flexible.yaml").read_text())["payload"]
    data = yaml.safe_load((robot / "motion.yaml").read_text())
    data.update(duration=2.75, simulated_time=2.75, payload={**own, "mass": own["mass"] + 0.2})
    data["drives"].update(shoulder_pan_joint={"law": "cycloidal", "start": 0.0, "end": 50.0},
                          shoulder_lift_joint={"law": "cycloidal", "start": -90.0, "end": -75.0},
                          elbow_joint={"law": "cycloidal", "start": 90.0, "end": 75.0})
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(data))
    motion = load_motion(tmp_path / "m.yaml", drives=base.drive_names)
    m = payload_mass(cfg, motion.payload)
    assert m == pytest.approx(0.2)
    model = item_model(base, m)  # what flexarm plan simulates for this motion: its own payload
    assert model.config.payload.frame == motion.payload.frame
    assert model.config.payload.mass == pytest.approx(motion.payload.mass)
    assert np.allclose(model.config.payload.com, motion.payload.com)
    assert np.allclose(model.config.payload.inertia, model_for(base, motion).config.payload.inertia)
    path = planner.save(tmp_path / "model.npz")
    with pytest.raises(ConfigError, match="trained for robot"):  # a base without the own payload
        LearnedPlanner.load(path, cfg.with_payload(None))  # (how old UR5 files were made)
    assert main(["plan", "--method", "learned", "--robot", str(robot), "--n", "1", "--model",
                 str(path), "--motion", str(tmp_path / "m.yaml"),
                 "--out", str(tmp_path / "plan")]) == 0
    a = answer(planner, model, motion, m)
    assert not a.withheld and a.warnings == []
    learned, traj = score(model, motion, planner.settings, a.trajectory)
    nominal, _ = score(model, motion, planner.settings, a.nominal_trajectory)
    assert learned["objective"] < 0.5 * nominal["objective"]
    assert list(traj.joint_names) == list(base.drive_names)
    for interfaces in (["position"], ["position", "velocity", "acceleration"], ["effort"]):
        msg = controller_message(traj, interfaces)
        assert validate_trajectory_msg(msg, list(base.drive_names), interfaces) is None
        assert execution_from_rest(msg) is None


def test_the_payload_axis_is_a_point_mass_at_p_on_top_of_the_robots_own():
    """The lumped payload (``item_payload``) against the truth that inertias about one point
    add: the own payload (off P, with its own inertia) plus m at P, each taken about the frame's
    origin by the parallel-axis theorem, is the lumped body about the origin; a motion payload
    that is not the own payload plus a point mass at P is refused in one line."""
    from flexarm_ros.description.spec import EndPoint
    from flexarm_ros.planner.library import item_payload, payload_mass

    def about_origin(mass, com, inertia):
        c = np.asarray(com)
        return np.asarray(inertia) + mass * (c @ c * np.eye(3) - np.outer(c, c))

    own = Payload("P", 0.5, (0.1, 0.0, 0.2), ((1e-3, 1e-5, 0.0), (1e-5, 2e-3, 0.0),
                                              (0.0, 0.0, 3e-3)))
    cfg = replace(paper_config().with_payload(own), end_point=EndPoint("P", (0.3, 0.0, -0.1)))
    p = np.asarray(cfg.end_point.offset)
    lumped = item_payload(cfg, 2.0)
    assert lumped.mass == pytest.approx(2.5)
    assert np.allclose(lumped.com, (0.5 * np.asarray(own.com) + 2.0 * p) / 2.5)
    assert np.allclose(about_origin(lumped.mass, lumped.com, lumped.inertia),
                       about_origin(own.mass, own.com, own.inertia) + about_origin(2.0, p, 0.0))
    assert payload_mass(cfg, lumped) == pytest.approx(2.0)
    assert payload_mass(cfg, own) == 0.0 and payload_mass(cfg, None) == 0.0
    for wrong in (Payload(cfg.end_point.frame, 2.5, tuple(p)), Payload("P", 0.2, own.com)):
        with pytest.raises(ConfigError, match=r"^payload: the robot's own payload") as exc:
            payload_mass(cfg, wrong)
        assert "\n" not in str(exc.value)


