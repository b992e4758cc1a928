"""One self-contained HTML page (tables, figures embedded as base64 PNG) for a run or a study folder.

A run folder (``ecocacc simulate``) has summary.json; a study folder
(``ecocacc sweep``) has study.parquet. Everything shown is read from the
folder; nothing is recomputed.
"""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd

from .errors import InputError, Problem

RUN_COLUMNS = (
    ("type", "type", None), ("energy_kWh", "battery energy [kWh]", 4), ("wh_per_km", "Wh/km", 1),
    ("savings_pct", "savings [%]", 2), ("savings_corrected_pct", "savings, equal end state [%]", 2),
    ("distance_m", "distance [m]", 0), ("min_gap_m", "min gap [m]", 2), ("max_gap_m", "max gap [m]", 2),
    ("max_abs_dv_mps", "max |dv| [m/s]", 2), ("collision", "collision", None),
    ("fallback_steps", "fallback steps", 0), ("infeasible_steps", "infeasible steps", 0),
    ("solve_ms_median", "solve median [ms]", 2), ("solve_ms_p95", "solve p95 [ms]", 2),
)

CSS = """
body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1100px;color:#222}
table{border-collapse:collapse;margin:1em 0;font-size:0.88em}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:right}
th{background:#f0f0f0} td.l,th.l{text-align:left}
img{max-width:100%;border:1px solid #eee;margin:0.5em 0}
.bad{color:#b00;font-weight:bold} .note{color:#666;font-size:0.9em}
"""


def _cell(v: Any, digits: int | None, key: str = "") -> str:
    if v is None or v is pd.NA or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if isinstance(v, (bool, np.bool_)):
        return ('<span class="bad">yes</span>' if key == "collision" else "yes") if v else "no"
    if digits is not None and isinstance(v, (int, float)):
        return f"{v:.{digits}f}"
    return html.escape(str(v))


def html_table(rows: Sequence[dict[str, Any]], columns: Sequence[tuple[str, str, int | None]],
               first: tuple[str, str] | None = None) -> str:
    head = "".join(f"<th{' class=l' if i == 0 and first else ''}>{html.escape(label)}</th>"
                   for i, label in enumerate(([first[1]] if first else []) + [c[1] for c in columns]))
    body = []
    for r in rows:
        cells = [f"<td class=l>{html.escape(str(r[first[0]]))}</td>"] if first else []
        cells += [f"<td>{_cell(r.get(k), d, k)}</td>" for k, _, d in columns]
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def _figures(folder: Path) -> str:
    out = []
    for png in sorted(folder.glob("*.png")):
        data = base64.b64encode(png.read_bytes()).decode()
        out.append(f"<figure><img alt='{html.escape(png.name)}' src='data:image/png;base64,{data}'>"
                   f"<figcaption class=note>{html.escape(png.name)}</figcaption></figure>")
    return "\n".join(out) or "<p class=note>(no figures in this folder)</p>"


def _page(title: str, parts: list[str]) -> str:
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{CSS}</style></head><body><h1>{html.escape(title)}</h1>\n" + "\n".join(parts)
            + "\n</body></html>\n")


def run_report(path: Path) -> str:
    from .rundir import load_run

    run = load_run(path)
    s = run.summary
    rows = [{"name": n + (" (baseline)" if n == run.baseline else ""), **r} for n, r in s["runs"].items()]
    parts = [f"<p>scenario <b>{html.escape(run.scenario)}</b>, vehicle {html.escape(str(s.get('vehicle', '')))}, "
             f"forecast {html.escape(str(s.get('forecast', '')))}, Ts = {s.get('ts_s')} s, "
             f"trace {html.escape(str(s.get('trace', '')))}</p>",
             "<h2>Controllers</h2>", html_table(rows, RUN_COLUMNS, ("name", "controller")),
             "<h2>Figures</h2>", _figures(path / "plots")]
    return _page(f"ecocacc run: {run.scenario}", parts)


def study_report(path: Path) -> str:
    df = pd.read_parquet(path / "study.parquet")
    known = {"run_id", "scenario", "controller", "seed", "energy_kWh", "savings_pct", "savings_corrected_pct",
             "collision", "min_gap_m", "fallback_steps", "infeasible_steps", "solve_ms_median", "status", "error",
             "baseline", "grid"}
    keys = [c for c in df.columns if c not in known]
    ok = df[df["status"] == "ok"]
    n_runs = df["run_id"].nunique()
    failed = df[df["status"] != "ok"]
    parts = [f"<p>{len(df)} rows, {n_runs} distinct runs, {failed['run_id'].nunique()} failed or missing; "
             f"{int(ok['collision'].fillna(False).sum())} rows with a collision; swept: "
             f"{html.escape(', '.join(keys)) or '(nothing)'}</p>"]
    others = ok[ok["baseline"] == False]  # noqa: E712 (nullable booleans)
    for key in keys:
        rows = []
        for (scen, ctrl, val), g in others.groupby(["scenario", "controller", key], sort=True, dropna=False):
            sv = g["savings_corrected_pct"]
            rows.append({"scenario": scen, "controller": ctrl, "value": val, "n": len(g), "mean": sv.mean(),
                         "min": sv.min(), "max": sv.max(), "collisions": int(g["collision"].fillna(False).sum()),
                         "fallback": int(g["fallback_steps"].fillna(0).sum()),
                         "min_gap_m": g["min_gap_m"].min()})
        parts += [f"<h2>Savings against {html.escape(key)}</h2>",
                  "<p class=note>savings at equal end state [%] over every row with that value "
                  "(seeds and the other keys of the grids)</p>",
                  html_table(rows, (("controller", "controller", None), ("value", key, None), ("n", "rows", 0),
                                    ("mean", "mean", 2), ("min", "min", 2), ("max", "max", 2),
                                    ("collisions", "collisions", 0), ("fallback", "fallback steps (sum)", 0),
                                    ("min_gap_m", "min gap [m]", 2)), ("scenario", "scenario"))]
    if len(failed):
        parts += ["<h2>Failed or missing runs</h2>",
                  html_table(failed.drop_duplicates("run_id").to_dict("records"),
                             (("status", "status", None), ("error", "error", None)), ("run_id", "run"))]
    parts += ["<h2>Figures</h2>", _figures(path / "plots"), "<h2>All rows</h2>",
              html_table(df.to_dict("records"),
                         [(c, c, 4 if pd.api.types.is_float_dtype(df[c]) else None)
                          for c in df.columns if c not in ("run_id", "error")], ("run_id", "run"))]
    return _page(f"ecocacc study: {path.name}", parts)


def make_report(path: str | Path) -> str:
    """The HTML page of a run folder or a study folder; InputError if it is neither."""
    path = Path(path)
    if not path.is_dir():
        raise InputError(str(path), None, Problem("not a folder"),
                         "a run folder (ecocacc simulate) or a study folder (ecocacc sweep)")
    if (path / "study.parquet").exists():
        return study_report(path)
    if (path / "summary.json").exists():
        return run_report(path)
    raise InputError(str(path), None, Problem("neither summary.json nor study.parquet"),
                     "a run folder (ecocacc simulate) or a study folder (ecocacc sweep)")
