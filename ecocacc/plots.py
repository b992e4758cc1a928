"""Figures of a run (matplotlib, Agg backend: no screen needed)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .background_plots import mpc_trajectories as _mpc_trajectories  # noqa: E402
from .background_plots import run_figures  # noqa: E402

if TYPE_CHECKING:  # (not imported at run time: the background plotter's helper loads only matplotlib and numpy)
    from .runner import RunResult


MAX_LINE_POINTS = 4000
"""A time line with more samples than this is drawn decimated (:func:`_line`): the figures are about
1000 pixels wide, so each column of pixels still gets its samples' extremes."""


def _line(t, y, max_points: int = MAX_LINE_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) for ``ax.plot``: as they are up to ``max_points`` samples, else each of max_points/2 runs of
    consecutive samples reduced to its minimum and maximum in time order (the drawn envelope is the
    same at the figure's resolution: a udds line has 13690 samples for ~1000 pixel columns)."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    n = len(y)
    if n <= max_points:
        return t, y
    width = -(-n // (max_points // 2))                    # samples per run
    runs = -(-n // width)
    block = np.concatenate([y, np.full(runs * width - n, y[-1])]).reshape(runs, width)  # last run padded
    base = np.arange(runs) * width
    keep = np.concatenate([[0, n - 1], base + np.argmin(block, axis=1), base + np.argmax(block, axis=1)])
    keep = np.unique(np.minimum(keep, n - 1))
    return t[keep], y[keep]


def _save(fig, path: Path, tight: bool = False, right_in: float = 0.2) -> None:
    # Fixed margins (in inches) instead of tight_layout, which draws every figure an extra time (half the
    # plotting time of a run); ``right_in`` leaves room for a legend outside the axes; tight only for
    # the torque validation's grid. Fast PNG compression.
    if tight:
        fig.tight_layout()
    else:
        w, h = fig.get_size_inches()
        fig.subplots_adjust(left=0.8 / w, right=1 - right_in / w, bottom=0.55 / h, top=1 - 0.4 / h, hspace=0.3)
    fig.savefig(path, dpi=110, format="png", pil_kwargs={"compress_level": 1})
    plt.close(fig)


def plot_speed_gap(result: RunResult, path: Path) -> None:
    """Target and ego speed (top) and gap (bottom) of every controller (thesis figs. 13-14, 17-18)."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    first = next(iter(result.trajectories.values())).columns
    ax1.plot(*_line(first["t_s"], first["target_speed_mps"]), "k-", lw=1.6, label="target")
    for name, traj in result.trajectories.items():
        c = traj.columns
        ax1.plot(*_line(c["t_s"], c["ego_speed_mps"]), lw=1.1, label=name)
        ax2.plot(*_line(c["t_s"], c["gap_m"]), lw=1.1, label=name)
    ax1.set_ylabel("speed [m/s]")
    ax1.legend(loc="best", fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.ticklabel_format(axis="y", useOffset=False)
    lo, hi = ax2.get_ylim()
    if hi - lo < 2.0:  # a gap held to the millimetre would otherwise show noise as a swing
        mid = 0.5 * (lo + hi)
        ax2.set_ylim(mid - 1.0, mid + 1.0)
    ax2.set_ylabel("gap [m]")
    ax2.set_xlabel("time [s]")
    ax2.grid(alpha=0.3)
    ax2.legend(loc="best", fontsize=8)
    ax1.set_title(f"{result.scenario.name}: speed and gap")
    _save(fig, path)


def _plot_relative_speed_gap(series: dict, title: str, path: Path) -> None:
    """Relative speed (target − ego) and gap of each named series (mappings with t_s, speeds, gap_m)."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for name, c in series.items():
        ax1.plot(*_line(c["t_s"], c["target_speed_mps"] - c["ego_speed_mps"]), lw=1.2, label=name)
        ax2.plot(*_line(c["t_s"], c["gap_m"]), lw=1.2, label=name)
    ax1.set_ylabel("target − ego speed [m/s]")
    ax2.set_ylabel("gap [m]")
    ax2.set_xlabel("time [s]")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    ax1.set_title(title)
    _save(fig, path)


def plot_relative_speed_gap(result: RunResult, path: Path) -> None:
    """Relative speed (target − ego) and gap in closed loop of every MPC controller (thesis figs. 9-10)."""
    series = {n: t.columns for n, t in _mpc_trajectories(result).items()}
    _plot_relative_speed_gap(series, f"{result.scenario.name}: closed loop, relative speed and gap", path)


def plot_open_loop_plans(result: RunResult, path: Path) -> None:
    """The open-loop plan of each MPC controller at t = 0: relative speed and gap over the horizon."""
    series = {n: t.plans[0] for n, t in _mpc_trajectories(result).items()}
    _plot_relative_speed_gap(series, f"{result.scenario.name}: open-loop plans at t = 0", path)


def plot_solve_times(result: RunResult, path: Path) -> None:
    """Solve time per step of every MPC controller against the sample time Ts (thesis fig. 19)."""
    trajs = _mpc_trajectories(result)
    fig, ax = plt.subplots(figsize=(10, 4))
    for name, traj in trajs.items():
        c = traj.columns
        ax.plot(*_line(c["t_s"][:-1], 1e3 * c["solve_time_s"][:-1]), lw=0.8, label=name)
    ax.axhline(1e3 * result.scenario.ts_s, color="k", ls="--", lw=1.2, label=f"Ts = {result.scenario.ts_s:g} s")
    ax.set_ylabel("solve time per step [ms]")
    ax.set_xlabel("time [s]")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{result.scenario.name}: controller computation time")
    _save(fig, path)


def plot_energy_cumulative(result: RunResult, path: Path) -> None:
    """Cumulative battery (electrochemical) energy of every controller (thesis fig. 16)."""
    fig, ax = plt.subplots(figsize=(10, 4.5))
    for name, r in result.energy.items():
        s = r.steps
        t = s["t_s"] + r.ts_s
        ax.plot(*_line(t, np.cumsum(s["battery_chem_J"]) / 3.6e6 * 1000.0), lw=1.2, label=name)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("battery energy [Wh]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{result.scenario.name}: cumulative battery energy (QSS evaluator)")
    _save(fig, path)


def plot_soc(result: RunResult, path: Path) -> None:
    """Battery state of charge of every controller."""
    fig, ax = plt.subplots(figsize=(10, 4))
    for name, r in result.energy.items():
        s = r.steps
        t = np.append(s["t_s"], s["t_s"][-1] + r.ts_s)
        ax.plot(*_line(t, 100.0 * np.append(s["soc"], r.soc_final)), lw=1.2, label=name)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("SOC [%]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{result.scenario.name}: state of charge")
    _save(fig, path)


def plot_energy_breakdown(result: RunResult, path: Path) -> None:
    """Where the battery energy went, per controller (stacked bars; kinetic change may be negative)."""
    from .qss import ENERGY_TERMS

    names = list(result.energy)
    fig, ax = plt.subplots(figsize=(max(6, 1.6 * len(names) + 3), 4.8))
    x = np.arange(len(names))
    pos = np.zeros(len(names))
    neg = np.zeros(len(names))
    for term in ENERGY_TERMS:
        vals = np.array([result.energy[n].totals[term] for n in names]) / 3.6e6 * 1000.0
        bottom = np.where(vals >= 0, pos, neg)
        ax.bar(x, vals, 0.6, bottom=bottom, label=term[:-2].replace("_", " "))
        pos += np.maximum(vals, 0)
        neg += np.minimum(vals, 0)
    tot = [result.energy[n].totals["battery_chem_J"] / 3.6e6 * 1000.0 for n in names]
    ax.plot(x, tot, "k_", ms=30, mew=2, label="battery (electrochemical)")
    ax.set_xticks(x, names)
    ax.set_ylabel("energy [Wh]")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8)
    ax.set_title(f"{result.scenario.name}: energy breakdown")
    _save(fig, path, right_in=2.3)  # the legend's column (longest label "battery (electrochemical)")


def plot_torque_validation(scenario: str, res: dict, path: Path) -> None:
    """Controller torque vs evaluator torque over time, and their scatter (thesis fig. 15)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    n = len(res)
    fig, axes = plt.subplots(n, 2, figsize=(12, 3.2 * n), squeeze=False,
                             gridspec_kw={"width_ratios": [3, 1]})
    for (name, r), (ax_t, ax_s) in zip(res.items(), axes):
        ax_t.plot(r["t_s"], r["controller_torque_Nm"], lw=1.0, label="controller")
        ax_t.plot(r["t_s"], r["evaluator_torque_Nm"], lw=1.0, label="evaluator (QSS)")
        ax_t.set_ylabel("motor torque [Nm]")
        ax_t.set_title(f"{scenario} / {name}: RMSE {r['rmse_Nm']:.1f} Nm, bias {r['bias_Nm']:+.1f} Nm")
        ax_t.grid(alpha=0.3)
        ax_t.legend(fontsize=8)
        lo = min(r["controller_torque_Nm"].min(), r["evaluator_torque_Nm"].min())
        hi = max(r["controller_torque_Nm"].max(), r["evaluator_torque_Nm"].max())
        ax_s.plot([lo, hi], [lo, hi], "k--", lw=0.8)
        ax_s.plot(r["controller_torque_Nm"], r["evaluator_torque_Nm"], ".", ms=2)
        ax_s.set_xlabel("controller [Nm]")
        ax_s.set_ylabel("evaluator [Nm]")
        ax_s.set_title(f"R² = {r['r2']:.4f}")
        ax_s.grid(alpha=0.3)
    axes[-1][0].set_xlabel("time [s]")
    _save(fig, path, tight=True)


def plot_run(result: RunResult, folder: Path, only: Sequence[str] | None = None) -> list[Path]:
    """The figures of a run (:func:`ecocacc.background_plots.run_figures`) into ``folder``; ``only``: just
    these file names. ``result``: a RunResult, or what :func:`ecocacc.background_plots.plot_input` keeps
    of one (the same attributes)."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for fname in run_figures(result):
        if only is None or fname in only:
            paths.append(folder / fname)
            FIGURES[fname](result, paths[-1])
    return paths


FIGURES = {"speed_gap.png": plot_speed_gap, "relative_speed_gap.png": plot_relative_speed_gap,
           "open_loop_plans.png": plot_open_loop_plans, "solve_times.png": plot_solve_times,
           "energy_cumulative.png": plot_energy_cumulative, "soc.png": plot_soc,
           "energy_breakdown.png": plot_energy_breakdown}
