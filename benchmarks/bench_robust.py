"""Robust mode: residual vibration of plans on models other than the one they were optimised on.

Run: ``python benchmarks/bench_robust.py [--out docs/img/robust_insensitivity.png]``. The full
preset (90-degree motion) is planned on the nominal model (n = 5) and in robust mode (mean
objective over the nominal model plus the mean residual vibration over
:data:`flexarm_ros.planner.robust.ROBUST_SET`); these two
plans and the ZV / ZVD shaped nominal motion are then executed (step-converged) on: the nominal
model, n = 10 and n = 20, payload +-20 %, EI +-10 %, damping x0.5 and x2. Prints a Markdown table
(peak residual deflection of the end of link 3, RMS 3D error of P) and draws the insensitivity
curves: peak residual deflection against the payload error and against the first-mode frequency
error (EI scaled by (1 + error)^2).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the source tree, not an install
from flexarm_ros.config import paper_config, paper_motion
from flexarm_ros.model import build_model
from flexarm_ros.planner import PRESETS, plan
from flexarm_ros.planner.compensation import shaped_trajectory, step_converged
from flexarm_ros.planner.robust import ROBUST_SET, Variation, vary

CHECKS = (Variation("nominal (n = 5)"), Variation("n = 10", n=10), Variation("n = 20", n=20),
          Variation("payload +20 %", payload=0.2), Variation("payload -20 %", payload=-0.2),
          Variation("EI +10 %", stiffness=1.1), Variation("EI -10 %", stiffness=0.9),
          Variation("damping x0.5", damping=0.5), Variation("damping x2", damping=2.0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/img/robust_insensitivity.png")
    ap.add_argument("--points", type=int, default=7, help="points per insensitivity curve")
    args = ap.parse_args()
    cfg = paper_config()
    model = build_model(cfg)
    motion = paper_motion(90)
    settings = PRESETS["full"]
    t0 = time.perf_counter()
    nominal = plan(model, motion, settings)
    t1 = time.perf_counter()
    robust = plan(model, motion, settings, robust=tuple(vary(cfg, v) for v in ROBUST_SET))
    t2 = time.perf_counter()
    print(f"nominal plan: search {nominal.search_time:.2f} s ({t1 - t0:.2f} s with scoring); "
          f"robust plan ({1 + len(ROBUST_SET)} models): search {robust.search_time:.2f} s "
          f"({t2 - t1:.2f} s)", flush=True)
    # each candidate: (trajectory, settings to score it with, end of its motion)
    candidates = {"nominal plan": (nominal.trajectory, settings, None),
                  "robust plan": (robust.trajectory, settings, None)}
    for kind in ("zv", "zvd"):
        traj, s, end, _ = shaped_trajectory(model, motion, kind, settings)
        candidates[kind.upper()] = (traj, s, end)

    def score(variation: Variation, name: str) -> dict[str, float]:
        traj, s, end = candidates[name]
        return step_converged(vary(cfg, variation), motion, s, traj, motion_end=end)[0]

    print("| model | " + " | ".join(f"{c}: residual / RMS 3D" for c in candidates) + " |")
    print("|---|" + "---|" * len(candidates))
    for v in CHECKS:
        cells = []
        for name in candidates:
            m = score(v, name)
            cells.append(f"{1e3 * m['peak_residual_deflection_m']:.3f} mm / "
                         f"{1e3 * m['rms_3d_error_m']:.1f} mm")
        print(f"| {v.name} | " + " | ".join(cells) + " |", flush=True)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    errors = np.linspace(-0.2, 0.2, args.points)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    for name in candidates:
        by_payload = [score(Variation("", payload=e), name)["peak_residual_deflection_m"]
                      for e in errors]
        by_freq = [score(Variation("", stiffness=(1 + 0.5 * e) ** 2), name)[
            "peak_residual_deflection_m"] for e in errors]
        ax[0].plot(100 * errors, 1e3 * np.array(by_payload), "o-", label=name)
        ax[1].plot(50 * errors, 1e3 * np.array(by_freq), "o-", label=name)  # f ~ sqrt(EI)
        print(f"{name}: payload {np.round(1e3 * np.array(by_payload), 3).tolist()} mm; "
              f"frequency {np.round(1e3 * np.array(by_freq), 3).tolist()} mm", flush=True)
    ax[0].set(xlabel="payload error [% of link 4's mass, at P]",
              ylabel="peak residual deflection [mm]", title="insensitivity to the payload")
    ax[1].set(xlabel="first-mode frequency error [%] (EI scaled)",
              ylabel="peak residual deflection [mm]", title="insensitivity to the frequency")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend()
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    print(f"written: {args.out}")


if __name__ == "__main__":
    main()
