"""``ecocacc fit-powertrain``: eqs. 4.19 and 4.18 fitted to the evaluator's map (thesis §4.2)."""

from __future__ import annotations

from pathlib import Path

import click

from ..errors import InputError, Problem
from ..params import PRESETS, preset as get_preset
from ..tables import to_json
from .common import format_option, handle_errors

UNITS = {"b1": "-", "b2": "W/(N·m)²", "b1p": "W/(N·m)", "b0": "W·s/rad", "b0p": "W"}
THESIS = {"4.19": "b1 = 1.005 (0.981, 1.03), b2 = 0.18 (0.165, 0.21)",
          "4.18": "b1 = 0.972 (0.945, 0.9978), b2 = 0.18 (0.132, 0.164), b1' = 10.41 (4.75, 16.06), "
                  "b0 = 13.8 (10.85, 16.75), b0' = −41.79 (−1124, 1040)"}


def _table(fit) -> str:
    lines = [f"eq. {fit.equation}",
             f"  {'coef':<5} {'value':>12}   {'95 % confidence interval':<28} unit"]
    for n, v, (lo, hi) in zip(fit.names, fit.values, fit.ci95):
        ci = f"({lo:.5g}, {hi:.5g})"
        lines.append(f"  {n.replace('p', chr(39)):<5} {v:12.5g}   {ci:<28} {UNITS[n]}")
    lines.append(f"  {fit.n_points} map points, RMSE {fit.rmse_W:.0f} W, R² {fit.r2:.5f}")
    return "\n".join(lines)


@click.command("fit-powertrain", short_help="Fit the controller power model (eqs. 4.19, 4.18) to the evaluator's map.")
@click.option("--vehicle", type=click.Choice(sorted(PRESETS)), default="thesis", show_default=True,
              help="Vehicle preset: the map is scaled to its motor and its transmission efficiency folded in.")
@click.option("--map", "map_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Reference motor map (CSV like ecocacc/data/maps/pmsm_12kW.csv); default: the preset's.")
@format_option("table", "json")
@handle_errors
def fit_powertrain(vehicle: str, map_file: Path | None, fmt: str):
    """Fit the controller power model (eqs. 4.19 and 4.18) to the evaluator's motor map.

    The transmission efficiency is folded into the map as in thesis §4.2
    (first quadrant divided by η, second multiplied by η); the fits give
    95 % confidence intervals.

    \b
    Example:
      ecocacc fit-powertrain --vehicle thesis
      ecocacc fit-powertrain --vehicle bmw-i3 --format json
    """
    from ..qss.fit import fit_power_models
    from ..qss.params import qss_params_for

    pr = get_preset(vehicle)
    q = qss_params_for(pr)
    if map_file is not None:
        if not map_file.exists():
            raise InputError(str(map_file), "--map", Problem("missing file"), "an existing motor map CSV (see ecocacc/data/maps/)")
        q = q.with_overrides({"motor": {"map_file": str(map_file.resolve())}}, "--map")
    f419, f418, pts = fit_power_models(pr, q)
    if fmt == "json":
        click.echo(to_json({"vehicle": vehicle, "map": pts.map_file, "transmission_efficiency": pts.eta_transmission,
                            "eq_4_19": f419.as_dict(), "eq_4_18": f418.as_dict()}))
        return
    p = pr.vehicle
    click.echo(f"Powertrain fit: {vehicle} — map {Path(pts.map_file).name} scaled to {p.motor_power_max_W / 1e3:g} kW / "
               f"{p.motor_torque_max_Nm:g} Nm, transmission η = {pts.eta_transmission:.4g} folded in; "
               f"T in N·m at the motor, ω in rad/s, Pm in W")
    click.echo(_table(f419))
    click.echo(_table(f418))
    click.echo(f"thesis (its own 60 kW map): eq. 4.19 {THESIS['4.19']}")
    click.echo(f"                            eq. 4.18 {THESIS['4.18']}")
