"""Command-line interface: a thin click layer over the library.

Library errors of bad input (:class:`ecocacc.errors.InputError`) become a
one-line ``Error: ...`` message and exit status 2, never a traceback.

Subcommand modules are imported only when their command runs (``LAZY``), so
``ecocacc --version`` and ``ecocacc --help`` do not load pandas, scipy,
matplotlib or CasADi. ``--help`` lists the commands with the one-line help
recorded in ``LAZY`` (a test checks it against each command's own help).
"""

from __future__ import annotations

import importlib

import click

from .common import main_group

# command name -> (module in ecocacc.cli, attribute, one-line help)
LAZY: dict[str, tuple[str, str, str]] = {
    "simulate": ("simulate", "simulate", "Run every controller of SCENARIO in closed loop behind its target."),
    "compare": ("compare", "compare", "Savings of every controller against its scenario's baseline (or --baseline NAME)."),
    "validate": ("validate", "validate", "Torque the controller applied vs the motor torque the evaluator needs."),
    "evaluate": ("evaluate", "evaluate", "Battery energy and its breakdown for a speed TRACE (CSV/Parquet: t_s, speed_mps[, gap_m])."),
    "fit-powertrain": ("fit_powertrain", "fit_powertrain",
                       "Fit the controller power model (eqs. 4.19, 4.18) to the evaluator's map."),
    "validate-measured": ("validate_measured", "validate_measured",
                          "Run the evaluator on the measured speed of each drive phase of FILE and compare battery "
                          "energy."),
    "offline": ("offline", "offline", "Solve the offline optimal-control benchmark of CONFIG three ways."),
    "calibrate": ("calibrate", "calibrate", "Fit the evaluator on the drive phases (1-7) of one or more Argonne D3 tests and write a preset."),
    "sweep": ("sweep", "sweep", "Run every point of the parameter study STUDY.yaml, in parallel on Dask."),
    "report": ("report", "report", "Write one HTML page (tables, figures embedded) for a run folder or a study folder."),
}


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def __init__(self, *args, lazy: dict[str, tuple[str, str, str]], **kwargs):
        super().__init__(*args, **kwargs)
        self.lazy = dict(lazy)

    def list_commands(self, ctx):
        return sorted(set(super().list_commands(ctx)) | set(self.lazy))

    def get_command(self, ctx, name):
        if name not in self.commands and name in self.lazy:
            module, attr, _ = self.lazy[name]
            self.add_command(getattr(importlib.import_module(f"{__name__}.{module}"), attr), name)
        return super().get_command(ctx, name)

    def format_commands(self, ctx, formatter):
        rows = []
        for name in self.list_commands(ctx):
            if name in self.commands:
                cmd = self.commands[name]
                if cmd.hidden:
                    continue
                rows.append((name, cmd.get_short_help_str(formatter.width - 6 - len(name))))
            else:
                rows.append((name, self.lazy[name][2]))
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


main: click.Group = LazyGroup(name=main_group.name, callback=main_group.callback, params=main_group.params,
                              help=main_group.help, context_settings=main_group.context_settings, lazy=LAZY)

__all__ = ["main"]
