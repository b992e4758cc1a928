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
    ax2.set_ylabel("gap [m]")
    ax2.set_xlabel("time [s]")
    ax2.grid(alpha=0.3)
    ax2.legend(loc="best", fontsize=8)
    ax1.set_title(f"{result.scenario.name}: speed and gap")
    _save(fig, path)


def _mpc_trajectories(result: RunResult) -> dict:
    """Trajectories that carry an open-loop plan at step 0 (the MPC controllers)."""
    return {n: t for n, t in result.trajectories.items() if 0 in t.plans}


def plot_relative_speed_gap(result: RunResult, path: Path) -> None:
    """Relative speed (target − ego) and gap in closed loop of every MPC controller (thesis figs. 9-10)."""
    trajs = _mpc_trajectories(result)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for name, traj in trajs.items():
        c = traj.columns
        ax1.plot(c["t_s"], c["target_speed_mps"] - c["ego_speed_mps"], lw=1.2, label=name)
        ax2.plot(c["t_s"], c["gap_m"], lw=1.2, label=name)
    ax1.set_ylabel("target − ego speed [m/s]")
    ax2.set_ylabel("gap [m]")
    ax2.set_xlabel("time [s]")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    ax1.set_title(f"{result.scenario.name}: closed loop, relative speed and gap")
    _save(fig, path)


def plot_open_loop_plans(result: RunResult, path: Path) -> None:
    """The open-loop plan of each MPC controller at t = 0: relative speed and gap over the horizon."""
    trajs = _mpc_trajectories(result)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for name, traj in trajs.items():
        plan = traj.plans[0]
        ax1.plot(plan["t_s"], plan["target_speed_mps"] - plan["ego_speed_mps"], lw=1.2, label=name)
        ax2.plot(plan["t_s"], plan["gap_m"], lw=1.2, label=name)
    ax1.set_ylabel("target − ego speed [m/s]")
    ax2.set_ylabel("gap [m]")
    ax2.set_xlabel("time [s]")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    ax1.set_title(f"{result.scenario.name}: open-loop plans at t = 0")
    _save(fig, path)


def plot_solve_times(result: RunResult, path: Path) -> None:
    """Solve time per step of every MPC controller against the sample time Ts (thesis fig. 19)."""
    trajs = _mpc_trajectories(result)
    fig, ax = plt.subplots(figsize=(10, 4))
    for name, traj in trajs.items():
        c = traj.columns
        ax.plot(c["t_s"][:-1], 1e3 * c["solve_time_s"][:-1], lw=0.8, label=name)
    ax.axhline(1e3 * result.scenario.ts_s, color="k", ls="--", lw=1.2, label=f"Ts = {result.scenario.ts_s:g} s")
    ax.set_ylabel("solve time per step [ms]")
    ax.set_xlabel("time [s]")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"{result.scenario.name}: controller computation time")
    _save(fig, path)


def plot_run(result: RunResult, folder: Path) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / "speed_gap.png"]
    plot_speed_gap(result, paths[0])
    if _mpc_trajectories(result):
        for fname, func in (("relative_speed_gap.png", plot_relative_speed_gap),
                            ("open_loop_plans.png", plot_open_loop_plans),
                            ("solve_times.png", plot_solve_times)):
            paths.append(folder / fname)
            func(result, paths[-1])
    return paths
