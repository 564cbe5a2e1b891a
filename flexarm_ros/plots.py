"""PNG figures of simulations and plans (matplotlib, headless Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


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


__all__ = ["plot_simulation"]
