"""Target speed traces: loading, validation, resampling, windows.

A trace file is CSV or Parquet with columns ``t_s`` and ``speed_mps`` (and
optionally ``pos_m``). On load it is resampled onto the run's uniform step
Ts: speed linearly; position re-integrated from the resampled speed with the
trapezoidal rule (exact for piecewise-linear speed), so position and speed
stay consistent. An optional ``pos_m`` column only sets the starting
position.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import InputError, Problem

REQUIRED = ("t_s", "speed_mps")


@dataclass(frozen=True)
class TargetTrace:
    """A target's motion on a uniform grid: t_s[k] = k·ts_s."""

    t_s: np.ndarray
    pos_m: np.ndarray
    speed_mps: np.ndarray
    ts_s: float
    source: str = ""

    def __post_init__(self):
        n = len(self.t_s)
        if len(self.pos_m) != n or len(self.speed_mps) != n:
            raise ValueError("TargetTrace arrays must have equal length")

    @property
    def steps(self) -> int:
        """Number of control steps (samples minus one)."""
        return len(self.t_s) - 1

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    def shifted(self, pos_offset_m: float) -> "TargetTrace":
        return TargetTrace(self.t_s, self.pos_m + pos_offset_m, self.speed_mps, self.ts_s, self.source)


def integrate_position(speed_mps: np.ndarray, ts_s: float, pos0_m: float = 0.0) -> np.ndarray:
    """Trapezoidal integration of a uniformly sampled speed."""
    inc = 0.5 * (speed_mps[1:] + speed_mps[:-1]) * ts_s
    return pos0_m + np.concatenate([[0.0], np.cumsum(inc)])


def read_table(path: Path) -> pd.DataFrame:
    """Read a CSV or Parquet file; InputError on a missing, empty or unreadable file."""
    name = str(path)
    if not path.exists():
        raise InputError(name, None, Problem("missing file"), "the path of an existing CSV or Parquet file")
    suffix = path.suffix.lower()
    try:
        if suffix == ".parquet":
            return pd.read_parquet(path)
        if suffix in (".csv", ".txt", ""):
            if path.stat().st_size == 0:
                raise InputError(name, None, Problem("empty file"), f"a header with columns {', '.join(REQUIRED)} and data rows")
            return pd.read_csv(path)
    except InputError:
        raise
    except pd.errors.EmptyDataError:
        raise InputError(name, None, Problem("empty file"), f"a header with columns {', '.join(REQUIRED)} and data rows") from None
    except Exception as exc:  # parser errors of pandas/pyarrow
        raise InputError(name, None, f"unreadable file ({type(exc).__name__}: {exc})", "a valid CSV or Parquet file") from None
    raise InputError(name, None, suffix, "file extension .csv or .parquet")


def validate_samples(df: pd.DataFrame, name: str, min_samples: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Check a t_s/speed_mps table; return the two columns as float arrays."""
    for col in REQUIRED:
        if col not in df.columns:
            raise InputError(name, col, Problem("missing column"), f"columns {', '.join(REQUIRED)} (found: {', '.join(map(str, df.columns)) or 'none'})")
    if len(df) < min_samples:
        raise InputError(name, "t_s", f"{len(df)} samples", f"at least {min_samples} samples")
    arrays = []
    for col in REQUIRED:
        try:
            a = pd.to_numeric(df[col], errors="raise").to_numpy(dtype=float)
        except (ValueError, TypeError):
            bad = next(x for x in df[col] if not _is_number(x))
            raise InputError(name, col, bad, "numbers") from None
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise InputError(name, f"{col}[row {bad[0]}]", a[bad[0]], "finite numbers (no NaN or inf)")
        arrays.append(a)
    t, v = arrays
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        i = back[0] + 1
        raise InputError(name, f"t_s[row {i}]", float(t[i]), f"strictly increasing time (previous row has {t[i - 1]:g})")
    neg = np.flatnonzero(v < 0)
    if neg.size:
        raise InputError(name, f"speed_mps[row {neg[0]}]", float(v[neg[0]]), "speeds ≥ 0 m/s")
    return t, v


def _is_number(x) -> bool:
    try:
        float(x)
        return True
    except (TypeError, ValueError):
        return False


def resample(t: np.ndarray, v: np.ndarray, ts_s: float, pos0_m: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Speed linearly onto k·Ts from t[0] to the last full step; position re-integrated."""
    n = int(np.floor((t[-1] - t[0]) / ts_s + 1e-9))
    grid = t[0] + ts_s * np.arange(n + 1)
    speed = np.interp(grid, t, v)
    return grid, integrate_position(speed, ts_s, pos0_m), speed


def load_trace(path: str | Path, ts_s: float, window_s: tuple[float, float] | None = None,
               display_name: str | None = None) -> TargetTrace:
    """Load, validate, resample and window a trace file.

    ``window_s = (t0, t1)`` keeps [t0, t1] of the original time axis and
    re-zeros time and position. Raises InputError naming the file and column.
    """
    path = Path(path)
    name = display_name or str(path)
    df = read_table(path)
    t, v = validate_samples(df, name)
    pos0 = float(df["pos_m"].iloc[0]) if "pos_m" in df.columns else 0.0
    if window_s is not None:
        t0, t1 = window_s
        if not (t[0] <= t0 < t1 <= t[-1] + 1e-9):
            raise InputError(name, "window_s", [t0, t1], f"t0 < t1 within the trace's time span [{t[0]:g}, {t[-1]:g}] s")
        # Keep the original knots inside the window plus its interpolated edges.
        inside = (t > t0) & (t < t1)
        t = np.concatenate([[t0], t[inside], [t1]])
        v = np.concatenate([[np.interp(t0, *_tv(df))], v[inside], [np.interp(t1, *_tv(df))]])
        pos0 = 0.0
    if (t[-1] - t[0]) < ts_s:
        raise InputError(name, "t_s", f"{t[-1] - t[0]:g} s long", f"a trace at least one step (Ts = {ts_s:g} s) long")
    grid, pos, speed = resample(t, v, ts_s, pos0)
    return TargetTrace(grid - grid[0], pos - pos[0] if window_s is not None else pos, speed, float(ts_s), name)


def _tv(df: pd.DataFrame):
    return df["t_s"].to_numpy(dtype=float), df["speed_mps"].to_numpy(dtype=float)


def trace_from_arrays(t_s, speed_mps, ts_s: float, source: str = "arrays") -> TargetTrace:
    """Build a trace from arrays (validated and resampled like a file)."""
    df = pd.DataFrame({"t_s": np.asarray(t_s, float), "speed_mps": np.asarray(speed_mps, float)})
    t, v = validate_samples(df, source)
    grid, pos, speed = resample(t, v, ts_s)
    return TargetTrace(grid - grid[0], pos, speed, float(ts_s), source)
