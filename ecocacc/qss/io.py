"""Reading a speed (and gap) trace for the evaluator, and writing its per-step results."""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import InputError, Problem
from ..plausibility import check_sample_count
from ..traces import _row_label, numeric_column, read_table, resample, validate_samples


@dataclass(frozen=True)
class SpeedTrace:
    t_s: np.ndarray
    speed_mps: np.ndarray
    gap_m: np.ndarray | None
    ts_s: float
    source: str


def load_speed_trace(path: str | Path, ts_s: float = 0.1) -> SpeedTrace:
    """CSV/Parquet with ``t_s, speed_mps`` and optional ``gap_m``, resampled linearly onto k·ts_s."""
    path = Path(path)
    name = str(path)
    if not ts_s > 0:
        raise InputError(None, "--ts-s", ts_s, "a positive step in seconds")
    df = read_table(path)
    t, v = validate_samples(df, name)
    gap = None
    if "gap_m" in df.columns:
        g = numeric_column(df, "gap_m", name, "finite numbers (or drop the column: no slipstream)")
        bad = np.flatnonzero(g <= 0)
        if bad.size:
            raise InputError(name, f"gap_m ({_row_label(df, bad[0])})", float(g[bad[0]]), "gaps > 0 m")
        gap = g
    if t[-1] - t[0] < ts_s:
        raise InputError(name, "t_s", Problem(f"is {t[-1] - t[0]:g} s long"), f"a trace at least one step ({ts_s:g} s) long")
    check_sample_count(float(t[-1] - t[0]), ts_s, None, "--ts-s")
    grid, _, speed = resample(t, v, ts_s)
    if gap is not None:
        gap = np.interp(grid, t, gap)
    return SpeedTrace(grid, speed, gap, float(ts_s), name)


def check_output_path(out: str | Path) -> Path:
    """InputError unless ``out`` ends in .parquet/.csv and its folder exists (checked before any work)."""
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".parquet", ".csv"):
        raise InputError(str(out), "-o", suffix or "(no extension)", "an output file ending in .parquet or .csv")
    if not out.parent.exists():
        raise InputError(str(out), "-o", str(out.parent), "an existing folder for the output file")
    return out


def write_table_atomic(df: pd.DataFrame, out: str | Path) -> Path:
    """Write ``df`` as Parquet or CSV (by extension) via a temporary file, so no half-written output remains."""
    out = check_output_path(out)
    suffix = out.suffix.lower()
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", dir=out.parent)
    os.close(fd)
    try:
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)  # mkstemp makes 0600; the result gets a plain file's mode
        if suffix == ".parquet":
            df.to_parquet(tmp, index=False)
        else:
            df.to_csv(tmp, index=False)
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out
