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

from .errors import InputError, Problem, short as _short
from .plausibility import check_sample_count

REQUIRED = ("t_s", "speed_mps")
MAX_TABLE_BYTES = 200_000_000
"""Our choice: a trace file above 200 MB is not a speed trace (the bundled ones are < 1 MB)."""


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
        if path.stat().st_size > MAX_TABLE_BYTES:
            raise InputError(name, None, Problem(f"is {path.stat().st_size / 1e6:.0f} MB"),
                             f"a table file up to {MAX_TABLE_BYTES / 1e6:.0f} MB")
        if suffix == ".parquet":
            df = pd.read_parquet(path)
            df.attrs["ecocacc_rows"] = ("row", 1)
            return df
        if suffix in (".csv", ".txt", ""):
            if path.stat().st_size == 0:
                raise InputError(name, None, Problem("empty file"), f"a header with columns {', '.join(REQUIRED)} and data rows")
            # blank lines are kept (so that row i is line i + 2 of the file), except at the end
            df = pd.read_csv(path, skip_blank_lines=False, keep_default_na=False)
            blank = df.apply(lambda col: col.map(lambda x: x is None or (isinstance(x, float) and x != x)
                                                 or (isinstance(x, str) and not x.strip()))).all(axis=1).to_numpy()
            n = len(df)
            while n and blank[n - 1]:
                n -= 1
            df = df.iloc[:n]
            df.attrs["ecocacc_rows"] = ("line", 2)
            return df
    except InputError:
        raise
    except pd.errors.EmptyDataError:
        raise InputError(name, None, Problem("empty file"), f"a header with columns {', '.join(REQUIRED)} and data rows") from None
    except Exception as exc:  # parser errors of pandas/pyarrow
        raise InputError(name, None, Problem(f"unreadable file ({type(exc).__name__}: {_short(str(exc), 120, quote=False)})"),
                         "a valid CSV or Parquet file") from None
    raise InputError(name, None, suffix, "file extension .csv or .parquet")


def _row_label(df: pd.DataFrame, i: int) -> str:
    """Where data row ``i`` (0-based) is, for people: its 1-based line in a CSV file (header = line 1)."""
    kind, first = df.attrs.get("ecocacc_rows", ("row", 1))
    return f"{kind} {i + first}"


def numeric_column(df: pd.DataFrame, col: str, name: str, accepted: str = "finite numbers (no NaN or inf)") -> np.ndarray:
    """Column ``col`` as finite floats; InputError naming the first bad line and its (shortened) value."""
    raw = df[col]
    a = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=float)
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        i = int(bad[0])
        value = raw.iloc[i]
        if value is None or (isinstance(value, float) and np.isnan(value)) or (isinstance(value, str) and not value.strip()):
            value = Problem("empty value")
        elif _is_number(value):
            value = float(value)
        raise InputError(name, f"{col} ({_row_label(df, i)})", value, accepted)
    return a


def validate_samples(df: pd.DataFrame, name: str, min_samples: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Check a t_s/speed_mps table; return the two columns as float arrays.

    Errors name the 1-based line of the file (CSV; the header is line 1) or
    the 1-based row (Parquet, arrays).
    """
    for col in REQUIRED:
        if col not in df.columns:
            found = ", ".join(_short(c, 30) for c in list(df.columns)[:20]) or "none"
            raise InputError(name, col, Problem("missing column"), f"columns {', '.join(REQUIRED)} (found: {found})")
    if len(df) < min_samples:
        raise InputError(name, "t_s", Problem(f"has {len(df)} samples"), f"at least {min_samples} samples")
    t, v = (numeric_column(df, col, name) for col in REQUIRED)
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        i = back[0] + 1
        raise InputError(name, f"t_s ({_row_label(df, i)})", float(t[i]),
                         f"strictly increasing time (the line before has {t[i - 1]:g})")
    neg = np.flatnonzero(v < 0)
    if neg.size:
        raise InputError(name, f"speed_mps ({_row_label(df, neg[0])})", float(v[neg[0]]), "speeds ≥ 0 m/s")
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
               display_name: str | None = None, scenario_file: str | None = None) -> TargetTrace:
    """Load, validate, resample and window a trace file.

    ``window_s = (t0, t1)`` keeps [t0, t1] of the original time axis and
    re-zeros time and position. Raises InputError naming the file and column;
    a window or step that does not fit the trace is blamed on the scenario's
    ``target.window_s`` / ``ts_s`` when ``scenario_file`` is given.
    """
    path = Path(path)
    name = display_name or str(path)
    df = read_table(path)
    t, v = validate_samples(df, name)
    pos0 = float(numeric_column(df, "pos_m", name)[0]) if "pos_m" in df.columns else 0.0
    if window_s is not None:
        t0, t1 = window_s
        if not (t[0] <= t0 < t1 <= t[-1] + 1e-9):
            where, key = (scenario_file, "target.window_s") if scenario_file else (name, "window_s")
            raise InputError(where, key, [t0, t1], f"t0 < t1 within the time span [{t[0]:g}, {t[-1]:g}] s of {name}")
        # Keep the original knots inside the window plus its interpolated edges.
        inside = (t > t0) & (t < t1)
        t_all, v_all = t, v
        t = np.concatenate([[t0], t[inside], [t1]])
        v = np.concatenate([[np.interp(t0, t_all, v_all)], v[inside], [np.interp(t1, t_all, v_all)]])
        pos0 = 0.0
    ts_where, ts_key = (scenario_file, "ts_s") if scenario_file else (name, "ts_s")
    if (t[-1] - t[0]) < ts_s:
        raise InputError(name, "t_s", Problem(f"is {t[-1] - t[0]:g} s long"), f"a trace at least one step (Ts = {ts_s:g} s) long")
    check_sample_count(float(t[-1] - t[0]), ts_s, ts_where, ts_key)
    grid, pos, speed = resample(t, v, ts_s, pos0)
    return TargetTrace(grid - grid[0], pos - pos[0] if window_s is not None else pos, speed, float(ts_s), name)


def _tv(df: pd.DataFrame):
    return df["t_s"].to_numpy(dtype=float), df["speed_mps"].to_numpy(dtype=float)


def trace_from_arrays(t_s, speed_mps, ts_s: float, source: str = "arrays") -> TargetTrace:
    """Build a trace from arrays (validated and resampled like a file)."""
    df = pd.DataFrame({"t_s": np.asarray(t_s, float), "speed_mps": np.asarray(speed_mps, float)})
    t, v = validate_samples(df, source)
    check_sample_count(float(t[-1] - t[0]), ts_s, source, "ts_s")
    grid, pos, speed = resample(t, v, ts_s)
    return TargetTrace(grid - grid[0], pos, speed, float(ts_s), source)
