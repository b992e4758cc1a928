"""Every subcommand's --help loads only the command-line layer (issue 9: help in a fraction of a second)."""

from __future__ import annotations

import subprocess
import sys

from .paths import ROOT

HEAVY = ("pandas", "scipy", "matplotlib", "casadi", "pyarrow", "dask")


def test_every_subcommand_help_imports_no_heavy_module():
    code = ("import sys\nfrom ecocacc.cli import LAZY, main\n"
            "for name in LAZY:\n"
            "    try:\n        main([name, '--help'], prog_name='ecocacc')\n    except SystemExit:\n        pass\n"
            f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert "Usage: ecocacc simulate" in out.stdout and "Usage: ecocacc calibrate" in out.stdout
    assert out.stdout.strip().splitlines()[-1] == "[]"
