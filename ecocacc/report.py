"""Writing run folders: Parquet, JSON and plots, atomically.

A run is written into a temporary folder beside the destination and moved
into place only when everything was written, so a failed run never leaves a
half-written folder behind.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator

import pandas as pd

from .outputs import _umask, check_output_dir, check_output_file, normal_permissions, replace_dir, write_marker
from .runner import RunResult
from .tables import to_json


def write_json(path: Path, data: dict) -> None:
    path.write_text(to_json(data) + "\n")


def _make_parents(folder: Path) -> list[Path]:
    """mkdir -p ``folder``; return the folders created (deepest last), to remove them on failure."""
    made = []
    p = folder
    while not p.exists():
        made.append(p)
        p = p.parent
    folder.mkdir(parents=True, exist_ok=True)
    return made[::-1]


def _remove_made(made: list[Path]) -> None:
    for p in reversed(made):
        try:
            p.rmdir()
        except OSError:
            break


@contextmanager
def atomic_dir(dest: Path, kind: str = "simulate", overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary folder that becomes the run folder ``dest`` on success, vanishes on failure.

    The folder is marked as a ``kind`` run (:mod:`ecocacc.outputs`). ``dest`` may
    be new, empty, or (only with ``overwrite``) a run folder of the same kind;
    anything else is refused with an InputError and left untouched.
    """
    dest = Path(dest)
    check_output_dir(dest, kind, overwrite)
    made = _make_parents(dest.parent)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.tmp-", dir=dest.parent))
    try:
        normal_permissions(tmp)
        yield tmp
        write_marker(tmp, kind)
        replace_dir(tmp, dest, kind, overwrite)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        _remove_made(made)
        raise


@contextmanager
def atomic_file(dest: Path) -> Iterator[Path]:
    """Yield a temporary path that replaces ``dest`` on success, vanishes on failure (with parents it created)."""
    dest = check_output_file(dest)
    made = _make_parents(dest.parent)
    fd, name = tempfile.mkstemp(prefix=f".{dest.name}.tmp-", dir=dest.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        os.chmod(tmp, 0o666 & ~_umask())
        yield tmp
    except BaseException:
        tmp.unlink(missing_ok=True)
        _remove_made(made)
        raise
    os.replace(tmp, dest)


def timeseries_frame(result: RunResult) -> pd.DataFrame:
    return pd.concat([t.to_pandas() for t in result.trajectories.values()], ignore_index=True)


def write_run(result: RunResult, out: Path, plots: bool | Callable[[RunResult, Path], object] | Any = True,
              overwrite: bool = False) -> Path:
    """Write summary.json, timeseries.parquet, the evaluator's tables, a copy of the scenario and plots.

    ``out`` must be new or empty, or a previous simulate run folder with ``overwrite``. ``plots``:
    True draws the figures here (:func:`ecocacc.plots.plot_run`); a callable ``(result, folder)``
    draws them instead (:class:`ecocacc.background_plots.BackgroundPlotter`'s ``plot_run``); an object
    with ``start(result, folder)`` (a BackgroundPlotter) has them drawn while the tables are written
    (``start`` returns the function that waits for them).
    """
    with atomic_dir(out, "simulate", overwrite) as tmp:
        start = getattr(plots, "start", None)
        finish = start(result, tmp / "plots") if start is not None else None
        timeseries_frame(result).to_parquet(tmp / "timeseries.parquet", index=False)
        for name, frame in result.frames.items():
            frame.to_parquet(tmp / f"{name}.parquet", index=False)
        write_json(tmp / "summary.json", result.summary())
        (tmp / "scenario.yaml").write_text(result.scenario.path.read_text())
        if finish is not None:
            finish()
        elif callable(plots):
            plots(result, tmp / "plots")
        elif plots:
            from .plots import plot_run

            plot_run(result, tmp / "plots")
    return out
