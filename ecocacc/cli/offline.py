"""``ecocacc offline``: the chapter 5 benchmark by Pontryagin, DP and NLP."""

from __future__ import annotations

from pathlib import Path

import click

from .common import format_option, handle_errors


@click.command()
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--out", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Output folder (default: runs/<config name>/): offline.json, trajectories.parquet, "
                   "table.txt, plots/.")
@click.option("--no-plots", is_flag=True, help="Skip the PNG figures.")
@format_option("table", "json")
@handle_errors
def offline(config: Path, out: Path | None, no_plots: bool, fmt: str):
    """Solve the offline optimal-control benchmark of CONFIG three ways.

    Pontryagin's analytical six-phase law, dynamic programming on a
    (speed, position) grid and an NLP (CasADi + IPOPT), plus the NLP with air
    drag on. Prints cost, terminal errors and compute time per method, and
    the Pontryagin phase switching times. The output folder appears only
    when everything was written.

    \b
    Example:
      ecocacc offline configs/offline_200m_24s.yaml -o runs/offline
      ecocacc offline configs/offline_tight.yaml --format json
    """
    from ..offline.problem import load_config
    from ..offline.run import format_table, run_offline, write_report
    from ..tables import to_json

    cfg = load_config(config)
    report = run_offline(cfg)
    out = out or Path("runs") / cfg.spec.name
    write_report(report, out, plots=not no_plots)
    if fmt == "json":
        click.echo(to_json(report.summary()))
    else:
        click.echo(format_table(report))
        click.echo(f"wrote {out}")
