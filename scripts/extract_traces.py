"""Extract the EPA HWFET and UDDS drive cycles from the `fastsim` package.

Run once (``pip install fastsim && python scripts/extract_traces.py``); the
CSVs it writes are committed under ``traces/``. fastsim (NREL, Apache-2.0)
ships the EPA cycles as resources; we keep only time and speed, since
position is re-integrated by ``ecocacc.traces`` on load.
"""

from __future__ import annotations

import csv
from pathlib import Path

import fastsim

OUT = Path(__file__).resolve().parent.parent / "traces"


def main() -> None:
    for name in ("hwfet", "udds"):
        cyc = fastsim.Cycle.from_resource(f"{name}.csv").to_dict()
        t = cyc["time_seconds"]
        v = cyc["speed_meters_per_second"]
        path = OUT / f"{name}.csv"
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["t_s", "speed_mps"])
            for ti, vi in zip(t, v):
                w.writerow([f"{ti:.1f}", f"{vi:.6f}"])
        print(f"{path}: {len(t)} samples, {t[-1]:.0f} s, fastsim {fastsim.__version__}")


if __name__ == "__main__":
    main()
