"""PNG figures of simulations and plans (matplotlib, headless Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

__all__ = ["plot_plan", "plot_simulation", "plt"]


def plot_simulation(sim, path: str | Path, title: str | None = None) -> None:
    """Three panels: P projected on X0-Y0 (real vs rigid arm, as fig. 8), the radial error
    r_P - r_P^0, and the deflection of the end of link 3 (as fig. 5)."""
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.4))
    ax[0].plot(sim.P_rigid[:, 0], sim.P_rigid[:, 1], "k--", label="rigid arm")
    ax[0].plot(sim.P[:, 0], sim.P[:, 1], "C0", label=f"flexible ({sim.variant})")
    ax[0].set(xlabel="X0 [m]", ylabel="Y0 [m]", title="P projected on X0-Y0")
    ax[0].axis("equal")
    ax[0].legend()
    ax[1].plot(sim.t, 1e3 * (sim.radius - sim.radius_rigid))
    ax[1].set(xlabel="t [s]", ylabel="r_P - r_P0 [mm]", title="radial error of P (eq. 7)")
    for k, lab in enumerate(("x (along link)", "y (horizontal)", "z (normal, up)")):
        ax[2].plot(sim.t, 1e3 * sim.tip_deflection[:, k], label=lab)
    ax[2].set(xlabel="t [s]", ylabel="deflection [mm]", title="end of the flexible link")
    ax[2].legend()
    for a in ax:
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)



def plot_plan(result, out_dir: str | Path) -> list[Path]:
    """The paper's figures 8-11 for a plan: P on X0-Y0 before/after (fig. 8), velocity of theta2
    (fig. 9), the corrections Delta alpha (fig. 10), deflection of the end of link 3 (fig. 11):
    the published trajectories as executed (step-converged); where the published one is blended
    to rest (the paper's natural spline) the optimised spline is drawn dashed in figs. 9-10."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    nom, com = result.nominal, result.executed
    blended = result.settings.boundary == "natural"
    opt = result.compensated
    paths = []

    def save(fig, name: str) -> None:
        for a in fig.axes:
            a.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        paths.append(out / name)

    fig, ax = plt.subplots(1, 2, figsize=(11, 4.8))
    for a, sim, title in ((ax[0], nom, "before optimisation"), (ax[1], com, "after optimisation")):
        a.plot(nom.P_rigid[:, 0], nom.P_rigid[:, 1], "k--", label="rigid arm (desired path)")
        a.plot(sim.P[:, 0], sim.P[:, 1], "C0" if sim is nom else "C2", label="flexible arm")
        a.set(xlabel="X0 [m]", ylabel="Y0 [m]", title=f"fig. 8: P projected on X0-Y0, {title}")
        a.axis("equal")
        a.legend(loc="lower left")
    save(fig, "fig8_trajectory_P.png")

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(nom.t, nom.theta_d[:, 1], "k--", label="nominal")
    ax.plot(com.t, com.theta_d[:, 1], "C2", label="compensated (published)")
    if blended:
        ax.plot(opt.t, opt.theta_d[:, 1], "C1--", lw=0.8, label="optimised (before blending)")
    ax.set(xlabel="t [s]", ylabel="d theta2/dt [rad/s]", title="fig. 9: velocity of theta2")
    ax.legend()
    save(fig, "fig9_velocity_theta2.png")

    fig, ax = plt.subplots(figsize=(7, 4))
    tr, nt = result.trajectory, result.nominal_trajectory
    for k, d in enumerate(tr.joint_names):
        delta = tr.positions[:, k] - nt.positions[:, k]
        if np.any(delta != 0):
            ax.plot(tr.t, np.degrees(delta), label=f"Delta alpha ({d})")
            if blended:
                ax.plot(opt.t, np.degrees(opt.theta[:, k] - np.interp(opt.t, nt.t, nt.positions[:, k])),
                        "--", color="0.4", lw=0.8)
    for v in result.decisive_values.values():
        ax.plot(result.knot_times, np.degrees(v), "o", color="0.3")
    ax.set(xlabel="t [s]", ylabel="correction [deg]", title="fig. 10: corrections (eq. 9), knots o")
    ax.legend()
    save(fig, "fig10_corrections.png")

    fig, ax = plt.subplots(figsize=(7, 4))
    for sim, style, lab in ((nom, "--", "before"), (com, "-", "after")):
        ax.plot(sim.t, 1e3 * sim.tip_deflection[:, 2], "C3" + style, label=f"z (normal), {lab}")
        ax.plot(sim.t, 1e3 * sim.tip_deflection[:, 1], "C0" + style, label=f"y (lateral), {lab}")
    ax.axvline(result.nominal.t[0] + result.trajectory.duration, color="0.5", lw=0.8)
    ax.set(xlabel="t [s]", ylabel="deflection [mm]",
           title="fig. 11: deflection of the end of the flexible link")
    ax.legend(fontsize=8)
    save(fig, "fig11_deflection.png")
    return paths
