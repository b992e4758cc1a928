"""``ecocacc compare``: the savings table over run folders."""

from __future__ import annotations

from pathlib import Path

import click

from ..errors import short
from ..outputs import check_output_file
from ..tables import format_table, to_json
from .common import format_option, handle_errors

COLUMNS = [
    ("scenario", "scenario", 0), ("controller", "controller", 0), ("energy_kWh", "energy kWh", 4),
    ("wh_per_km", "Wh/km", 1), ("savings_corrected_pct", "savings % (equal end state)", 1),
    ("savings_pct", "raw %", 1), ("model_savings_pct", "own model %", 1),
    ("slipstream_pct", "slipstream %", 1), ("smoothing_pct", "smoothing %", 1),
    ("captured_pct", "of optimum %", 1), ("min_gap_m", "min gap m", 2), ("fallback_steps", "fallbacks", 0),
]


@click.command("compare")
@click.argument("run_dirs", nargs=-1, required=True, type=click.Path(path_type=Path))
@format_option("table", "csv", "json")
@click.option("-o", "--out", type=click.Path(path_type=Path), default=None,
              help="Also write the table as Parquet to this file.")
@click.option("--baseline", "baseline", default=None, metavar="NAME",
              help="Savings against this controller of every run (default: each scenario's baseline).")
@handle_errors
def compare(run_dirs: tuple[Path, ...], fmt: str, out: Path | None, baseline: str | None):
    """Savings of every controller against its scenario's baseline (or --baseline NAME).

    One row per scenario and controller: battery energy by the evaluator,
    Wh/km, the savings at equal end state (the energy the controller would
    still need to reach the baseline's final speed and position charged to
    it), the raw savings, the saving by the controller's own power model
    ("own model %"), the split of the raw savings into slipstream and
    smoothing, and (where the scenario ran an offline-optimal controller) the
    share of the optimum's equal-end-state savings reached.

    \b
    Example:
      ecocacc compare runs/*
      ecocacc compare runs/hwfet --baseline tgap
      ecocacc compare runs/hwfet runs/udds --format csv -o savings.parquet
    """
    import pandas as pd
    from ..analysis import savings_rows
    from ..report import atomic_file
    from ..rundir import load_runs

    if out is not None:
        check_output_file(out)  # before reading anything
    notes: list[str] = []
    runs = load_runs(run_dirs, notes)
    for note in notes:
        click.echo(f"note: {note}", err=True)
    names = [r.scenario for r in runs]
    for name in sorted({n for n in names if names.count(n) > 1}, key=str):
        where = ", ".join(str(r.path) for r in runs if r.scenario == name)
        click.echo(f"warning: scenario {short(name, 60)} appears in several runs ({short(where, 300, quote=False)}); "
                   "their rows are not distinguishable", err=True)
    rows = savings_rows(runs, baseline)
    if out is not None:
        with atomic_file(out) as tmp:
            pd.DataFrame(rows).to_parquet(tmp, index=False)
    if fmt == "json":
        click.echo(to_json(rows))
    elif fmt == "csv":
        click.echo(pd.DataFrame(rows).to_csv(index=False), nl=False)
    else:
        click.echo(format_table(rows, COLUMNS))
