"""``ecocacc simulate``."""

from __future__ import annotations

from contextlib import nullcontext
from pathlib import Path

import click

from ..report import write_run
from ..runner import run_scenario, selected_controllers
from ..scenario import load_scenario
from .common import handle_errors, progress_wanted, quiet_option


@click.command()
@click.argument("scenario", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Run folder (default: runs/<scenario name>/).")
@click.option("--only", default=None, metavar="NAME[,NAME...]",
              help="Run only these controllers of the scenario (the baseline always runs).")
@click.option("--no-plots", is_flag=True, help="Skip the PNG figures.")
@quiet_option
@handle_errors
def simulate(scenario: Path, out: Path | None, only: str | None, no_plots: bool, quiet: bool):
    """Run every controller of SCENARIO in closed loop behind its target.

    Writes summary.json, timeseries.parquet and plots/ into the run folder,
    which appears only when the run has completed.

    \b
    Example:
      ecocacc simulate configs/hwfet.yaml -o runs/hwfet
      ecocacc simulate configs/udds.yaml --only eco
    """
    sc = load_scenario(scenario)
    out = out or Path("runs") / sc.name
    names = selected_controllers(sc, [n.strip() for n in only.split(",") if n.strip()] if only else None)
    total = sc.trace.steps * len(names)
    bar = (click.progressbar(length=total, label=f"{sc.name}", file=click.get_text_stream("stderr"))
           if progress_wanted(quiet) and total > 2000 else nullcontext())
    with bar as b:
        result = run_scenario(sc, progress=b.update if b is not None else None, only=names)
    write_run(result, out, plots=not no_plots)
    base = sc.baseline
    for name, s in result.summaries.items():
        tag = " (baseline)" if name == base else ""
        click.echo(f"{name}{tag}: {s['distance_m'] / 1000:.3f} km, gap {s['min_gap_m']:.2f}-{s['max_gap_m']:.2f} m, "
                   f"max |dv| {s['max_abs_dv_mps']:.3f} m/s, {s['steps']} steps")
    click.echo(f"wrote {out}")
