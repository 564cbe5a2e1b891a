"""Closing the loop with the arm: plans judged on plants that differ from the model.

Run: ``python benchmarks/bench_closed_loop.py [--plants issue_21,issue_21_joint,stiff_delayed,
sensors_only] [--no-robust] [--no-fixed] [--ident-n 5,10] [--excitation identification]``. The
paper's 90-degree motion, planned on the spec's model (n = 5) with the full
preset correcting theta1-3 and theta4y at n3 = 24 knots (the plans the loop learns on; the
full preset's own theta1-3 / n3 = 12 leave 8.7 mm RMS on the model itself: the stretched
arm cannot reach the rigid path's end when it sags), and, for comparison, the robust preset
(theta1-3, n3 = 20, 13 models) and the ZVD-shaped nominal motion. On each plant
(``config/plants/``):

* nominal: the plan on the spec's model;
* robust, ZVD: as above;
* identified: ``flexarm identify`` of EI, damping and payload (and, on a plant with a joint
  spring, its stiffness and damping from a catalogue value 40 % low) from the nominal plan's run
  (noisy; with ``--excitation`` also from a run of that motion), with a model of each
  ``--ident-n``, then planned on the identified model;
* identified + ILC k: k learning steps after it (each from the last run's measurement; the
  learning told the tracker's noise, 0.1 mm);
* ILC on the spec's model k: the learning with the fixed spec's model as the learning matrix;
* ILC on the spec's model, trust region k: the same judged by the measured cost
  (``LearningSettings.trust``, ``--trust``; the first steps within ``--smooth`` values per
  drive, the learning matrix corrected by the measured response);
* ILC re-identifying every run k: the learning from the nominal plan's run, the spec's
  parameters identified again from every run so far before each step (``flexarm learn
  --identify``): no replanning.

Every figure is that of the trajectory re-executed on the plant (its delay included) noise-free
at h = 1.25 ms
(the runs: the plant's 5 ms with its noise; the learning: 10 ms): RMS and max 3D error of P
against the desired path over the motion, the peak residual vibration of P about the plant's
own rest over 2 s after the motion, and that rest's distance from the path's end. Prints a
Markdown table.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the source tree, not an install
from flexarm_ros.description.motion import load_motion, paper_motion
from flexarm_ros.description.paths import shipped
from flexarm_ros.description.spec import paper_config
from flexarm_ros.execution.checks import nominal_samples
from flexarm_ros.execution.plant import load_plant, plant_model, run_on_plant
from flexarm_ros.identify import RecordedRun, identify
from flexarm_ros.model import build_model
from flexarm_ros.planner import PRESETS, plan
from flexarm_ros.planner.ilc import Learner, LearningSettings, plant_metrics
from flexarm_ros.planner.robust import ROBUST_SET, vary
from flexarm_ros.planner.shaping import shaped_trajectory

HOLD = 2.5
JUDGE_STEP = 0.00125


def judged(model, plant, motion, traj, **kw) -> dict:
    """The figures of ``traj`` executed on the plant (with its delay), noise-free, finer h."""
    sim = run_on_plant(model, plant, traj, HOLD, step=JUDGE_STEP).truth
    return plant_metrics(model, motion, traj, sim, **kw)


def row(plant: str, name: str, m: dict, note: str = "") -> str:
    return (f"| {plant} | {name} | {1e3 * m['rms_3d_error_m']:.3f} | {1e3 * m['max_3d_error_m']:.3f} | "
            f"{1e3 * m['peak_residual_P_vibration_m']:.4f} | {1e3 * m['final_P_offset_m']:.3f} | {note} |")


def learn(learner: Learner, plant, truth, traj, runs: int, first_run: int, motion, out, label):
    x = learner.decision_vector(traj)
    run = run_on_plant(truth, plant, traj, HOLD, run=first_run)
    for k in range(1, runs + 1):
        t0 = time.process_time()
        x = learner.next(x, run.measurement)
        traj = learner.trajectory(x)
        run = run_on_plant(truth, plant, traj, HOLD, run=first_run + k)
        note = ("halved back; " if learner.halved else "reverted to the best run; "
                if learner.reverted else "at the noise floor; " if learner.at_floor else "")
        if learner.identified is not None and not (learner.halved or learner.at_floor):
            note += values_note(learner.identified) + "; "
        out(row(plant.name, f"{label} {k}", judged(truth, plant, motion, traj),
                f"{note}{time.process_time() - t0:.0f} s CPU"))


def values_note(ident) -> str:
    return ", ".join(f"{n} {ident.values[n]:.4g} +- {ident.sigma[n]:.1g}" for n in ident.names)


def spec_guess(cfg, plant):
    """The spec the loop starts from, with the plant's joint springs as a catalogue would give
    them: stiffness and damping 40 % low (the spec itself for a plant without one), and the
    parameters to fit."""
    fit = ("ei", "damping", "payload", "delay")
    if not plant.joints:
        return cfg, fit
    guess = tuple(replace(j, stiffness=0.6 * j.stiffness, damping=0.6 * j.damping)
                  for j in plant.joints)
    return replace(cfg, elastic_joints=guess), fit + ("joint_stiffness", "joint_damping")


def one_plant(name: str, cfg, motion, settings, plans: dict, args, out) -> None:
    """Every row of one plant."""
    plant = load_plant(shipped(name, "plants", "--plants"))
    truth = plant_model(cfg, plant)
    spec, fit = spec_guess(cfg, plant)  # what identification starts from
    model, nominal = build_model(cfg), plans["nominal"]
    out(row(plant.name, "nominal", judged(truth, plant, motion, nominal)))
    if plans.get("robust") is not None:
        out(row(plant.name, "robust preset (theta1-3)", judged(truth, plant, motion,
                                                               plans["robust"])))
    zvd, zs, zend = plans["zvd"]
    out(row(plant.name, "ZVD (nominal motion shaped)", judged(
        truth, plant, motion, zvd, approach=zs.approach_time, motion_end=zend)))
    first = run_on_plant(truth, plant, nominal, HOLD, run=0)
    runs = [RecordedRun(first.trajectory, first.measurement)]
    if args.excitation:
        exc_motion = load_motion(shipped(args.excitation, "motions", "--excitation"),
                                 drives=truth.drive_names)
        exc = run_on_plant(truth, plant, nominal_samples(truth, exc_motion),
                           exc_motion.simulated_time - exc_motion.duration, run=100)
        runs.append(RecordedRun(exc.trajectory, exc.measurement))
    for n in args.ident_n:
        t0 = time.process_time()
        ident = identify(spec.with_flexible(n=n), runs, fit)
        id_model = build_model(ident.config)
        id_traj = plan(id_model, motion, settings).trajectory
        out(row(plant.name, f"identified ({len(runs)} run(s), n = {n}) + replanned",
                judged(truth, plant, motion, id_traj),
                f"{values_note(ident)}; cond {ident.condition:.3g}; "
                f"{time.process_time() - t0:.0f} s CPU"))
    # the learning knows the tracker's noise (its datasheet: the plant file's)
    learning = LearningSettings(noise=plant.noise.end_point)
    learn(Learner(id_model, motion, settings, learning), plant, truth, id_traj,
          args.ilc_runs, 1, motion, out, "identified + ILC")
    if not args.no_fixed:
        learn(Learner(model, motion, settings, learning), plant, truth, nominal, args.ilc_runs,
              10, motion, out, "ILC on the spec's model")
        trusted = replace(learning, trust=args.trust, smooth=args.smooth, rms=args.rms)
        learn(Learner(model, motion, settings, trusted), plant, truth, nominal, args.trust_runs,
              30, motion, out, "ILC on the spec's model, trust region")
    spec = spec.with_flexible(n=args.ident_n[-1])
    learn(Learner(build_model(spec), motion, settings, replace(learning, refit=fit), spec=spec),
          plant,
          truth, nominal, args.ilc_runs, 20, motion, out, "ILC re-identifying every run")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", default="issue_21,issue_21_joint,stiff_delayed,sensors_only")
    ap.add_argument("--no-robust", action="store_true")
    ap.add_argument("--no-fixed", action="store_true", help="no ILC on the fixed spec's model")
    ap.add_argument("--ilc-runs", type=int, default=3)
    ap.add_argument("--trust-runs", type=int, default=6, help="learned runs of the trust region")
    ap.add_argument("--trust", type=float, default=0.5, help="its first radius per |e|")
    ap.add_argument("--smooth", type=int, default=4, help="its first steps' values per drive")
    ap.add_argument("--rms", action="store_true", help="its better run: a lower measured RMS too")
    ap.add_argument("--ident-n", default="5", help="comma-separated n of the identified model; "
                    "the last one is learned with")
    ap.add_argument("--excitation", default="", help="also identify from a run of this motion "
                    "(e.g. identification: config/motions/identification.yaml)")
    args = ap.parse_args()
    args.ident_n = [int(v) for v in args.ident_n.split(",")]
    cfg = paper_config()
    motion = paper_motion(90)
    settings = replace(PRESETS["full"], drives=("theta1", "theta2", "theta3", "theta4y"), knots=24)
    model = build_model(cfg)
    t0 = time.perf_counter()
    plans = {"nominal": plan(model, motion, settings).trajectory}
    print(f"nominal plan: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    if not args.no_robust:
        t0 = time.perf_counter()
        plans["robust"] = plan(model, motion, PRESETS["robust"],
                               robust=tuple(vary(model, v) for v in ROBUST_SET)).trajectory
        print(f"robust plan: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    plans["zvd"] = shaped_trajectory(model, motion, "zvd", settings)[:3]
    lines = ["| plant | trajectory | RMS 3D error (mm) | max 3D error (mm) | residual P vibration "
             "(mm) | rest from the goal (mm) | note |", "|---|---|---|---|---|---|---|"]
    out = lambda line: (lines.append(line), print(line, file=sys.stderr, flush=True))
    for name in args.plants.split(","):
        one_plant(name, cfg, motion, settings, plans, args, out)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
