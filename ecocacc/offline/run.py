"""Run the offline benchmark with every method and report (library side of ``ecocacc offline``)."""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import pandas as pd

from .problem import OfflineConfig
from .result import OfflineSolution, failed


@dataclass
class OfflineReport:
    config: OfflineConfig
    solutions: dict[str, OfflineSolution]
    grid_runs: list[OfflineSolution] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        prob = self.config.problem
        out: dict[str, Any] = {"config": self.config.spec.name, "problem": prob.spec.model_dump(),
                               "vehicle": prob.vehicle.name}
        ref = self.solutions.get("pmp")
        ref_cost = ref.cost_J if ref is not None and ref.success else None
        for name, sol in self.solutions.items():
            d = sol.summary(prob if not name.endswith("_drag") else prob.with_air_drag())
            if ref_cost and sol.success and name != "pmp" and not name.endswith("_drag"):
                d["cost_vs_pmp_pct"] = 100.0 * (sol.cost_J - ref_cost) / ref_cost
            out[name] = d
        if self.grid_runs:
            out["dp_grids"] = [g.summary(prob) for g in self.grid_runs]
        return out

    def trajectories(self) -> pd.DataFrame:
        frames = [s.to_pandas() for s in self.solutions.values() if len(s.t_s)]
        return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def _guarded(method: str, fn: Callable[[], OfflineSolution], progress=None) -> OfflineSolution:
    """A solver failure becomes a failed result, never an exception. ``progress``: see :func:`run_offline`."""
    from .. import interrupt

    t0 = time.perf_counter()
    if progress is not None:
        progress.start(method, 1, "stages" if method.startswith("dp") else "solves")
    try:
        sol = fn()
        interrupt.check()  # IPOPT swallows Ctrl-C and returns: stop instead of recording that result
    except Exception as exc:  # noqa: BLE001 - any solver crash is recorded, the run goes on
        last = traceback.format_exception_only(type(exc), exc)[-1].strip()
        sol = failed(method, f"solver raised {last}", time.perf_counter() - t0, "error")
    if progress is not None:
        progress.set(1, 1)
    return sol


def run_offline(cfg: OfflineConfig, progress=None) -> OfflineReport:
    """Solve the benchmark by every method of the config.

    ``progress`` (optional, e.g. :class:`ecocacc.cli.progress.Progress`) gets
    ``start(method, total)`` before each method and ``set(done, total)`` as it
    goes (per stage for DP, once at the end for the others).
    """
    from .dp import solve_dp
    from .nlp import solve_nlp
    from .pmp import solve_pmp

    def stages(done, total):
        if progress is not None:
            progress.set(done, total)

    spec, prob = cfg.spec, cfg.problem
    sols: dict[str, OfflineSolution] = {}
    if "pmp" in spec.methods:
        sols["pmp"] = _guarded("pmp", lambda: solve_pmp(prob, spec.pmp), progress)
    if "dp" in spec.methods:
        sols["dp"] = _guarded("dp", lambda: solve_dp(prob, spec.dp, progress=stages), progress)
    if "nlp" in spec.methods:
        sols["nlp"] = _guarded("nlp", lambda: solve_nlp(prob, spec.nlp), progress)
        if spec.nlp.drag_variant and not prob.air_drag:
            sols["nlp_drag"] = _guarded("nlp_drag", lambda: solve_nlp(prob.with_air_drag(), spec.nlp,
                                                                      initial=sols["nlp"]), progress)
    grid_runs = []
    if "dp" in spec.methods:
        for i, g in enumerate(spec.dp.compare_grids):
            grid_runs.append(_guarded(f"dp_grid{i + 1}", lambda g=g, i=i: solve_dp(prob, spec.dp, g, f"dp_grid{i + 1}",
                                                                                  progress=stages), progress))
    return OfflineReport(cfg, sols, grid_runs)


def format_table(report: OfflineReport) -> str:
    s = report.summary()
    prob = report.config.problem.spec
    lines = [f"{report.config.spec.name}: {prob.distance_m:g} m in {prob.duration_s:g} s, "
             f"air drag {'on' if prob.air_drag else 'off'}"]
    head = f"{'method':<10} {'cost_J':>12} {'vs pmp':>9} {'ds_end_m':>10} {'dv_end_mps':>11} {'time_s':>8}  status"
    lines += [head, "-" * len(head)]
    for name, sol in report.solutions.items():
        d = s[name]
        vs = f"{d['cost_vs_pmp_pct']:+.3f}%" if "cost_vs_pmp_pct" in d else ("ref" if name == "pmp" else "-")
        cost = f"{d['cost_J']:12.1f}" if d["cost_J"] == d["cost_J"] else f"{'-':>12}"
        label = name
        ds = d["final_position_error_m"] if len(sol.t_s) else float("nan")
        dv = d["final_speed_error_mps"] if len(sol.t_s) else float("nan")
        lines.append(f"{label:<10} {cost} {vs:>9} {ds:10.2e} {dv:11.2e} {d['compute_time_s']:8.2f}  {d['status']}")
    if "nlp_drag" in report.solutions:
        lines.append("(nlp_drag: the same problem with air drag ½ρ·Af·cd0·v² on; not comparable with the others)")
    pmp = report.solutions.get("pmp")
    if pmp is not None and pmp.extra.get("phases"):
        lines.append("")
        lines.append(f"Pontryagin phases (λv(0) = {pmp.extra['lambda_v0']:.6g}, λs = {pmp.extra['lambda_s']:.6g}):")
        for i, ph in enumerate(pmp.extra["phases"], 1):
            lines.append(f"  {i}. {ph['name']:<26} {ph['t0_s']:8.4f} - {ph['t1_s']:8.4f} s")
    if report.grid_runs or "dp" in report.solutions:
        lines.append("")
        lines.append("DP grids (speed x position x controls, stage):")
        ref = pmp.cost_J if pmp is not None and pmp.success else None
        for sol in ([report.solutions["dp"]] if "dp" in report.solutions else []) + report.grid_runs:
            g = sol.extra.get("grid")
            if not g:
                lines.append(f"  {sol.method}: {sol.status} {sol.message}")
                continue
            rel = f"{100 * (sol.cost_J - ref) / ref:+.3f}% vs pmp" if ref else ""
            lines.append(f"  {sol.method:<9} {g['speed_points']}x{g['position_points']}x{g['accel_points']}, "
                         f"dt {g['time_step_s']:g} s: {sol.cost_J:.1f} J {rel}, {sol.compute_time_s:.2f} s")
    return "\n".join(lines)


def write_report(report: OfflineReport, out: Path, plots: bool = True, overwrite: bool = False) -> Path:
    """Write an ``offline`` run folder (its own kind: ``compare`` and ``simulate -o`` never take it for a simulate run)."""
    from ..report import atomic_dir, write_json

    with atomic_dir(out, "offline", overwrite) as tmp:
        write_json(tmp / "offline.json", report.summary())
        report.trajectories().to_parquet(tmp / "trajectories.parquet", index=False)
        (tmp / "table.txt").write_text(format_table(report) + "\n")
        if plots:
            from .plots import plot_offline

            plot_offline(report, tmp / "plots")
    return out
