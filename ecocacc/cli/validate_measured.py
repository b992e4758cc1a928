"""``ecocacc validate-measured``: predicted vs measured battery energy on dynamometer data."""

from __future__ import annotations

from pathlib import Path

import click

from ..params import PRESETS, preset as get_preset
from ..qss.measured import read_argonne, validate
from ..tables import format_table, to_json
from .common import format_option, handle_errors


@click.command("validate-measured")
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--vehicle", type=click.Choice(sorted(PRESETS)), default="bmw-i3", show_default=True,
              help="Vehicle preset of the tested car.")
@click.option("--no-calibration", is_flag=True,
              help="Use the preset's evaluator values as they are (no fit on the calibration phases).")
@format_option("table", "json")
@handle_errors
def validate_measured(file: Path, vehicle: str, no_calibration: bool, fmt: str):
    """Run the evaluator on the measured speed of each drive phase of FILE and compare battery energy.

    FILE is an Argonne D3 dynamometer test (tab-separated, header names with
    units). Motor loss factors, auxiliary load, cold-start drag and the
    regenerative torque cap are calibrated on phases 1, 3 and 6; phases 2, 4,
    5 and 7 are validation.

    \b
    Example:
      ecocacc validate-measured ../shared/data/argonne-bmw-i3/61505019.txt --vehicle bmw-i3
    """
    test = read_argonne(file)
    res = validate(test, get_preset(vehicle), calibrate_first=not no_calibration)
    if fmt == "json":
        click.echo(to_json(res.to_dict()))
        return
    rows = [*res.rows,
            {"phase": "total", "cycle": "phases " + ",".join(map(str, res.total["phases"])), "role": "",
             **{k: res.total[k] for k in ("predicted_kWh", "measured_kWh", "error_pct")},
             "distance_km": sum(r["distance_km"] for r in res.rows), "duration_s": sum(r["duration_s"] for r in res.rows)}]
    if res.validation_total and res.calibration is not None:
        rows.append({"phase": "valid.", "cycle": "phases " + ",".join(map(str, res.validation_total["phases"])),
                     "role": "validation", **{k: res.validation_total[k] for k in ("predicted_kWh", "measured_kWh", "error_pct")}})
    cols = [("phase", "phase", 0), ("cycle", "cycle", 0), ("role", "role", 0), ("duration_s", "time [s]", 0),
            ("distance_km", "dist [km]", 2), ("predicted_kWh", "predicted [kWh]", 4),
            ("measured_kWh", "measured [kWh]", 4), ("error_pct", "error [%]", 2)]
    click.echo(f"{file}: battery energy at the terminals, evaluator ({vehicle}) vs measured ∫V·I dt")
    click.echo(format_table(rows, cols))
    if res.calibration is not None:
        c = res.calibration
        click.echo(f"calibrated on phases {', '.join(map(str, c.phases))} ({c.description}; RMS {c.rms_W:.0f} W):")
        for k, v in c.values.items():
            click.echo(f"  {k} = {v:.4g}")
    rl = res.road_load_fit
    click.echo(f"tractive-effort fit (diagnostic, roller set load): A = {rl['A_N']:.1f} N, B = {rl['B_N_per_mps']:.3f} N/(m/s), "
               f"C = {rl['C_N_per_mps2']:.4f} N/(m/s)², inertia {rl['inertia_kg']:.0f} kg")
