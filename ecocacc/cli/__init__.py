"""Command-line interface: a thin click layer over the library.

Library errors of bad input (:class:`ecocacc.errors.InputError`) become a
one-line ``Error: ...`` message and exit status 2, never a traceback.
"""

from __future__ import annotations

import click

from .calibrate import calibrate
from .common import main_group
from .compare import compare
from .evaluate import evaluate
from .fit_powertrain import fit_powertrain
from .offline import offline
from .simulate import simulate
from .validate import validate
from .validate_measured import validate_measured

main: click.Group = main_group
for _cmd in (simulate, compare, validate, evaluate, fit_powertrain, validate_measured, calibrate, offline):
    main.add_command(_cmd)
main.add_command(__import__("ecocacc.cli.sweep", fromlist=["sweep"]).sweep)  # issue 11 (cheap: dask loads on use)
main.add_command(__import__("ecocacc.cli.report", fromlist=["report"]).report)  # issue 11

__all__ = ["main"]
