"""Reading a run folder written by ``ecocacc simulate``."""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import pandas as pd

from .errors import InputError, Problem
from .params import PowerModelParams, VehicleParams, VehiclePreset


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
    path = Path(path)
    if not path.is_dir():
        raise InputError(str(path), None, Problem("not a folder"), "a run folder written by `ecocacc simulate`")
    f = path / "summary.json"
    if not f.exists():
        raise InputError(str(path), "summary.json", Problem("missing file"), "a run folder written by `ecocacc simulate`")
    try:
        summary = json.loads(f.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(str(f), f"line {exc.lineno}", exc.msg, "valid JSON written by `ecocacc simulate`") from None
    for key in ("scenario", "baseline", "runs", "vehicle_params", "power_model"):
        if key not in summary:
            raise InputError(str(f), key, Problem("missing"), "a summary.json written by this version of `ecocacc simulate`")
    return RunDir(path, summary)
