"""Robust mode: residual vibration of plans on models other than the one they were optimised on.

Run: ``python benchmarks/bench_robust.py [--out docs/img/robust_insensitivity.png]``. The 90-degree
motion is planned on the nominal model (n = 5) with the full preset (n3 = 12) and with the
robust preset's knots (n3 = 20), and in robust mode (preset ``robust``: n3 = 20, the nominal
objective plus ``robust_weight`` x the mean residual vibration over
:data:`flexarm_ros.planner.robust.ROBUST_SET`; ``--power P``: the p-norm instead of the mean,
``--weight W``: another weight); these plans and the ZV / ZVD shaped nominal
motion are then executed (step-converged) on: the nominal model, n = 10 and n = 20, payload
+-20 %, EI +-10 %, damping x0.5 and x2. Prints a Markdown table (peak residual deflection of the
end of link 3, RMS 3D error of P) and draws the insensitivity curves: peak residual deflection
against the payload error and against the first-mode frequency error (EI scaled by
(1 + error)^2).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the source tree, not an install
from flexarm_ros.description.motion import paper_motion
from flexarm_ros.description.spec import paper_config
from flexarm_ros.model import build_model
from flexarm_ros.planner import PRESETS, plan
from flexarm_ros.planner.problem import step_converged
from flexarm_ros.planner.robust import ROBUST_SET, Variation, vary
from flexarm_ros.planner.shaping import shaped_trajectory

CHECKS = (Variation("nominal (n = 5)"), Variation("n = 10", n=10), Variation("n = 20", n=20),
          Variation("payload +20 %", payload=0.2), Variation("payload -20 %", payload=-0.2),
          Variation("EI +10 %", stiffness=1.1), Variation("EI -10 %", stiffness=0.9),
          Variation("damping x0.5", damping=0.5), Variation("damping x2", damping=2.0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/img/robust_insensitivity.png")
    ap.add_argument("--points", type=int, default=7, help="points per insensitivity curve")
    ap.add_argument("--power", type=float, default=None, help="robust_power (default: preset's)")
    ap.add_argument("--weight", type=float, default=None,
                    help="robust_weight (default: preset's)")
    args = ap.parse_args()
    cfg = paper_config()
    model = build_model(cfg)
    motion = paper_motion(90)
    settings = PRESETS["full"]
    robust_settings = PRESETS["robust"]
    if args.power is not None:
        robust_settings = replace(robust_settings, robust_power=args.power)
    if args.weight is not None:
        robust_settings = replace(robust_settings, robust_weight=args.weight)
    nominal = plan(model, motion, settings)
    nominal20 = plan(model, motion, replace(robust_settings, robust_power=1.0))
    robust = plan(model, motion, robust_settings, robust=tuple(vary(model, v) for v in ROBUST_SET))
    for name, r in (("nominal plan (n3 = 12)", nominal), ("nominal plan (n3 = 20)", nominal20),
                    (f"robust plan ({1 + len(ROBUST_SET)} models, n3 = 20, p = "
                     f"{robust_settings.robust_power:g}, w = {robust_settings.robust_weight:g})",
                     robust)):
        print(f"{name}: search {r.search_time:.2f} s (CPU {r.search_cpu_time:.2f} s), "
              f"{r.evaluations} simulations", flush=True)
    # each candidate: (trajectory, settings to score it with, end of its motion)
    candidates = {"nominal plan": (nominal.trajectory, settings, None),
                  "nominal plan, n3 = 20": (nominal20.trajectory, settings, None),
                  "robust plan": (robust.trajectory, settings, None)}
    for kind in ("zv", "zvd"):
        traj, s, end, _ = shaped_trajectory(model, motion, kind, settings)
        candidates[kind.upper()] = (traj, s, end)

    def score(variation: Variation, name: str) -> dict[str, float]:
        traj, s, end = candidates[name]
        return step_converged(vary(model, variation), motion, s, traj, motion_end=end)[0]

    print("| model | " + " | ".join(f"{c}: residual / RMS 3D" for c in candidates) + " |")
    print("|---|" + "---|" * len(candidates))
    residual: dict[tuple[str, str], float] = {}
    for v in CHECKS:
        cells = []
        for name in candidates:
            m = score(v, name)
            residual[v.name, name] = m["peak_residual_deflection_m"]
            cells.append(f"{1e3 * m['peak_residual_deflection_m']:.3f} mm / "
                         f"{1e3 * m['rms_3d_error_m']:.1f} mm")
        print(f"| {v.name} | " + " | ".join(cells) + " |", flush=True)
    # the test: n = 20 and payload +-20 % within 2x of the nominal figure
    published = residual[CHECKS[0].name, "nominal plan"]
    for name in candidates:
        worst = max(residual[v, name] for v in ("n = 20", "payload +20 %", "payload -20 %"))
        print(f"{name}: worst of n = 20, payload +-20 %: {1e3 * worst:.3f} mm = "
              f"{worst / residual[CHECKS[0].name, name]:.2f}x its own nominal figure, "
              f"{worst / published:.2f}x the nominal plan's ({1e3 * published:.3f} mm)")

    errors = np.linspace(-0.2, 0.2, args.points)
    curves = {}
    for name in candidates:
        by_payload = [score(Variation("", payload=e), name)["peak_residual_deflection_m"]
                      for e in errors]
        by_freq = [score(Variation("", stiffness=(1 + 0.5 * e) ** 2), name)[
            "peak_residual_deflection_m"] for e in errors]
        curves[name] = (1e3 * np.array(by_payload), 1e3 * np.array(by_freq))
        print(f"{name}: payload {np.round(curves[name][0], 3).tolist()} mm; "
              f"frequency {np.round(curves[name][1], 3).tolist()} mm", flush=True)
    draw_curves(errors, curves, args.out)
    print(f"written: {args.out}")


def draw_curves(errors: np.ndarray, curves: dict[str, tuple[np.ndarray, np.ndarray]],
                out: str) -> None:
    """The insensitivity curves (residual in mm against the payload error and the first-mode
    frequency error, f ~ sqrt(EI)), log scale: the plans differ by three decades."""
    from flexarm_ros.plots import figure

    fig = figure((11, 4.2))
    ax = fig.subplots(1, 2)
    for name, (by_payload, by_freq) in curves.items():
        ax[0].semilogy(100 * errors, by_payload, "o-", label=name)
        ax[1].semilogy(50 * errors, by_freq, "o-", label=name)
    ax[0].set(xlabel="payload error [% of link 4's mass, at P]",
              ylabel="peak residual deflection [mm]", title="insensitivity to the payload")
    ax[1].set(xlabel="first-mode frequency error [%] (EI scaled)",
              ylabel="peak residual deflection [mm]", title="insensitivity to the frequency")
    for a in ax:
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=8)
    fig.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)


if __name__ == "__main__":
    main()
