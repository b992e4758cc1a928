"""Shared CLI pieces: the group, error handling, option decorators."""

from __future__ import annotations

import functools
import sys

import click

from ..errors import InputError


class UserError(click.ClickException):
    """Printed as one line ``Error: ...``, exit status 2."""

    exit_code = 2

    def show(self, file=None):
        click.echo(f"Error: {self.format_message()}", err=True)


def handle_errors(fn):
    """Turn library input errors into UserError (exit 2, one line)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from ..params import ParameterError  # here, not at import: pydantic is not needed for --help

        try:
            return fn(*args, **kwargs)
        except InputError as exc:
            raise UserError(str(exc)) from None
        except ParameterError as exc:
            raise UserError(str(exc)) from None

    return wrapper


def quiet_option(fn):
    return click.option("-q", "--quiet", is_flag=True, help="No progress bar.")(fn)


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
