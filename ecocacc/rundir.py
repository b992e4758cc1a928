"""Reading a run folder written by ``ecocacc simulate``."""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import pandas as pd

from .errors import InputError, Problem
from .outputs import run_kind
from .params import PowerModelParams, VehicleParams, VehiclePreset


MAX_SUMMARY_BYTES = 50_000_000


@dataclass
class RunDir:
    path: Path
    summary: dict

    @property
    def scenario(self) -> str:
        return self.summary["scenario"]

    @property
    def baseline(self) -> str:
        return self.summary["baseline"]

    @property
    def controllers(self) -> list[str]:
        return list(self.summary["runs"])

    @cached_property
    def preset(self) -> VehiclePreset:
        return VehiclePreset(vehicle=VehicleParams(**self.summary["vehicle_params"]),
                             power_model=PowerModelParams(**self.summary["power_model"]),
                             evaluator=self.summary.get("evaluator_preset"))

    def table(self, name: str) -> pd.DataFrame:
        f = self.path / f"{name}.parquet"
        if not f.exists():
            raise InputError(str(self.path), f"{name}.parquet", Problem("missing file"),
                             f"a run folder written by `ecocacc simulate` (it has no {name}.parquet)")
        return pd.read_parquet(f)

    @cached_property
    def timeseries(self) -> pd.DataFrame:
        return self.table("timeseries")

    @cached_property
    def energy(self) -> pd.DataFrame:
        return self.table("energy")


def load_run(path: str | Path) -> RunDir:
    """A simulate run folder; InputError for anything else (a file, an ``offline`` run, a folder without summary.json)."""
    path = Path(path)
    if not path.is_dir():
        raise InputError(str(path), None, Problem("not a folder"), "a run folder written by `ecocacc simulate`")
    kind = run_kind(path)
    if kind is not None and kind != "simulate":
        raise InputError(str(path), None, Problem(f"is an `ecocacc {kind}` run"), "a run folder written by `ecocacc simulate`")
    f = path / "summary.json"
    if not f.exists():
        raise InputError(str(path), "summary.json", Problem("missing file"), "a run folder written by `ecocacc simulate`")
    if f.stat().st_size > MAX_SUMMARY_BYTES:
        raise InputError(str(f), None, Problem(f"is {f.stat().st_size / 1e6:.0f} MB"), "a summary.json written by `ecocacc simulate`")
    try:
        summary = json.loads(f.read_text())
    except UnicodeDecodeError:
        raise InputError(str(f), None, Problem("binary file"), "a summary.json written by `ecocacc simulate`") from None
    except json.JSONDecodeError as exc:
        raise InputError(str(f), f"line {exc.lineno}", exc.msg, "valid JSON written by `ecocacc simulate`") from None
    if not isinstance(summary, dict):
        raise InputError(str(f), None, Problem("not a JSON object"), "a summary.json written by `ecocacc simulate`")
    for key in ("scenario", "baseline", "runs", "vehicle_params", "power_model"):
        if key not in summary:
            raise InputError(str(f), key, Problem("missing"), "a summary.json written by this version of `ecocacc simulate`")
    return RunDir(path, summary)


def load_runs(paths, skipped: list[str] | None = None) -> list[RunDir]:
    """The simulate run folders among ``paths`` (as ``compare runs/*`` gives them).

    Anything else (an ``offline`` run, a file, a folder that is no run) is
    skipped with a reason appended to ``skipped``; if nothing is left, the
    first reason is raised as an InputError. Copies of one run (identical
    summary.json) are kept once, the others are named in ``skipped``.
    """
    import hashlib

    runs: list[RunDir] = []
    first_error: InputError | None = None
    seen: dict[str, Path] = {}
    skipped = skipped if skipped is not None else []
    for p in paths:
        try:
            run = load_run(p)
        except InputError as exc:
            first_error = first_error or exc
            skipped.append(f"skipped {exc}")
            continue
        digest = hashlib.sha256((run.path / "summary.json").read_bytes()).hexdigest()
        if digest in seen:
            skipped.append(f"skipped {run.path}: the same run as {seen[digest]} (identical summary.json)")
            continue
        seen[digest] = run.path
        runs.append(run)
    if not runs:
        if first_error is not None:
            raise first_error
        raise InputError(None, "RUN_DIR", Problem("no run folders given"), "one or more folders written by `ecocacc simulate`")
    return runs
