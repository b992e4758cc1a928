"""``ecocacc validate-measured``: predicted vs measured battery energy on dynamometer data (no fitting)."""

from __future__ import annotations

from pathlib import Path

import click

from ..params import PRESETS, preset as get_preset
from ..tables import format_table, to_json
from .common import format_option, handle_errors


@click.command("validate-measured")
@click.argument("file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--vehicle", type=click.Choice(sorted(PRESETS)), default="bmw-i3", show_default=True,
              help="Vehicle preset of the tested car.")
@click.option("--preset", "preset_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Evaluator preset YAML (from `ecocacc calibrate`); default: the vehicle's shipped values.")
@click.option("--ambient-C", "ambient_C", type=float, default=None,
              help="Ambient temperature; default: the mean of the file's Test_Cell_Temp[C] column.")
@format_option("table", "json")
@handle_errors
def validate_measured(file: Path, vehicle: str, preset_file: Path | None, ambient_C, fmt: str):
    """Run the evaluator on the measured speed of each drive phase of FILE and compare battery energy.

    FILE is an Argonne D3 dynamometer test (tab-separated, header names with
    units). This only predicts, with the vehicle's evaluator values or
    --preset FILE; nothing is fitted on FILE (fit with `ecocacc calibrate`).

    \b
    Example:
      ecocacc validate-measured ../shared/data/argonne-bmw-i3/61505019.txt --vehicle bmw-i3
      ecocacc validate-measured test.txt --vehicle bmw-i3 --preset i3.yaml --format json
    """
    from ..qss.measured import read_argonne, validate
    from ..qss.params import qss_params_for
    from ..qss.presets import apply_preset_file

    pr = get_preset(vehicle)
    q = qss_params_for(pr)
    if preset_file is not None:
        q = apply_preset_file(q, preset_file, vehicle)
    test = read_argonne(file)
    res = validate(test, pr, q, ambient_C)
    if fmt == "json":
        click.echo(to_json(res.to_dict()))
        return
    rows = [*res.rows,
            {"phase": "total", "cycle": "phases " + ",".join(map(str, res.total["phases"])),
             **{k: res.total[k] for k in ("predicted_kWh", "measured_kWh", "error_pct")},
             "predicted_climate_kWh": sum(r["predicted_climate_kWh"] for r in res.rows),
             "distance_km": sum(r["distance_km"] for r in res.rows), "duration_s": sum(r["duration_s"] for r in res.rows)}]
    cols = [("phase", "phase", 0), ("cycle", "cycle", 0), ("duration_s", "time [s]", 0),
            ("distance_km", "dist [km]", 2), ("predicted_climate_kWh", "climate [kWh]", 4),
            ("predicted_kWh", "predicted [kWh]", 4), ("measured_kWh", "measured [kWh]", 4), ("error_pct", "error [%]", 2)]
    click.echo(f"{file}: battery energy at the terminals, evaluator ({vehicle}, {preset_file or 'shipped preset'}) at "
               f"{res.ambient_C:.1f} °C vs measured ∫V·I dt")
    click.echo(format_table(rows, cols))
    rl = res.road_load_fit
    click.echo(f"tractive-effort fit (diagnostic, roller set load): A = {rl['A_N']:.1f} N, B = {rl['B_N_per_mps']:.3f} N/(m/s), "
               f"C = {rl['C_N_per_mps2']:.4f} N/(m/s)², inertia {rl['inertia_kg']:.0f} kg")
