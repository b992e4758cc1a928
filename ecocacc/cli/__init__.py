"""Command-line interface: a thin click layer over the library.

Library errors of bad input (:class:`ecocacc.errors.InputError`) become a
one-line ``Error: ...`` message and exit status 2, never a traceback.
"""

from __future__ import annotations

import click

from .common import main_group
from .offline import offline
from .simulate import simulate

main: click.Group = main_group
main.add_command(simulate)
main.add_command(offline)

__all__ = ["main"]
