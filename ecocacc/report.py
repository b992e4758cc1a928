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
from typing import Iterator

import pandas as pd

from .runner import RunResult
from .tables import to_json


def write_json(path: Path, data: dict) -> None:
    path.write_text(to_json(data) + "\n")


@contextmanager
def atomic_dir(dest: Path) -> Iterator[Path]:
    """Yield a temporary folder that replaces ``dest`` on success, vanishes on failure."""
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.tmp-", dir=dest.parent))
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if dest.exists():
        old = dest.parent / f".{dest.name}.old-{tmp.name[-8:]}"
        dest.rename(old)
    tmp.rename(dest)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


@contextmanager
def atomic_file(dest: Path) -> Iterator[Path]:
    """Yield a temporary path that replaces ``dest`` on success, vanishes on failure."""
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{dest.name}.tmp-", dir=dest.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, dest)


def timeseries_frame(result: RunResult) -> pd.DataFrame:
    return pd.concat([t.to_pandas() for t in result.trajectories.values()], ignore_index=True)


def write_run(result: RunResult, out: Path, plots: bool = True) -> Path:
    """Write summary.json, timeseries.parquet, the evaluator's tables, a copy of the scenario and plots."""
    with atomic_dir(out) as tmp:
        timeseries_frame(result).to_parquet(tmp / "timeseries.parquet", index=False)
        for name, frame in result.frames.items():
            frame.to_parquet(tmp / f"{name}.parquet", index=False)
        write_json(tmp / "summary.json", result.summary())
        (tmp / "scenario.yaml").write_text(result.scenario.path.read_text())
        if plots:
            from .plots import plot_run

            plot_run(result, tmp / "plots")
    return out
