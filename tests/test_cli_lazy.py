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


def test_version_and_help_import_no_heavy_module():
    for arg in ("--version", "--help"):
        code = ("import sys\nfrom ecocacc.cli import main\n"
                f"try:\n    main([{arg!r}], prog_name='ecocacc')\nexcept SystemExit:\n    pass\n"
                f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))")
        out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
        assert out.stdout.strip().splitlines()[-1] == "[]", arg


def test_fast_exit_runs_exit_handlers_flushes_and_keeps_the_status():
    code = ("import atexit, sys\nfrom ecocacc.cli import fast_exit\n"
            "atexit.register(lambda: print('handler ran'))\n"
            "print('buffered', end=' ')\nsys.stderr.write('err')\nfast_exit({code!r})")
    for arg, status in ((3, 3), (None, 0), ("Error: message", 1)):
        out = subprocess.run([sys.executable, "-c", code.format(code=arg)], cwd=ROOT, capture_output=True, text=True)
        assert out.returncode == status
        assert out.stdout == "buffered handler ran\n"
        assert out.stderr.startswith("err") and (arg != "Error: message" or "Error: message" in out.stderr)


def test_python_m_ecocacc_exits_with_the_commands_status(tmp_path):
    bad = subprocess.run([sys.executable, "-m", "ecocacc", "simulate", str(tmp_path / "missing.yaml")],
                         cwd=ROOT, capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.startswith("Error: ")
    ok = subprocess.run([sys.executable, "-m", "ecocacc", "--version"], cwd=ROOT, capture_output=True, text=True)
    assert ok.returncode == 0 and "version" in ok.stdout


def test_cli_sets_one_blas_thread_before_numpy_unless_the_user_chose():
    """THREADS_NOTE (ecocacc/cli/__init__.py): the command line asks for one BLAS thread before any library that
    reads it is loaded (numpy is not loaded by then); a value the user set is kept."""
    import os

    code = ("import sys, os\nimport ecocacc.cli\n"
            "print('numpy' in sys.modules, os.environ['OPENBLAS_NUM_THREADS'], os.environ['OMP_NUM_THREADS'])")
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True, env=env)
    assert out.stdout.split() == ["False", "1", "1"]
    env["OMP_NUM_THREADS"] = "2"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True, env=env)
    assert out.stdout.split() == ["False", "1", "2"]
