"""Learning from each run (flexarm_ros.planner.ilc) on a plant that differs from the model.

The loop, without ROS: plan on the spec's model (n = 5) -> run on the plant (EI -15 %, payload
+20 % of link 4 at P, n = 10, issue 21's sensor noise) -> learn: identify EI and the payload
from the runs so far, then the ILC step with the identified model's sensitivity Jacobian as the
learning matrix -> run -> learn -> run -> learn -> run. (With the fixed spec's model as the
learning matrix the loop does not converge on this plant: its first mode is ~16 % lower than the
model's, so the model's corrections of the vibration come with the wrong phase;
docs/closed_loop.md.)

Independent truth: each run's trajectory re-simulated on the plant, noise-free,
at h = 2.5 ms (the runs and the learning used 5 and 10 ms), judged against the desired path. The
error the learning minimises (the planner's objective: P's 3D error over the motion, its
distance from the goal over 2 s after it), measured and judged, must fall run by run, and the
RMS error of P must end far below the nominal plan's on the plant; every trajectory must pass
joint_trajectory_controller's rules (the oracle of test_jtc_rules.py).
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
HOLD = 2.5  # s: the residual window (2 s) and a margin


@pytest.fixture(scope="module")
def loop():
    cfg = paper_config()
    motion = paper_motion(90)
    settings = replace(PRESETS["full"], drives=DRIVES, knots=16)
    plant = Plant(links={"link3": LinkChange(EI=0.85)}, payload=Payload(frame="P", mass=3.37),
                  n=10, noise=Noise(joint_position=1e-4, joint_effort=0.5, end_point=1e-4,
                                    seed=11))
    truth_model = plant_model(cfg, plant)
    nominal = plan(build_model(cfg), motion, settings).trajectory
    first = run_on_plant(truth_model, plant, nominal, HOLD, run=0)
    # the learning starts from the spec's model and identifies EI and the payload again from
    # every run so far before each step
    learner = Learner(build_model(cfg), motion, settings,
                      LearningSettings(noise=1e-4, refit=("ei", "payload")), spec=cfg)
    x = learner.decision_vector(nominal)
    trajectories, costs, run, idents, repeats = [nominal], [], first, [], []
    for j in range(1, 4):
        costs.append(learner.cost(run.measurement))
        x = learner.next(x, run.measurement)
        idents.append(learner.identified)
        repeats.append(learner.at_floor)  # at the noise floor: the same trajectory again
        trajectories.append(learner.trajectory(x))
        run = run_on_plant(truth_model, plant, trajectories[-1], HOLD, run=j)
    costs.append(learner.cost(run.measurement))
    judged = []
    for traj in trajectories:  # the independent re-simulation: the plant, noise-free, finer h
        sim = run_on_plant(truth_model, plant, traj, HOLD, step=0.0025).truth
        t = sim.t
        exact = Measurement(t, sim.theta, sim.theta_d, sim.moments, sim.P, sim.drive_names)
        judged.append({**plant_metrics(truth_model, motion, traj, sim),
                       "objective": learner.cost(exact)})
    return settings, idents, trajectories, costs, judged, repeats


def test_the_error_falls_run_by_run_far_below_the_nominal_plans(loop):
    _, idents, trajectories, costs, judged, repeats = loop
    for ident in idents:  # from the first run on, and as the runs accumulate
        assert ident.values["ei"] == pytest.approx(0.85, rel=0.02)
        assert ident.values["payload"] == pytest.approx(3.37, rel=0.02)
    objective = [m["objective"] for m in judged]
    assert not repeats[0], "the first learned run must step"
    for k, repeat in enumerate(repeats):  # run k -> k + 1: a step, or the same trajectory again
        a, b = costs[k], costs[k + 1]
        if repeat:  # at the noise floor: the same trajectory, measured again with other noise
            assert np.array_equal(trajectories[k + 1].positions, trajectories[k].positions)
            assert objective[k + 1] == pytest.approx(objective[k], rel=1e-9)
            assert b == pytest.approx(a, rel=0.05), (k, costs)  # the noise's share, no more
        else:
            assert b < a, (k, costs)  # measured: monotone
            assert objective[k + 1] < objective[k], (k, objective)  # judged: monotone
    rms = [m["rms_3d_error_m"] for m in judged]
    assert max(rms[1:]) < rms[0] / 10 and rms[-1] < rms[0] / 30, rms
    residual = [m["peak_residual_P_vibration_m"] for m in judged]
    assert residual[-1] < residual[0] / 30, residual


def test_every_run_is_a_trajectory_jtc_accepts(loop):
    settings, _, trajectories, _, _, _ = loop
    for traj in trajectories:
        validate(traj, settings.limits)
        msg = controller_message(traj, ["position"])
        assert validate_trajectory_msg(msg, list(traj.joint_names), ["position"]) is None
        assert execution_from_rest(msg) is None
        assert np.all(np.isfinite(traj.positions))


def test_at_the_noise_floor_the_learning_keeps_the_trajectory():
    """The plant is the model itself (n = 2), measured by a 1 mm tracker. Far from the goal (a
    plan of the planner's own objective, several mm from the learning's fixed target) the
    learning steps; once it has converged on the noise-free measurement, what is left is below
    what one noisy run can tell from the noise, and it must not step (it would learn the
    noise)."""
    cfg = paper_config().with_flexible(n=2)
    model, motion = build_model(cfg), paper_motion(90)
    settings = replace(PRESETS["full"], drives=DRIVES, knots=8)
    plant = Plant(noise=Noise(end_point=1e-3, seed=3))
    traj = plan(model, motion, settings).trajectory

    def measured(traj, noise=True):
        p = plant if noise else Plant()
        return run_on_plant(plant_model(cfg, p), p, traj, HOLD).measurement

    learner = Learner(model, motion, settings, LearningSettings(noise=1e-3))
    x = learner.decision_vector(traj)
    converged = learner.step(x, learner.errors(measured(traj, noise=False)), 0.0)
    assert not np.array_equal(learner.next(x, measured(traj)), x) and not learner.at_floor
    learner.history.clear()  # no halving back against the far run
    again = measured(learner.trajectory(converged))
    assert np.array_equal(learner.next(converged, again), converged) and learner.at_floor
