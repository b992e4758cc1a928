"""``ecocacc report``: one self-contained HTML page for a run or a study folder."""

from __future__ import annotations

from pathlib import Path

import click

from .common import handle_errors


@click.command()
@click.argument("folder", type=click.Path(path_type=Path))
@click.option("-o", "--out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="HTML file to write (default: FOLDER/report.html).")
@handle_errors
def report(folder: Path, out: Path | None):
    """Write one HTML page (tables, figures embedded) for a run folder or a study folder.

    \b
    Example:
      ecocacc report runs/highway1
      ecocacc report studies/forecast_robustness -o robustness.html
    """
    from ..html_report import make_report
    from ..report import atomic_file

    page = make_report(folder)
    out = out or folder / "report.html"
    with atomic_file(out) as tmp:
        tmp.write_text(page)
        tmp.chmod(0o644)
    click.echo(f"wrote {out}")
