"""Command-line interface: a thin click layer over the library.

Library errors of bad input (:class:`ecocacc.errors.InputError`) become a
one-line ``Error: ...`` message and exit status 2, never a traceback.
"""

from __future__ import annotations

import click

from .common import main_group
from .compare import compare
from .evaluate import evaluate
from .fit_powertrain import fit_powertrain
from .simulate import simulate
from .validate import validate
from .validate_measured import validate_measured

main: click.Group = main_group
main.add_command(simulate)
main.add_command(evaluate)
main.add_command(fit_powertrain)
main.add_command(validate_measured)
main.add_command(compare)
main.add_command(validate)

__all__ = ["main"]
