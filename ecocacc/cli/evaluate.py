"""``ecocacc evaluate``: the backward evaluator on any speed trace."""

from __future__ import annotations

from pathlib import Path

import click

from ..params import PRESETS, preset as get_preset
from ..tables import to_json
from .common import format_option, handle_errors


def energy_report(r) -> dict:
    from ..qss import ENERGY_TERMS, J_PER_KWH

    t = r.totals
    return {
        "energy_kWh": t["battery_chem_J"] / J_PER_KWH,
        "terminal_energy_kWh": t["battery_terminal_J"] / J_PER_KWH,
        "regen_kWh": t["regen_J"] / J_PER_KWH,
        "wh_per_km": t["wh_per_km"],
        "distance_m": t["distance_m"],
        "duration_s": t["duration_s"],
        "soc_initial": t["soc_initial"],
        "soc_final": t["soc_final"],
        "breakdown_kWh": {k[:-2]: t[k] / J_PER_KWH for k in ENERGY_TERMS},
        "climate_kWh": float(r.steps["climate_power_W"].sum()) * r.ts_s / J_PER_KWH,
        "balance_relative": t["balance_relative"],
        **r.counts,
        "messages": r.messages,
    }


def energy_table(rep: dict, title: str) -> str:
    lines = [title,
             f"  battery energy (electrochemical) {rep['energy_kWh']:10.4f} kWh   {rep['wh_per_km'] or float('nan'):8.1f} Wh/km",
             f"  battery energy (terminal)        {rep['terminal_energy_kWh']:10.4f} kWh",
             f"  regenerated (motor → battery)    {rep['regen_kWh']:10.4f} kWh",
             f"  distance {rep['distance_m'] / 1000:.3f} km, duration {rep['duration_s']:.1f} s, "
             f"SOC {100 * rep['soc_initial']:.2f} % → {100 * rep['soc_final']:.2f} %",
             "  where the energy went:"]
    total = rep["energy_kWh"]
    for k, val in rep["breakdown_kWh"].items():
        share = f"{100 * val / total:6.1f} %" if total else ""
        lines.append(f"    {k.replace('_', ' '):<20} {val:10.4f} kWh {share}")
    lines.append(f"  balance residual (relative)      {rep['balance_relative']:.2e}")
    for m in rep["messages"]:
        lines.append(f"  warning: {m}")
    return "\n".join(lines)


@click.command("evaluate")
@click.argument("trace", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--vehicle", type=click.Choice(sorted(PRESETS)), default="thesis", show_default=True,
              help="Vehicle preset (body, motor envelope and evaluator parameters).")
@click.option("--ts-s", type=float, default=0.1, show_default=True, help="Evaluation step; the trace is resampled onto it.")
@click.option("--initial-soc", type=click.FloatRange(0, 1), default=None, help="Initial SOC (default: the preset's).")
@click.option("--nominal-drag", is_flag=True, help="Ignore the gap: cd = cd0 (no slipstream).")
@click.option("--ambient-C", "ambient_C", type=click.FloatRange(-40, 50), default=None,
              help="Ambient temperature (climate load, battery resistance, drag); default 23 °C.")
@click.option("--cold-start", is_flag=True, help="The car starts soaked at ambient (cabin and driveline warm-up).")
@click.option("--preset", "preset_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Evaluator preset YAML (from `ecocacc calibrate`).")
@format_option("table", "json")
@click.option("-o", "--out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write the per-step results (.parquet or .csv).")
@handle_errors
def evaluate(trace: Path, vehicle: str, ts_s: float, initial_soc, nominal_drag: bool, ambient_C, cold_start: bool,
             preset_file: Path | None, fmt: str, out: Path | None):
    """Battery energy and its breakdown for a speed TRACE (CSV/Parquet: t_s, speed_mps[, gap_m]).

    Without a gap_m column there is no slipstream (cd = cd0).

    \b
    Example:
      ecocacc evaluate traces/udds.csv --vehicle bmw-i3
      ecocacc evaluate runs/x/trace.parquet --format json -o energy.parquet
      ecocacc evaluate traces/udds.csv --vehicle bmw-i3 --ambient-C -7 --cold-start
    """
    from ..plausibility import check_speeds
    from ..qss import ENERGY_TERMS, J_PER_KWH, evaluate as qss_evaluate, qss_params_for
    from ..qss.io import check_output_path, load_speed_trace, write_table_atomic

    if out is not None:
        check_output_path(out)
    tr = load_speed_trace(trace, ts_s)
    pr = get_preset(vehicle)
    check_speeds(pr.vehicle, float(tr.speed_mps.max()), None, str(trace), trace_key="speed_mps")
    q = qss_params_for(pr)
    if preset_file is not None:
        from ..qss.presets import apply_preset_file

        q = apply_preset_file(q, preset_file, vehicle)
    if ambient_C is not None:
        q = q.with_overrides({"ambient_C": ambient_C})
    if cold_start:
        q = q.with_overrides({"climate": {"cold_start": True}})
    r = qss_evaluate(tr.speed_mps, tr.gap_m, tr.ts_s, pr, q, nominal_drag=nominal_drag,
                     initial_soc=initial_soc, t0_s=float(tr.t_s[0]))
    if out is not None:
        write_table_atomic(r.to_pandas(), out)
    rep = {"trace": str(trace), "vehicle": vehicle, "ambient_C": q.ambient_C, **energy_report(r)}
    if fmt == "json":
        click.echo(to_json(rep))
    else:
        click.echo(energy_table(rep, f"{trace} ({vehicle}, Ts = {tr.ts_s:g} s, "
                                     f"{'no slipstream' if tr.gap_m is None or nominal_drag else 'slipstream at gap_m'})"))
    if out is not None:
        click.echo(f"wrote {out}", err=True)
