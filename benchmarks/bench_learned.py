"""Benchmark of the learned planner on a library's held-out motions.

Run: ``python benchmarks/bench_learned.py LIBRARY [--robot DIR] [--n N] [--metric hessian|plain]
[--refine 20] [--nelder-mead 6] [--repeat 3]`` (LIBRARY: a ``flexarm batch`` directory, e.g. of
``config/grids/full_small.yaml``; ``--robot``/``--n``: its robot, default the paper arm at the
spec's n). Trains with 20 % of the motions held out, then prints for docs/BENCHMARKS.md, on the
held-out motions:

* the objective each reaches, every trajectory executed again step-converged: no correction,
  the optimiser (the library's), the learned prediction; the learned planner's share of the
  optimiser's reduction, (F_0 - F_learned) / (F_0 - F_optimiser);
* the inference time of a learned answer (prediction + trajectory, in this process, warm;
  the least of ``--repeat`` runs per motion, as the machine's other load only adds to it),
  without and with the self-check (2 simulations on a coarse grid, 3-4 for a prediction that
  falls short);
* simulations of the optimiser from its cold start vs from the prediction (``learned+refine``),
  with least squares on ``--refine`` motions and with the paper's Nelder-Mead on
  ``--nelder-mead`` motions: until the search ends (its tolerances), and until its best
  objective is within 0.1 % of the cold start's final one (the same quality reached), and the
  latter from the prediction over the cold start's simulations to its end (issue 20's "reaches
  the optimiser's objective in <= 1/3 of its evaluations"); an evaluation is one simulation
  of the objective on the search's grid (``PlanResult.evaluations``; the sensitivity passes,
  ~3 simulations of CPU each, are counted apart, ``PlanResult.jacobians``, and the process CPU
  time of both searches, ``PlanResult.search_cpu_time``).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the source tree, not an install
from flexarm_ros.description.spec import load_manipulator
from flexarm_ros.model import build_model
from flexarm_ros.planner import PlanResult, plan
from flexarm_ros.planner.learned import answer, refine
from flexarm_ros.planner.learned_train import library_data, parameters_at, train
from flexarm_ros.planner.library import item_model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("library")
    ap.add_argument("--robot", help="robot directory (default: the paper arm)")
    ap.add_argument("--n", type=int, help="sdes of every flexible link (the library's)")
    ap.add_argument("--metric", choices=("hessian", "plain"), default="hessian")
    ap.add_argument("--seed", type=int, default=0, help="seed of the held-out split")
    ap.add_argument("--refine", type=int, default=20)
    ap.add_argument("--nelder-mead", type=int, default=6)
    ap.add_argument("--repeat", type=int, default=3,
                    help="timed answers per held-out motion (the least counts: load spikes)")
    args = ap.parse_args()
    cfg = load_manipulator(Path(args.robot) / "flexible.yaml" if args.robot else None)
    base = build_model(cfg.with_flexible(n=args.n) if args.n is not None else cfg)
    t0 = time.perf_counter()
    planner, report = train(args.library, base, held_out=0.2, evaluate=None, seed=args.seed,
                            weighted=args.metric == "hessian")
    train_time = time.perf_counter() - t0
    s = report.summary()
    print("\n".join(report.lines()))
    share = 100 * np.array([(e["objective_nominal"] - e["objective_learned"])
                            / (e["objective_nominal"] - e["objective_optimiser"])
                            for e in report.evaluated])
    print(f"share of the optimiser's reduction: median {np.median(share):.1f} %, 5th / 1st "
          f"percentile {np.percentile(share, 5):.1f} / {np.percentile(share, 1):.1f} %, worst "
          f"{share.min():.1f} %; below 70 %: {np.sum(share < 70)}, below 90 %: "
          f"{np.sum(share < 90)}, worse than none: {np.sum(share < 0)} of {len(share)}")
    print(f"(training and re-simulating {s['evaluated']} held-out motions: {train_time:.1f} s)\n")

    cols, _, _, _ = library_data(args.library)
    motions = []
    family = planner.family
    for i in report.held_out_rows:
        p = parameters_at(cols, i, family)
        motions.append((i, p, item_model(base, p.payload), family.motion(p)))

    for check in (False, True):
        times, cpu = [], []
        for _, p, model, motion in motions:
            answer(planner, model, motion, p.payload, check=check)  # warm: this payload's models
            runs = []
            for _ in range(args.repeat):
                t, c = time.perf_counter(), time.process_time()
                answer(planner, model, motion, p.payload, check=check)
                runs.append((time.perf_counter() - t, time.process_time() - c))
            times.append(min(r[0] for r in runs))
            cpu.append(min(r[1] for r in runs))
        wall_ms, cpu_ms = 1e3 * np.asarray(times), 1e3 * np.asarray(cpu)
        print(f"inference (prediction + trajectory{' + self-check' if check else ''}), "
              f"{len(times)} held-out motions, least of {args.repeat} runs each: process CPU "
              f"time median {np.median(cpu_ms):.2f} ms, max {cpu_ms.max():.2f} ms; wall median "
              f"{np.median(wall_ms):.2f} ms, max {wall_ms.max():.2f} ms")
    print()

    print("| optimiser | motions | simulations to the end of the search: cold start / from "
          "the prediction (median; ratio) | to reach the cold start's final objective + 0.1 %: "
          "cold / from the prediction (median; ratio) | ... from the prediction / the cold start's "
          "simulations to its end (median ratio) | objective cold / refined (median) | reached "
          "the cold start's final objective + 0.1 % from the prediction | sensitivity passes "
          "cold / from the prediction (median) | process CPU s of the search (the steps from the "
          "prediction included; not the step-converged scoring both share), cold / from the "
          "prediction (median; ratio) |")
    print("|---|---|---|---|---|---|---|---|---|")
    settings = planner.settings
    for name, s_, count in (("least squares (library's)", settings, args.refine),
                            ("Nelder-Mead (paper's)", replace(settings, method="nelder-mead"),
                             args.nelder_mead)):
        ends, targets, fr, reached, passes, cpu = [], [], [], 0, [], []
        for i, p, model, motion in motions[:count]:
            cold = plan(model, motion, s_)
            warm, _ = refine(planner, model, motion, p.payload, settings=s_)
            cpu.append((cold.search_cpu_time, warm.search_cpu_time))
            target = cold.search_objective * 1.001
            ends.append((cold.evaluations, warm.evaluations))
            targets.append((_evaluations_to(cold, target), _evaluations_to(warm, target)))
            fr.append(cold.objective_after / warm.objective_after)
            passes.append((cold.jacobians, warm.jacobians))
            hit = min(b for _, b, _ in warm.history) <= target
            reached += hit
            print(f"  motion {i}: simulations cold {cold.evaluations} (to + 0.1 %: "
                  f"{targets[-1][0]}), from the prediction {warm.evaluations} ({targets[-1][1]}"
                  f"{'' if hit else ', never'}); passes {cold.jacobians} / {warm.jacobians}; CPU "
                  f"{cold.search_cpu_time:.3f} / {warm.search_cpu_time:.3f} s; "
                  f"search objective cold {cold.search_objective:.6g}, refined "
                  f"{warm.search_objective:.6g}; history from the prediction "
                  + " ".join(f"{b:.4g}" for _, b, _ in warm.history))
        if ends:
            e, t = np.asarray(ends, float), np.asarray(targets, float)
            j, c = np.asarray(passes, float), np.asarray(cpu)
            print(f"| {name} | {len(e)} | {np.median(e[:, 0]):.0f} / {np.median(e[:, 1]):.0f}; "
                  f"{np.median(e[:, 1] / e[:, 0]):.2f} | {np.median(t[:, 0]):.0f} / "
                  f"{np.median(t[:, 1]):.0f}; {np.median(t[:, 1] / t[:, 0]):.2f} | "
                  f"{np.median(t[:, 1] / e[:, 0]):.2f} | {np.median(fr):.3f} | "
                  f"{reached} of {len(e)} | {np.median(j[:, 0]):.0f} / {np.median(j[:, 1]):.0f} | "
                  f"{np.median(c[:, 0]):.2f} / {np.median(c[:, 1]):.2f}; "
                  f"{np.median(c[:, 1] / c[:, 0]):.2f} |")


def _evaluations_to(result: PlanResult, target: float) -> int:
    """Simulations a search needed until its best objective was <= ``target`` (all of them if
    it never got there: the last column counts the runs that did)."""
    for evaluation, best, _ in result.history:
        if best <= target:
            return evaluation
    return result.evaluations

if __name__ == "__main__":
    main()
