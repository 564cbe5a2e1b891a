"""Learning where the model is wrong (flexarm_ros.planner.ilc, ``LearningSettings.trust``).

The learning matrix is the fixed spec's model, the arm a plant that differs from it as issue
21's: EI -15 %, damping x3, a payload of 20 % of link 4 at P that the spec lacks, a finer n,
the tracker's 0.1 mm noise (small: the spec at n = 2, the plant at n = 3, 8 knots). Its first
mode is far enough from the model's that the model's step, taken whole, makes the arm vibrate
more than before (the loop without a trust region diverges, docs/closed_loop.md). Every run is a
real one, so only the measurement judges a step: a run whose measured cost did not fall is not
built on, and the next step goes from the best run so far with a shorter radius.

Independent truth: each run's trajectory re-simulated on the plant, noise-free, at h = 2.5 ms
(the runs: 5 ms with noise; the learning: the model's 10 ms), its objective (the learning's
error vector on the noise-free P) and its RMS 3D error of P against the desired path. The runs
the learner commits to must be monotone in the measured cost and in the judged objective, and
far below the nominal plan's; a run that got worse must be followed by a shorter step from the
best run; every trajectory must pass joint_trajectory_controller's rules.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_jtc_rules import controller_message, execution_from_rest, validate_trajectory_msg

from flexarm_ros.description.motion import paper_motion
from flexarm_ros.description.spec import Payload, paper_config
from flexarm_ros.execution.plant import (
    LinkChange,
    Measurement,
    Noise,
    Plant,
    plant_model,
    run_on_plant,
)
from flexarm_ros.model import build_model
from flexarm_ros.planner import PRESETS, plan
from flexarm_ros.planner.ilc import Learner, LearningSettings, plant_metrics
from flexarm_ros.trajectory import validate

DRIVES = ("theta1", "theta2", "theta3", "theta4y")
HOLD = 2.5
RUNS = 5


@pytest.fixture(scope="module")
def loop():
    return _loop(LearningSettings(noise=1e-4, trust=0.5, smooth=4))


@pytest.fixture(scope="module")
def loop_rms():
    """The same, a run better only if its measured RMS error of P is lower too."""
    return _loop(LearningSettings(noise=1e-4, trust=0.5, smooth=4, rms=True))


def _loop(learning: LearningSettings):
    cfg = paper_config().with_flexible(n=2)
    motion = paper_motion(90)
    settings = replace(PRESETS["full"], drives=DRIVES, knots=8)
    plant = Plant(links={"link3": LinkChange(EI=0.85, damping=3.0)},
                  payload=Payload(frame="P", mass=3.37), n=3,
                  noise=Noise(joint_position=1e-4, joint_effort=0.5, end_point=1e-4, seed=4))
    truth = plant_model(cfg, plant)
    model = build_model(cfg)
    nominal = plan(model, motion, settings).trajectory
    learner = Learner(model, motion, settings, learning)
    x = learner.decision_vector(nominal)
    xs, costs, reverted, best = [x], [], [], []
    for k in range(RUNS + 1):
        m = run_on_plant(truth, plant, learner.trajectory(x), HOLD, run=k).measurement
        costs.append(learner.cost(m))
        if k == RUNS:
            break
        x = learner.next(x, m)
        reverted.append(learner.reverted)
        best.append(learner.best[0].copy())
        xs.append(x)

    def judged(x):
        traj = learner.trajectory(x)
        sim = run_on_plant(truth, plant, traj, HOLD, step=0.0025).truth
        exact = Measurement(sim.t, sim.theta, sim.theta_d, sim.moments, sim.P, sim.drive_names)
        return {**plant_metrics(truth, motion, traj, sim), "objective": learner.cost(exact)}

    return learner, settings, xs, costs, reverted, best, [judged(x) for x in xs]


def test_the_runs_committed_to_are_monotone_and_far_below_the_nominal(loop):
    learner, _, xs, costs, reverted, best, judged = loop
    committed = [c for _, c in learner.history]
    assert all(b < a for a, b in zip(committed, committed[1:])), committed
    assert len(committed) >= 3, committed  # it learns, not only rejects
    # the best run after each run, judged: monotone, as measured
    objective = {x.tobytes(): j["objective"] for x, j in zip(xs, judged)}
    best_objective = [objective[b.tobytes()] for b in best]
    assert all(b <= a for a, b in zip(best_objective, best_objective[1:])), best_objective
    assert best_objective[-1] < 0.1 * judged[0]["objective"], (best_objective, judged[0])
    rms = {x.tobytes(): j["rms_3d_error_m"] for x, j in zip(xs, judged)}
    assert rms[best[-1].tobytes()] < 0.7 * judged[0]["rms_3d_error_m"], judged
    assert not reverted[0]
    for k in range(1, RUNS):  # run k against the best before it: worse means reverted
        assert reverted[k] == (not costs[k] < min(costs[:k])), (k, costs, reverted)


def test_a_run_that_got_worse_is_not_built_on(loop):
    learner, _, xs, costs, reverted, best, _ = loop
    S, failures = learner.scale, 0
    for k in range(1, RUNS):
        if reverted[k]:  # run k got worse: the next step from the best, a quarter of its at most
            failures += 1
            assert np.array_equal(best[k], best[k - 1])
            failed = np.linalg.norm(S * (xs[k] - best[k]))
            assert np.linalg.norm(S * (xs[k + 1] - best[k])) <= 0.25 * failed * (1 + 1e-9)
    assert costs[-1] < costs[0]


def test_every_run_is_a_trajectory_jtc_accepts(loop):
    learner, settings, xs, *_ = loop
    for x in xs:
        traj = learner.trajectory(x)
        validate(traj, settings.limits)
        msg = controller_message(traj, ["position"])
        assert validate_trajectory_msg(msg, list(traj.joint_names), ["position"]) is None
        assert execution_from_rest(msg) is None


def test_judged_by_the_rms_too_the_committed_runs_fall_in_both(loop_rms):
    learner, _, xs, costs, reverted, best, judged = loop_rms
    index = [next(k for k, x in enumerate(xs) if np.array_equal(x, c)) for c, _ in learner.history]
    measured_rms = [learner._rms(learner.runs[k].measurement) for k in index]
    committed = [c for _, c in learner.history]
    assert len(index) >= 3, index
    assert all(b < a for a, b in zip(committed, committed[1:])), committed
    assert all(b < a for a, b in zip(measured_rms, measured_rms[1:])), measured_rms
    rms = [judged[k]["rms_3d_error_m"] for k in index]  # the truth: monotone as measured
    assert all(b < a + 2e-5 for a, b in zip(rms, rms[1:])), rms
    assert rms[-1] < 0.5 * rms[0], rms
