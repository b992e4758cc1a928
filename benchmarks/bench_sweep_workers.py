"""Speed of ``ecocacc sweep --workers 2`` against ``--workers 1`` on the same study.

    PYTHONPATH=. python benchmarks/bench_sweep_workers.py                 # a small Eco-CACC study (6 runs)
    PYTHONPATH=. python benchmarks/bench_sweep_workers.py STUDY.yaml --workers 1,2,4

Runs the study from scratch once per worker count, one after the other,
each into its own temporary folder, and prints the wall time, the speed-up
against the first count, the load average before and after (on a shared
machine the ratio is only as good as the CPU the others leave), and checks
that every count produced the same energies. The default study: highway1
cut to its first 100 s, the Eco-CACC with a 6 s horizon, six forecast
noise levels (one seed): six closed-loop Eco-CACC runs of similar size,
each about 12 s of CPU on an idle core (an even number of equal tasks, so
two workers can split them evenly). The wall times include what does not
parallelise: the cluster's start, each worker's imports and the study's
table and figures, about 5 s in all; with the previous default (40 s of
trace, about 5 s a task) that held the ratio to 1.51x on a quiet machine
(load average 0.8). Each worker does single-threaded math
(``ecocacc.cli.sweep.THREAD_ENV``), so the ideal ratio is the worker count.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import yaml

ROOT = Path(__file__).resolve().parent.parent


def default_study(folder: Path) -> Path:
    scen = yaml.safe_load((ROOT / "configs" / "highway1.yaml").read_text())
    scen["target"]["trace"] = str((ROOT / "configs" / scen["target"]["trace"]).resolve())
    scen["target"]["window_s"] = [300, 400]
    scen["controllers"] = {"acc": scen["controllers"]["acc"],
                           "eco": {**scen["controllers"]["eco"], "horizon_s": 6}}
    (folder / "scen.yaml").write_text(yaml.safe_dump(scen))
    study = {"name": "bench-workers", "scenarios": ["scen.yaml"],
             "grid": {"forecast.noise_std_mps": [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]}, "seeds": [1]}
    f = folder / "study.yaml"
    f.write_text(yaml.safe_dump(study))
    return f


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", nargs="?", type=Path)
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts (default 1,2)")
    args = ap.parse_args()
    counts = [int(x) for x in args.workers.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        study = args.study.resolve() if args.study else default_study(tmp)
        times, tables = {}, {}
        for n in counts:
            out = tmp / f"out{n}"
            load0 = os.getloadavg()[0]
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "ecocacc", "sweep", str(study), "-o", str(out), "--workers",
                            str(n), "--no-run-plots", "-q"], check=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
            times[n] = time.perf_counter() - t0
            tables[n] = pd.read_parquet(out / "study.parquet")
            print(f"--workers {n}: {times[n]:7.1f} s  (load average {load0:.1f} -> {os.getloadavg()[0]:.1f})")
        first = counts[0]
        for n in counts[1:]:
            same = tables[n]["energy_kWh"].tolist() == tables[first]["energy_kWh"].tolist()
            print(f"speed-up --workers {n} vs {first}: {times[first] / times[n]:.2f}x; same energies: {same}")
        print(f"{len(tables[first])} rows, {tables[first]['run_id'].nunique()} runs, cpus {os.cpu_count()}; "
              f"load average now {' '.join(f'{x:.1f}' for x in os.getloadavg())} (1, 5, 15 min): on a shared "
              "machine the ratio is only as good as the CPU the others leave")


if __name__ == "__main__":
    main()
