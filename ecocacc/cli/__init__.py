"""Command-line interface: a thin click layer over the library.

Library errors of bad input (:class:`ecocacc.errors.InputError`) become a
one-line ``Error: ...`` message and exit status 2, never a traceback.

Subcommand modules are imported only when their command runs (``LAZY``), so
``ecocacc --version`` and ``ecocacc --help`` do not load pandas, scipy,
matplotlib or CasADi. ``--help`` lists the commands with the one-line help
recorded in ``LAZY`` (a test checks it against each command's own help).

A bad command line (unknown option or command, missing argument, a value of
the wrong kind) is one line too, ``Error: ecocacc simulate: No such option
'--bogus'. (see 'ecocacc simulate --help')``, exit status 2, instead of
click's usage block.
"""

from __future__ import annotations

import importlib
import os

# THREADS_NOTE: one BLAS thread per process unless the user sets it. The libraries are loaded after this (lazy
# subcommands), so it takes effect. IPOPT's linear algebra (MUMPS through OpenBLAS) ran a second, spinning
# thread in `simulate configs/highway1.yaml`: the optimum's NLP 3.16 s wall for 6.02 s CPU, and with one thread
# 2.86-3.03 s wall for the same CPU (benchmarks/bench_simulate.py --cache user, OMP_NUM_THREADS=1 or
# OPENBLAS_NUM_THREADS=1, load 0.9; whole process 13.1 s wall / 17.0 s CPU against 11.1-12.3 / 11.6-13.2).
# The problems are too small to gain from threads, and a sweep already runs one process per core.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import click  # noqa: E402

from .common import main_group  # noqa: E402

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


class OneLineUsageError(click.UsageError):
    """A click usage error shown as one ``Error:`` line naming the command (exit status 2)."""

    def show(self, file=None):
        where = self.ctx.command_path if self.ctx is not None else "ecocacc"
        message = " ".join(self.format_message().split())
        click.echo(f"Error: {where}: {message} (see '{where} --help')", err=True)


def _one_line(exc: click.UsageError, where: click.Context | None = None) -> OneLineUsageError:
    one = OneLineUsageError(exc.format_message(), exc.ctx if exc.ctx is not None else where)
    one.exit_code = exc.exit_code
    return one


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

    def make_context(self, info_name, args, parent=None, **extra):
        try:
            return super().make_context(info_name, args, parent=parent, **extra)
        except OneLineUsageError:
            raise
        except click.UsageError as exc:
            raise _one_line(exc) from None

    def invoke(self, ctx):
        # the subcommand's own command line is parsed in here (its make_context)
        words = [*getattr(ctx, "_protected_args", ()), *ctx.args]
        try:
            return super().invoke(ctx)
        except OneLineUsageError:
            raise
        except click.UsageError as exc:
            where = None
            if exc.ctx is None and words and words[0] in self.list_commands(ctx):
                # an error raised before the subcommand's context exists: name the subcommand anyway
                where = click.Context(self.get_command(ctx, words[0]), info_name=words[0], parent=ctx)
            raise _one_line(exc, where) from None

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


def run() -> None:
    """The ``ecocacc`` program (console script and ``python -m ecocacc``): :data:`main` as the program
    (:func:`program_setup`), then :func:`fast_exit`."""
    program_setup()
    try:
        main()
        code = 0
    except SystemExit as exc:
        code = exc.code
    fast_exit(code)


def program_setup() -> None:
    """What the program does before its command: ``common.IN_PROGRAM`` (helper processes allowed), and
    the collector run less often: a run allocates many short-lived objects (measured on highway1:
    0.49 s in the collector with the default thresholds, 0.20 s with these)."""
    import gc

    from . import common

    common.IN_PROGRAM = True
    gc.set_threshold(20_000, 50, 1000)


def fast_exit(code=0) -> None:
    """Exit with ``code`` (as ``sys.exit`` would) without the interpreter's teardown.

    Once a command has finished (its files written and closed), the interpreter would still free
    every module and object one by one: 0.3-1 s after a run that loaded pandas, CasADi and
    matplotlib (measured: highway1 1.06 s at load 5.7, 0.04 s this way). Here the exit handlers run
    (``atexit``: temporary folders, SUMO's connection), stdout and stderr are flushed, and the
    process ends (``os._exit``). While another thread is alive, the ordinary exit (which waits for it).
    """
    import atexit
    import os
    import sys
    import threading

    if threading.active_count() > 1:
        sys.exit(code)
    if code is None:
        status = 0
    elif isinstance(code, int):
        status = code
    else:  # sys.exit("message"): printed, status 1
        print(code, file=sys.stderr)
        status = 1
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (ecocacc compare | head) or stream
            pass
    os._exit(status)


__all__ = ["main", "run", "program_setup", "fast_exit"]
