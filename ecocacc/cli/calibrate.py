"""``ecocacc calibrate``: fit the evaluator's non-datasheet values on measured tests, write a preset file."""

from __future__ import annotations

from pathlib import Path

import click

from ..params import PRESETS, preset as get_preset
from ..tables import to_json
from .common import format_option, handle_errors


def calibration_report(cal, checks) -> dict:
    return {
        "files": cal.files, "phases": list(cal.phases), "ambient_C": cal.ambient_C, "method": cal.method,
        "parameters": {k: {"value": v, **({"ci95": list(cal.ci95[k])} if k in cal.ci95 else {})}
                       for k, v in cal.values.items()},
        "fixed": cal.fixed,
        "not_informed": cal.unidentified,
        "rms_W": cal.rms_W,
        "battery_resistance": cal.resistance,
        "phase_error_pct": {f: {str(r["phase"]): r["error_pct"] for r in res.rows} | {"total": res.total["error_pct"]}
                            for f, res in checks.items()},
    }


@click.command("calibrate")
@click.argument("files", nargs=-1, required=True, type=click.Path(dir_okay=False, path_type=Path))
@click.option("--vehicle", type=click.Choice(sorted(PRESETS)), default="bmw-i3", show_default=True,
              help="Vehicle preset of the tested car (its datasheet values are not fitted).")
@click.option("-o", "--out", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="Evaluator preset YAML to write (name it with --preset or a scenario's evaluator: {preset: FILE}).")
@click.option("--phases", default="1,2,3,4,5,6,7", show_default=True,
              help="Drive phases to fit on, comma-separated (the others are left for validation).")
@format_option("table", "json")
@handle_errors
def calibrate(files: tuple[Path, ...], vehicle: str, out: Path, phases: str, fmt: str):
    """Fit the evaluator on the drive phases (1-7) of one or more Argonne D3 tests and write a preset.

    Fitted jointly on all FILES: motor loss-group factors, the parasitic
    drag's temperature law, the cabin climate model (UA, heat capacity,
    heater and A/C capacity, COP), the battery's Arrhenius activation energy;
    the auxiliary load is the standstill power of the tests needing no
    climate. Prints each value with its 95 % interval, the residuals and each
    phase's error with the fitted preset (on the fitted data: a fit check,
    not a validation; validate with `ecocacc validate-measured` on a test the
    preset was not fitted on).

    \b
    Example:
      ecocacc calibrate ../shared/data/argonne-bmw-i3/615050{19,24,39}.txt --vehicle bmw-i3 -o i3.yaml
      ecocacc validate-measured other_test.txt --vehicle bmw-i3 --preset i3.yaml
    """
    from ..qss.measured import DRIVE_PHASES, calibrate as fit, read_argonne, validate
    from ..qss.params import qss_params_for
    from ..qss.presets import write_preset_file

    if out.exists() and out.is_dir():
        from ..errors import InputError, Problem
        raise InputError(str(out), None, Problem("a directory"), "the path of a YAML file to write")
    try:
        chosen = tuple(sorted({int(x) for x in phases.split(",") if x.strip()}))
    except ValueError:
        chosen = ()
    if not chosen or any(p not in DRIVE_PHASES for p in chosen):
        from ..errors import InputError
        raise InputError(None, "--phases", phases, f"comma-separated drive phases among {', '.join(map(str, DRIVE_PHASES))}")
    tests = [read_argonne(f) for f in files]
    pr = get_preset(vehicle)
    cal = fit(tests, pr, qss_params_for(pr), chosen)
    checks = {Path(t.source).name: validate(t, pr, cal.qss) for t in tests}
    rep = calibration_report(cal, checks)
    command = (f"ecocacc calibrate {' '.join(Path(f).name for f in files)} --vehicle {vehicle}"
               + ("" if chosen == DRIVE_PHASES else f" --phases {','.join(map(str, chosen))}"))
    write_preset_file(out, vehicle, command, cal.overrides(), rep)
    if fmt == "json":
        click.echo(to_json(rep))
    else:
        click.echo(f"fitted on phases {', '.join(map(str, cal.phases))} of {', '.join(cal.files)} "
                   f"(ambient {', '.join(f'{a:.1f} °C' for a in cal.ambient_C.values())})")
        click.echo(f"method: {cal.method}")
        click.echo("parameters (value, 95 % interval; intervals assume independent 10-s residuals, so are optimistic):")
        for k, v in cal.values.items():
            ci = cal.ci95.get(k)
            note = ("   (measured at standstill)" if k == "auxiliary.power_W" else
                    "   (not informed by these tests: left at its start value)" if k in cal.unidentified else "")
            click.echo(f"  {k:<48} {v:12.5g}" + (f"   [{ci[0]:.4g}, {ci[1]:.4g}]" if ci else note))
        click.echo("fixed (not fitted): " + ", ".join(f"{k} = {v:g}" for k, v in cal.fixed.items()))
        for p in cal.resistance.get("points", []):
            click.echo(f"  battery 1-s resistance {p['file']}: {p['resistance_mohm']:.1f} mΩ at {p['ambient_C']:.1f} °C")
        click.echo("RMS of the 10-s residuals: " + ", ".join(f"{f} {r:.0f} W" for f, r in cal.rms_W.items()))
        click.echo("phase errors with the fitted preset (%; fit check on the fitted phases"
                   + ("" if chosen == DRIVE_PHASES else f" {','.join(map(str, chosen))}, validation on the others") + "):")
        for f, res in checks.items():
            click.echo(f"  {f}: " + "  ".join(f"{r['phase']}: {r['error_pct']:+.2f}" for r in res.rows)
                       + f"  total: {res.total['error_pct']:+.2f}")
    click.echo(f"wrote {out}", err=True)
