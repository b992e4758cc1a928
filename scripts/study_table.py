"""The README's study table: savings and safety figures per swept value, read from a study folder.

For each grid of the study file and each key that grid varies, one row per
value: the Eco-CACC's savings at equal end state per scenario (one value for
a deterministic point, mean (min..max) over seeds otherwise), collisions, the
largest fallback count over seeds (in brackets how many of those steps were
the emergency monitor's), the smallest gap, and whether the gap stayed
≥ dmin − 1 cm at every sample the measured state allowed it (else by how
much it fell short). Everything comes from ``ecocacc.study.study_table``,
computed anew from the run folders (the table ``ecocacc sweep`` writes).

Usage:
    python scripts/study_table.py configs/studies/forecast_robustness.yaml STUDY_DIR
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from ecocacc.study import load_study, study_table


def _saving(values: pd.Series) -> str:
    v = values.dropna()
    if v.empty:
        return "not run"
    if len(v) == 1 or v.nunique() == 1:
        return f"{v.iloc[0]:.2f}"
    return f"{v.mean():.2f} ({v.min():.2f}..{v.max():.2f})"


def _fallbacks(rows: pd.DataFrame) -> str:
    if rows["fallback_steps"].isna().all():
        return "-"
    k = rows["fallback_steps"].astype(float).idxmax()
    em = rows.loc[k, "emergency_steps"]
    return f"{int(rows.loc[k, 'fallback_steps'])} ({'-' if pd.isna(em) else int(em)})"


def table(study_file: Path, folder: Path) -> str:
    study = load_study(study_file)
    df = study_table(study, folder)
    df = df[df["baseline"] != True]  # noqa: E712 (nullable booleans; missing runs have none)
    scenarios = list(dict.fromkeys(df["scenario"]))
    lines = ["| swept key | value | " + " | ".join(f"{s} saving %" for s in scenarios)
             + " | collisions | fallback steps (emergency), max over seeds: " + " / ".join(scenarios)
             + " | min gap [m] | gap ≥ dmin − 1 cm where possible |",
             "|---|---|" + "---|" * len(scenarios) + "---|---|---|---|"]
    for g in sorted(df["grid"].unique()):
        rows_g = df[df["grid"] == g]
        for key in study.keys:
            vals = rows_g[key]
            if vals.astype(str).nunique() < 2:
                continue
            # the grid's other fixed choices that are not numbers (e.g. the forecast type a delay is applied to)
            others = [k for k in study.keys if k != key and rows_g[k].astype(str).nunique() == 1
                      and isinstance(rows_g[k].iloc[0], str)]
            label = f"`{key}`" + "".join(f" ({rows_g[k].iloc[0]})" for k in others)
            for i, (v, rows) in enumerate(rows_g.groupby(key, sort=True)):
                by_s = {s: rows[rows["scenario"] == s] for s in scenarios}
                short = rows["gap_rule_shortfall_m"].max()
                rule = ("not run" if rows["status"].ne("ok").all() else "held" if not short or pd.isna(short)
                        else f"short by {short * 1000:.2f} mm")
                lines.append(f"| {label if i == 0 else ''} | {v} | "
                             + " | ".join(_saving(by_s[s]["savings_corrected_pct"]) for s in scenarios)
                             + f" | {int(rows['collision'].fillna(False).sum())} | "
                             + " / ".join(_fallbacks(by_s[s]) for s in scenarios)
                             + f" | {rows['min_gap_m'].min():.4f} | {rule} |")
    n_ok = df.loc[df["status"] == "ok", "run_id"].nunique()
    lines.append("")
    lines.append(f"({n_ok} of {df['run_id'].nunique()} distinct runs read from {folder})")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study_file", type=Path)
    ap.add_argument("folder", type=Path)
    args = ap.parse_args(argv)
    print(table(args.study_file, args.folder))
    return 0


if __name__ == "__main__":
    sys.exit(main())
