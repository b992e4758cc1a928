"""Shared CLI pieces: the group, error handling, option decorators."""

from __future__ import annotations

import functools
import sys

import click

from ..errors import InputError
from ..interrupt import handling_signals
from ..jobs import WorkerError


IN_PROGRAM = False
"""True in the ``ecocacc`` program (:func:`ecocacc.cli.run`), False when :data:`ecocacc.cli.main` is called
in-process (tests, notebooks): only the program starts helper processes (the background plotter)."""


class UserError(click.ClickException):
    """Printed as one line ``Error: ...``, exit status 2."""

    exit_code = 2

    def show(self, file=None):
        click.echo(f"Error: {self.format_message()}", err=True)


INTERRUPTED_EXIT = 130
WORKER_EXIT = 1


def handle_errors(fn):
    """Turn library input errors into UserError (exit 2, one line); SIGINT/SIGTERM into exit 130.

    While the command runs, SIGINT and SIGTERM raise KeyboardInterrupt even
    inside a CasADi solve (:mod:`ecocacc.interrupt`); the temporary run folder
    is removed on the way out, so nothing is written.
    """

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            with handling_signals():
                return fn(*args, **kwargs)
        except InputError as exc:  # also ParameterError, its subclass
            raise UserError(str(exc)) from None
        except KeyboardInterrupt:
            click.echo("Interrupted: stopped, nothing was written.", err=True)
            raise click.exceptions.Exit(INTERRUPTED_EXIT) from None
        except WorkerError as exc:  # a worker of simulate --jobs died (ecocacc.jobs): one line, nothing written
            click.echo(f"Error: {exc}", err=True)
            raise click.exceptions.Exit(WORKER_EXIT) from None

    return wrapper


def overwrite_option(fn):
    return click.option("--overwrite", is_flag=True,
                        help="Replace the output folder if it holds a previous run of this command "
                             "(never any other folder).")(fn)


def quiet_option(fn):
    return click.option("-q", "--quiet", is_flag=True, help="No progress output on stderr.")(fn)


def format_option(*choices: str, default: str = "table"):
    def deco(fn):
        return click.option("--format", "fmt", type=click.Choice(choices), default=default, show_default=True,
                            help="Output format.")(fn)

    return deco


def progress_wanted(quiet: bool) -> bool:
    return not quiet and sys.stderr.isatty()


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="ecocacc")
def main_group():
    """Eco-CACC: energy-optimal cooperative adaptive cruise control for electric cars.

    \b
    Example:
      ecocacc simulate configs/hwfet.yaml -o runs/hwfet
    """
