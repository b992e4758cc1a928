"""Figures of a run (matplotlib, Agg backend: no screen needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .runner import RunResult  # noqa: E402


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_speed_gap(result: RunResult, path: Path) -> None:
    """Target and ego speed (top) and gap (bottom) of every controller (thesis figs. 13-14, 17-18)."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    first = next(iter(result.trajectories.values())).columns
    ax1.plot(first["t_s"], first["target_speed_mps"], "k-", lw=1.6, label="target")
    for name, traj in result.trajectories.items():
        c = traj.columns
        ax1.plot(c["t_s"], c["ego_speed_mps"], lw=1.1, label=name)
        ax2.plot(c["t_s"], c["gap_m"], lw=1.1, label=name)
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


def plot_run(result: RunResult, folder: Path) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / "speed_gap.png"]
    plot_speed_gap(result, paths[0])
    return paths
