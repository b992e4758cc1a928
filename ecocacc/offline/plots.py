"""Figures of the offline benchmark (thesis figs. 5-8): all methods on shared axes."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

STYLE = {"pmp": dict(color="k", lw=1.8), "dp": dict(color="tab:orange", lw=1.2, ls="--"),
         "nlp": dict(color="tab:blue", lw=1.0, ls=":"), "nlp_drag": dict(color="tab:green", lw=1.0, ls="-.")}


def plot_offline(report, folder: Path) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    sols = {k: s for k, s in report.solutions.items() if len(s.t_s)}
    name = report.config.spec.name
    paths = []
    fig, ax = plt.subplots(figsize=(9, 4))
    for k, s in sols.items():
        step = k != "pmp"
        if step:
            ax.step(s.t_s, s.torque_Nm, where="post", label=k, **STYLE.get(k, {}))
        else:
            ax.plot(s.t_s, s.torque_Nm, label=k, **STYLE.get(k, {}))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("motor torque [Nm]")
    ax.set_title(f"{name}: optimal motor torque (figs. 5, 7)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    paths.append(folder / "torque.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for k, s in sols.items():
        a1.plot(s.t_s, s.speed_mps, label=k, **STYLE.get(k, {}))
        a2.plot(s.t_s, s.pos_m, label=k, **STYLE.get(k, {}))
        a3.step(s.t_s, s.brake_N, where="post", label=k, **STYLE.get(k, {}))
    a1.set_ylabel("speed [m/s]")
    a2.set_ylabel("position [m]")
    a3.set_ylabel("brake force [N]")
    a3.set_xlabel("time [s]")
    a1.set_title(f"{name}: optimal speed and position (figs. 6, 8)")
    for a in (a1, a2, a3):
        a.grid(alpha=0.3)
    a1.legend()
    fig.tight_layout()
    paths.append(folder / "speed_position.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths
