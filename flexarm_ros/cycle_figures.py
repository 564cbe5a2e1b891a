"""Figures of the cycle-time study (issue 22): duration against residual vibration for the
minimum-time plan and its baselines, and the duration against the residual bound."""

from __future__ import annotations

from pathlib import Path

from flexarm_ros.plots import figure

LABELS = {"minimise_time": "--minimise-time (compensated chain)",
          "rigid": "rigid time-optimal (S-curve at the limits)",
          "zv": "rigid time-optimal + ZV", "zvd": "rigid time-optimal + ZVD",
          "file_plan": "project planner at the file's t_k"}


def plot_duration_residual(study: dict, path: str | Path, title: str = "") -> Path:
    """Duration (s) against the peak residual vibration of P (mm, log) of every entry of
    ``study["points"]`` (name -> {duration_s, peak_residual_P_vibration_m}), with T*, 1.1 T* and
    the residual bound."""
    fig = figure((7.5, 4.8))
    ax = fig.subplots()
    tried = study.get("plans", [])
    if tried:  # every duration the search tried (feasible or not)
        ax.plot([c["duration_s"] for c in tried],
                [1e3 * c["peak_residual_P_vibration_m"] for c in tried], "x", color="0.5",
                label="durations tried by --minimise-time")
    for k, (name, p) in enumerate(study["points"].items()):
        ax.plot(p["duration_s"], 1e3 * p["peak_residual_P_vibration_m"], "o*sD^"[k % 5],
                ms=9, label=LABELS.get(name, name))
    T = study["lower_bound_T_star_s"]
    ax.axvline(T, color="k", ls="--", lw=1, label=f"T* = {T:.3f} s (bang-bang bound)")
    ax.axvline(1.1 * T, color="k", ls=":", lw=1, label="1.1 T*")
    ax.axhline(1e3 * study["residual_bound_m"], color="C3", ls="--", lw=1,
               label=f"residual bound {1e3 * study['residual_bound_m']:g} mm")
    ax.set(xlabel="duration of the motion [s]", ylabel="peak residual vibration of P [mm]",
           yscale="log", title=title or "duration vs residual vibration")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, path)


def plot_bound_sweep(sweeps: dict[str, list[dict]], path: str | Path) -> Path:
    """Duration found against the residual bound (mm, log), one line per motion."""
    fig = figure((6.5, 4.2))
    ax = fig.subplots()
    for name, rows in sweeps.items():
        rows = [r for r in rows if r["duration_s"] is not None]
        ax.plot([1e3 * r["residual_bound_m"] for r in rows],
                [r["duration_s"] / r["lower_bound_T_star_s"] for r in rows], "o-", label=name)
    ax.axhline(1.1, color="k", ls=":", lw=1, label="1.1 T*")
    ax.set(xscale="log", xlabel="residual bound r [mm]", ylabel="duration found / T*",
           title="shortest motion vs the residual bound")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
