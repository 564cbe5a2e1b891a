"""PNG figures of simulations and plans (matplotlib, headless Agg backend).

The figures are matplotlib ``Figure`` objects on an Agg canvas (:func:`figure`), without
pyplot: its import and figure manager cost start-up time that a command-line run does not need,
and a figure without a manager needs no closing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["blank_plan_figures", "figure", "plot_plan", "plot_simulation", "plot_task",
           "warm_up"]


def figure(figsize: tuple[float, float]) -> Figure:
    """A new figure of ``figsize`` inches on its own Agg canvas (``fig.savefig`` writes PNG)."""
    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


def plot_simulation(sim, path: str | Path, title: str | None = None) -> None:
    """Three panels: P projected on X0-Y0 (real vs rigid arm, as fig. 8), the radial error
    r_P - r_P^0, and the deflection of the end of link 3 (as fig. 5)."""
    fig = figure((15, 4.4))
    ax = fig.subplots(1, 3)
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



def warm_up() -> None:
    """Draw a small figure with the text and lines of a plan's, into memory: the first figure of
    a process loads fonts and caches text layout (about 0.1 s), which a figure process does
    while it waits for its job (:mod:`flexarm_ros.figure_process`)."""
    import io

    fig, (ax,) = _blank((2, 1.5), 1)
    ax.plot([0.0, 1.0], [0.0, 1.0], "k--", label="rigid arm 0.5")
    ax.plot([0.0, 1.0], [1.0, 0.0], "o", label="Delta alpha (theta2) [deg]")
    ax.set(xlabel="t [s]", ylabel="d theta2/dt [rad/s]", title="fig. 9: velocity")
    ax.legend(fontsize=8)
    _save(fig, io.BytesIO())


TICKS_AHEAD = 10
"""Major ticks made ahead on each axis of a blank figure (the plan's figures use 7-9): matplotlib
makes a tick, its two lines and two labels, when a draw first needs it, a fifth of a figure's
time; a tick more than the axis needs is never drawn."""


def _blank(figsize: tuple[float, float], axes: int) -> tuple[Figure, list[Any]]:
    """An empty figure of ``figsize`` inches with ``axes`` axes side by side, gridded, with fixed
    margins and :data:`TICKS_AHEAD` ticks on every axis: what a figure of a plan is before its
    data (made ahead by a figure process while the plan runs; :func:`_save` writes it)."""
    fig = figure(figsize)
    ax = fig.subplots(1, axes, squeeze=False)[0]
    # fixed margins: tight_layout would lay the text out once more (a third of the time)
    fig.subplots_adjust(left=0.1, right=0.98, bottom=0.12, top=0.92, wspace=0.25)
    for a in ax:
        a.grid(alpha=0.3)
        a.xaxis.get_major_ticks(TICKS_AHEAD)
        a.yaxis.get_major_ticks(TICKS_AHEAD)
    return fig, list(ax)


def _save(fig: Figure, path: Path | Any) -> Path:
    # PNG's zlib at level 1: the same pixels, files ~8 % larger, a tenth of a figure's time less
    fig.savefig(path, dpi=110, pil_kwargs={"compress_level": 1})
    return path


def _fig8(result, fig: Figure, ax: list[Any]) -> None:
    """Fig. 8: P projected on X0-Y0 before and after the optimisation, with the rigid path."""
    nom, com = result.nominal, result.executed
    for a, sim, title in ((ax[0], nom, "before optimisation"), (ax[1], com, "after optimisation")):
        a.plot(nom.P_rigid[:, 0], nom.P_rigid[:, 1], "k--", label="rigid arm (desired path)")
        a.plot(sim.P[:, 0], sim.P[:, 1], "C0" if sim is nom else "C2", label="flexible arm")
        a.set(xlabel="X0 [m]", ylabel="Y0 [m]", title=f"fig. 8: P projected on X0-Y0, {title}")
        a.axis("equal")
        a.legend(loc="lower left")


def _fig9(result, fig: Figure, axes: list[Any]) -> None:
    """Fig. 9: the velocity of the second drive (the paper's theta2), nominal and compensated."""
    nom, com, opt = result.nominal, result.executed, result.compensated
    (ax,) = axes
    j = min(1, nom.theta_d.shape[1] - 1)
    name = result.trajectory.joint_names[j]
    ax.plot(nom.t, nom.theta_d[:, j], "k--", label="nominal")
    ax.plot(com.t, com.theta_d[:, j], "C2", label="compensated (published)")
    if result.settings.boundary == "natural":
        ax.plot(opt.t, opt.theta_d[:, j], "C1--", lw=0.8, label="optimised (before blending)")
    ax.set(xlabel="t [s]", ylabel=f"d {name}/dt [rad/s]", title=f"fig. 9: velocity of {name}")
    ax.legend()


def _fig10(result, fig: Figure, axes: list[Any]) -> None:
    """Fig. 10: the corrections Delta alpha (eq. 9) with their decisive values."""
    opt = result.compensated
    (ax,) = axes
    tr, nt = result.trajectory, result.nominal_trajectory
    for k, d in enumerate(tr.joint_names):
        delta = tr.positions[:, k] - nt.positions[:, k]
        if np.any(delta != 0):
            ax.plot(tr.t, np.degrees(delta), label=f"Delta alpha ({d})")
            if result.settings.boundary == "natural":
                ax.plot(opt.t, np.degrees(opt.theta[:, k] - np.interp(opt.t, nt.t, nt.positions[:, k])),
                        "--", color="0.4", lw=0.8)
    for v in result.decisive_values.values():
        ax.plot(result.knot_times, np.degrees(v), "o", color="0.3")
    ax.set(xlabel="t [s]", ylabel="correction [deg]", title="fig. 10: corrections (eq. 9), knots o")
    ax.legend()


def _fig11(result, fig: Figure, axes: list[Any]) -> None:
    """Fig. 11: the deflection of the end of the first flexible link, before and after."""
    nom, com = result.nominal, result.executed
    (ax,) = axes
    for sim, style, lab in ((nom, "--", "before"), (com, "-", "after")):
        ax.plot(sim.t, 1e3 * sim.tip_deflection[:, 2], "C3" + style, label=f"z (normal), {lab}")
        ax.plot(sim.t, 1e3 * sim.tip_deflection[:, 1], "C0" + style, label=f"y (lateral), {lab}")
    ax.axvline(result.nominal.t[0] + result.trajectory.duration, color="0.5", lw=0.8)
    ax.set(xlabel="t [s]", ylabel="deflection [mm]",
           title="fig. 11: deflection of the end of the flexible link")
    ax.legend(fontsize=8)


PLAN_FIGURES = {"fig8_trajectory_P.png": ((11, 4.8), 2, _fig8),
                "fig9_velocity_theta2.png": ((7, 4), 1, _fig9),
                "fig10_corrections.png": ((7, 4), 1, _fig10),
                "fig11_deflection.png": ((7, 4), 1, _fig11)}
"""The files of :func:`plot_plan`, in order, each with its size (inches), its number of axes and
the function that draws a plan into that blank figure."""


def _part(part: tuple[int, int]) -> list[str]:
    i, count = part
    return list(PLAN_FIGURES)[i::count]


def blank_plan_figures(part: tuple[int, int] = (0, 1)) -> dict[str, tuple[Figure, list[Any]]]:
    """The blank figures of :func:`plot_plan`'s ``part``, by file name: a figure process makes
    them while the plan runs, and draws the plan into them when it comes."""
    return {name: _blank(*PLAN_FIGURES[name][:2]) for name in _part(part)}


def plot_plan(result, out_dir: str | Path, part: tuple[int, int] = (0, 1),
              blanks: dict[str, tuple[Figure, list[Any]]] | None = None) -> list[Path]:
    """The paper's figures 8-11 for a plan: P on X0-Y0 before/after (fig. 8), velocity of the
    second drive (the paper's theta2; fig. 9, file name kept), the corrections Delta alpha
    (fig. 10), deflection of the end of the first flexible link (link 3; fig. 11): the published
    trajectories as executed (step-converged); where the published one is blended
    to rest (the paper's natural spline) the optimised spline is drawn dashed in figs. 9-10.
    ``part`` = (i, count): only the figures i, i + count, ... of :data:`PLAN_FIGURES` (one of
    ``count`` processes drawing them, :mod:`flexarm_ros.figure_process`). ``blanks``: those
    figures made ahead (:func:`blank_plan_figures`; each is drawn once, then dropped), else
    made here."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    blanks = {} if blanks is None else blanks
    files = []
    for name in _part(part):
        size, axes, draw = PLAN_FIGURES[name]
        fig, ax = blanks.pop(name, None) or _blank(size, axes)
        draw(result, fig, ax)
        files.append(_save(fig, out / name))
    return files


def plot_task(path_plan, out_dir: str | Path, title: str = "") -> Path:
    """The 3-D figure of a task (:class:`flexarm_ros.planner.path_compensation.PathPlan`): P of
    the rigid arm on the task's path, and of the flexible arm uncompensated, with static
    compensation only and fully compensated (each its published trajectory executed again,
    step-converged), with the hold after the motion; beside it the 3-D distance of P from the
    path over time (approach, motion, hold)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ref = path_plan.reference
    ta = path_plan.result.settings.approach_time
    fig = figure((13, 5.2))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    t = np.linspace(0.0, ref.duration, 400)
    path = ref.path(t)
    ax.plot(*path.T, "k--", lw=2, label="task path (rigid arm)")
    err = fig.add_subplot(1, 2, 2)
    shown = []
    for v, shift, color in ((path_plan.uncompensated, 0.0, "C3"), (path_plan.static, 0.0, "C1"),
                            (path_plan.full, ta, "C0")):
        sim = v.simulation
        tm = sim.t - shift  # motion time: 0 at the start of the motion
        ax.plot(*sim.P[tm >= 0].T, color, lw=1.2,
                label=f"{v.name}: RMS {1e3 * v.metrics['rms_3d_error_m']:.3g} mm")
        shown.append(sim.P[tm >= 0])
        e = np.linalg.norm(sim.P - ref.path(tm), axis=1)
        err.semilogy(tm, np.maximum(1e3 * e, 1e-4), color, label=v.name)
    pts = np.vstack(shown + [path])
    # equal scale on every axis (an axis shorter than a third of the longest is drawn longer)
    span = np.ptp(pts, axis=0)
    box = np.maximum(span, span.max() / 3)
    mid = 0.5 * (pts.max(axis=0) + pts.min(axis=0))
    for k, setter in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
        setter(mid[k] - 0.55 * box[k], mid[k] + 0.55 * box[k])
    ax.set_box_aspect(box)
    from matplotlib.ticker import MaxNLocator

    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(4))
    ax.set(xlabel="X0 [m]", ylabel="Y0 [m]", zlabel="Z0 [m]",
           title="P in space, motion and hold (equal scale)")
    ax.legend(loc="upper left", fontsize=8)
    err.axvline(0.0, color="0.5", lw=0.8)
    err.axvline(ref.duration, color="0.5", lw=0.8)
    err.set(xlabel="t [s] (0: start of the motion; before it the approach)",
            ylabel="|P - path| [mm]", title="3-D distance of P from the task's path")
    err.grid(alpha=0.3, which="both")
    err.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    name = out / "task_path_3d.png"
    fig.savefig(name, dpi=110)
    return name
