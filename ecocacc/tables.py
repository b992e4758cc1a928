"""Plain-text, CSV and JSON rendering of result tables (for the CLI)."""

from __future__ import annotations

import json
import math
from typing import Any, Sequence


def _cell(value: Any, digits: int) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if math.isnan(value):
            return "-"
        return f"{value:.{digits}f}"
    return str(value)


def format_table(rows: Sequence[dict[str, Any]], columns: Sequence[tuple[str, str, int]]) -> str:
    """Aligned text table. ``columns`` are (key, header, decimals)."""
    header = [h for _, h, _ in columns]
    body = [[_cell(r.get(k), d) for k, _, d in columns] for r in rows]
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h) for i, h in enumerate(header)]
    numeric = [all(_is_num(r.get(k)) for r in rows) for k, _, _ in columns]

    def line(cells):
        return "  ".join(c.rjust(w) if num else c.ljust(w) for c, w, num in zip(cells, widths, numeric)).rstrip()

    out = [line(header), "  ".join("-" * w for w in widths)]
    out += [line(b) for b in body]
    return "\n".join(out)


def _is_num(v: Any) -> bool:
    return v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))


def jsonable(x: Any) -> Any:
    """Plain JSON types: numpy scalars unwrapped, non-finite floats to None."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, (str, bytes)):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def to_json(data: Any) -> str:
    return json.dumps(jsonable(data), indent=2, allow_nan=False)


def run_table_script(description: str, table, footer: str, argv=None) -> int:
    """``main`` of the README-table scripts under scripts/: RUN_DIR... in, ``table(run_dirs)`` and the commit out.

    ``footer`` is printed after the table with ``{commit}`` replaced by the checkout's short commit (nothing
    when the scripts are not in a git checkout).
    """
    import argparse
    import subprocess
    from pathlib import Path

    import sys

    from .errors import InputError

    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("run_dirs", nargs="+", type=Path)
    args = ap.parse_args(argv)
    try:
        text = table(args.run_dirs)
    except InputError as e:   # a path that is not a run folder: the CLI's one-line error, exit status 2
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(text)
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                cwd=Path(__file__).parent, check=True).stdout.strip()
        print("\n" + footer.format(commit=commit))
    except (OSError, subprocess.CalledProcessError):
        pass
    return 0
