"""``ecocacc simulate``."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

import click

from ..errors import InputError, Problem
from ..outputs import check_output_dir, safe_component
from . import common
from .common import handle_errors, overwrite_option, quiet_option
from .progress import Progress

STRICT_EXIT = 1


def parse_only(only: str | None) -> list[str] | None:
    """``--only a,b`` as names; InputError for an empty list such as ``--only ,``."""
    if only is None:
        return None
    names = [n.strip() for n in only.split(",") if n.strip()]
    if not names:
        raise InputError(None, "--only", only, "one or more controller names separated by commas")
    return names


@click.command()
@click.argument("scenario", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--out", type=click.Path(path_type=Path), default=None,
              help="Run folder (default: runs/<scenario name>/). Must be new or empty, or a previous "
                   "simulate run with --overwrite.")
@click.option("--only", default=None, metavar="NAME[,NAME...]",
              help="Run only these controllers of the scenario (the baseline always runs).")
@click.option("--no-plots", is_flag=True, help="Skip the PNG figures.")
@click.option("-j", "--jobs", type=click.IntRange(min=1), default=None, metavar="N",
              help="Run up to N controllers side by side in worker processes (the Eco-CACC's loop beside the "
                   "optimum's NLP); same results. Default: the cores this process may use. 1: one after the other.")
@click.option("--strict", is_flag=True,
              help="Exit with status 1 when a result is impossible or unsafe (collision, battery could not "
                   "deliver, envelope exceeded); the run folder is still written.")
@overwrite_option
@quiet_option
@handle_errors
def simulate(scenario: Path, out: Path | None, only: str | None, no_plots: bool, jobs: int | None, strict: bool,
             overwrite: bool, quiet: bool):
    """Run every controller of SCENARIO in closed loop behind its target.

    Writes summary.json, timeseries.parquet and plots/ into the run folder,
    which appears only when the run has completed. A result that is
    physically impossible or unsafe prints one warning line per controller
    on stderr (and is flagged in summary.json).

    \b
    Example:
      ecocacc simulate configs/hwfet.yaml -o runs/hwfet
      ecocacc simulate configs/udds.yaml --only eco
    """
    from ..background_plots import BackgroundPlotter, default_helpers
    from ..jobs import available_cores
    from ..report import write_run
    from ..runner import run_scenario, selected_controllers
    from ..scenario import load_scenario

    sc = load_scenario(scenario)
    out = out or Path("runs") / safe_component(sc.name)
    names = selected_controllers(sc, parse_only(only))
    check_output_dir(out, "simulate", overwrite)  # before minutes of simulation, not after
    # the figures' helper process imports matplotlib while the controllers run (ecocacc.background_plots;
    # in the program only: called in-process, the figures are drawn here)
    with contextlib.ExitStack() as stack:
        plotter = None
        if not no_plots and common.IN_PROGRAM:
            plotter = stack.enter_context(BackgroundPlotter(helpers=default_helpers()))
        with Progress(sc.name, {n: sc.trace.steps for n in names}, enabled=not quiet) as bar:
            result = run_scenario(sc, only=names, jobs=jobs or available_cores(), display=bar)
        write_run(result, out, plots=plotter if plotter is not None else not no_plots, overwrite=overwrite)
    base = sc.baseline
    implausible = []
    for name, s in result.summaries.items():
        tag = " (baseline)" if name == base else ""
        click.echo(f"{name}{tag}: {s['distance_m'] / 1000:.3f} km, gap {s['min_gap_m']:.2f}-{s['max_gap_m']:.2f} m, "
                   f"max |dv| {s['max_abs_dv_mps']:.3f} m/s, {s['steps']} steps")
        if s.get("problems"):
            implausible.append(name)
            click.echo(f"warning: {name}: impossible or unsafe result: {'; '.join(s['problems'])}", err=True)
    click.echo(f"wrote {out}")
    if strict and implausible:
        click.echo(f"Error: --strict: {', '.join(implausible)} gave impossible or unsafe results "
                   f"(see the warnings above and 'problems' in {out / 'summary.json'})", err=True)
        sys.exit(STRICT_EXIT)
