"""``ecocacc offline``: the chapter 5 benchmark by Pontryagin, DP and NLP."""

from __future__ import annotations

from pathlib import Path

import click

from .common import format_option, handle_errors, overwrite_option, quiet_option


@click.command()
@click.argument("config", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--out", type=click.Path(path_type=Path), default=None,
              help="Output folder (default: runs/<config name>/): offline.json, trajectories.parquet, "
                   "table.txt, plots/. Must be new or empty, or a previous offline run with --overwrite.")
@click.option("--no-plots", is_flag=True, help="Skip the PNG figures.")
@format_option("table", "json")
@overwrite_option
@quiet_option
@handle_errors
def offline(config: Path, out: Path | None, no_plots: bool, fmt: str, overwrite: bool, quiet: bool):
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

    from ..outputs import check_output_dir, safe_component

    cfg = load_config(config)
    out = out or Path("runs") / safe_component(cfg.spec.name)
    check_output_dir(out, "offline", overwrite)  # before the solves, not after
    from .progress import Progress

    with Progress(cfg.spec.name, {}, enabled=not quiet, min_steps=0) as bar:
        report = run_offline(cfg, progress=bar)
    write_report(report, out, plots=not no_plots, overwrite=overwrite)
    if fmt == "json":
        click.echo(to_json(report.summary()))
    else:
        click.echo(format_table(report))
        click.echo(f"wrote {out}")
