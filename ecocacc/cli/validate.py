"""``ecocacc validate``: controller torque against the evaluator's (thesis fig. 15)."""

from __future__ import annotations

from pathlib import Path

import click

from ..tables import format_table, to_json
from .common import format_option, handle_errors

COLUMNS = [
    ("controller", "controller", 0), ("steps", "steps", 0), ("rmse_Nm", "RMSE Nm", 2), ("bias_Nm", "bias Nm", 2),
    ("max_abs_error_Nm", "max |err| Nm", 1), ("r2", "R²", 4),
    ("model_mean_Nm", "model", 2), ("inertia_mean_Nm", "inertia", 2), ("transmission_mean_Nm", "transmission", 2),
]


@click.command("validate")
@click.argument("run_dir", type=click.Path(path_type=Path))
@format_option("table", "json")
@click.option("--no-plot", is_flag=True, help="Do not write plots/torque_validation.png into RUN_DIR.")
@handle_errors
def validate(run_dir: Path, fmt: str, no_plot: bool):
    """Torque the controller applied vs the motor torque the evaluator needs.

    For each controller of the run: RMSE, mean bias (evaluator minus
    controller), largest error and R², and the mean difference each part of
    the evaluator's extra physics adds (model: discretisation and the
    regeneration/brake split; inertia: wheels and rotor; transmission: its
    switching efficiency and idle loss). Writes plots/torque_validation.png.

    \b
    Example:
      ecocacc validate runs/highway1
      ecocacc validate runs/highway1 --format json
    """
    from ..analysis import torque_validation
    from ..rundir import load_run

    run = load_run(run_dir)
    res = torque_validation(run)
    if not no_plot:
        from ..plots import plot_torque_validation

        plot_torque_validation(run.scenario, res, run.path / "plots" / "torque_validation.png")
    public = {name: {k: v for k, v in r.items() if k not in ("t_s", "controller_torque_Nm", "evaluator_torque_Nm")}
              for name, r in res.items()}
    if fmt == "json":
        click.echo(to_json({"scenario": run.scenario, "controllers": public}))
        return
    rows = []
    for name, r in public.items():
        rows.append({"controller": name, **{k: r[k] for k in ("steps", "rmse_Nm", "bias_Nm", "max_abs_error_Nm", "r2")},
                     **{f"{k}_mean_Nm": v["mean_Nm"] for k, v in r["contributions"].items()}})
    click.echo(f"{run.scenario}: evaluator torque − controller torque (mean contribution of each part, Nm)")
    click.echo(format_table(rows, COLUMNS))
