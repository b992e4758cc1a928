"""Parameter studies: a study file expands into run folders, computed on Dask, resumable.

A study file (YAML)::

    name: horizon-and-noise
    scenarios: [../highway1.yaml, ../urban.yaml]   # relative to the study file
    controllers: [eco]                             # optional subset; the baseline always runs
    grid:                                          # cartesian product; dotted paths into the scenario
      controllers.eco.horizon_s: [2, 4, 6, 8, 10, 12]
      forecast.noise_std_mps: [0, 0.5, 1.0]
    seeds: [1, 2, 3]                               # optional; sets forecast.seed

``grids:`` (a list of such mappings) instead of ``grid:`` takes the union of
their products: one-at-a-time designs without the full cartesian product.

Every point (scenario × grid point × seed) is resolved into a scenario
(overrides applied, validated, defaults filled) whose stable hash is its
``run_id``; its run folder is ``DIR/runs/<run_id>/``, written by the same
:func:`ecocacc.report.write_run` as ``ecocacc simulate``. Points whose
resolved scenarios are identical share one run: in particular the seed is
dropped from the hash (and set to 0) when the forecast draws nothing at
random (no noise, no dropout), so a deterministic point is computed once
for all seeds. A completed run folder is reused, never recomputed; a failed
run is recorded in ``DIR/failed/<run_id>.json`` with its error, does not
stop the study and is tried again by the next sweep.

Nothing here imports Dask: :mod:`ecocacc.cli.sweep` schedules
:func:`execute_run` calls on a cluster.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import shutil
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from .errors import InputError, Problem

RESULT_COLUMNS = ("energy_kWh", "savings_pct", "savings_corrected_pct", "collision", "min_gap_m",
                  "fallback_steps", "infeasible_steps", "solve_ms_median")
SAFETY_COLUMNS = ("emergency_steps", "gap_rule_shortfall_m")
"""Read from each run's time series (controllers with an emergency monitor, i.e. a ``dmin_m``; None for
the others): the monitor's ``emergency`` steps (part of ``fallback_steps``), and how far the gap went
below dmin − 1 cm at a sample before the first whose measured state made that margin impossible
(``ecocacc.mpc.safety.first_impossible_sample``; 0 when the rule of issue 11 held)."""


class StudySpec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(min_length=1)
    description: str = ""
    scenarios: list[str] = Field(min_length=1, description="Scenario files, relative to the study file.")
    controllers: list[str] | None = Field(None, description="Subset of each scenario's controllers; the "
                                          "baseline always runs. null: all.")
    grid: dict[str, list[Any]] | None = Field(None, description="Dotted scenario paths -> values; cartesian product.")
    grids: list[dict[str, list[Any]]] | None = Field(None, description="Several grids; the union of their products.")
    seeds: list[int] | None = Field(None, description="Values of forecast.seed; every point runs with each.")

    @field_validator("grid", "grids", "seeds", "controllers")
    @classmethod
    def _non_empty(cls, v):
        if v is not None and len(v) == 0:
            raise ValueError("must not be empty (leave the key out instead)")
        return v

    def all_grids(self) -> list[dict[str, list[Any]]]:
        if self.grid is not None and self.grids is not None:
            raise ValueError("give either grid or grids, not both")
        return self.grids if self.grids is not None else [self.grid or {}]


@dataclass
class StudyRun:
    """One point of a study: a resolved scenario and where its run folder goes."""

    run_id: str
    scenario: str          # scenario name
    scenario_file: Path    # the study's scenario file it derives from
    raw: dict[str, Any]    # the scenario with overrides applied (trace path absolute)
    values: dict[str, Any]  # grid key -> resolved value
    seed: int
    grid_index: int
    controllers: list[str] = field(default_factory=list)
    cost: float = 0.0      # relative CPU cost estimate (:func:`cost_estimate`), to schedule the largest first


@dataclass
class Study:
    spec: StudySpec
    path: Path
    runs: list[StudyRun]          # one per point (several points can share a run_id)
    keys: list[str]               # every grid key, in order of appearance

    @property
    def name(self) -> str:
        return self.spec.name

    def unique_runs(self) -> dict[str, StudyRun]:
        out: dict[str, StudyRun] = {}
        for r in self.runs:
            out.setdefault(r.run_id, r)
        return out


# --------------------------------------------------------------------------- resolution
def set_path(raw: dict[str, Any], key: str, value: Any) -> None:
    """Set ``raw[a][b][c] = value`` for ``key = "a.b.c"``, creating mappings on the way.

    A vehicle given as a preset name becomes ``{preset: NAME}`` so that its
    fields can be swept. ValueError if the path runs through a non-mapping.
    """
    parts = key.split(".")
    node = raw
    for i, part in enumerate(parts[:-1]):
        nxt = node.get(part)
        if nxt is None:
            nxt = node[part] = {}
        elif isinstance(nxt, str) and i == 0 and part == "vehicle":
            nxt = node[part] = {"preset": nxt}
        elif not isinstance(nxt, dict):
            raise ValueError(f"{'.'.join(parts[:i + 1])} is {nxt!r}, not a mapping")
        node = nxt
    node[parts[-1]] = copy.deepcopy(value)


def get_path(data: Any, key: str) -> Any:
    node = data
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            raise KeyError(key)
        node = node[part]
    return node


def _file_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def resolve(raw: dict[str, Any], file: Path, scratch: Path):
    """Validate ``raw`` by :func:`ecocacc.scenario.load_scenario` (trace path absolute) and its forecast.

    Returns (scenario, resolved dict with defaults filled). The scenario is
    written to ``scratch/point.yaml`` to be loaded; an InputError names
    ``file`` (the study's scenario file it came from) instead.
    """
    from .forecast import make_forecast
    from .scenario import load_scenario

    point = Path(scratch) / "point.yaml"
    point.write_text(yaml.safe_dump(raw, sort_keys=False))
    try:
        sc = load_scenario(point)
        make_forecast(sc.spec.forecast, sc.trace, str(file))   # forecast times: multiples of Ts
    except InputError as exc:
        raise InputError(str(file), exc.key, exc.value, exc.accepted) from None
    resolved = sc.spec.model_dump(mode="json")
    resolved["controllers"] = {c: spec.model_dump(mode="json") for c, spec in sc.controllers.items()}
    return sc, resolved


def run_id_of(resolved: dict[str, Any], trace_file: Path) -> str:
    """Stable hash of a resolved scenario (the trace by its content, not its path)."""
    data = copy.deepcopy(resolved)
    data["target"]["trace"] = _file_digest(trace_file)
    data.pop("description", None)
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def cost_estimate(scenario) -> float:
    """Relative CPU cost of a run: steps × Σ per controller (an MPC's horizon in samples, an optimum 200, others 1).

    Only the order matters (largest tasks first, so that no worker is left with a long run at the end);
    a closed-loop MPC step costs roughly in proportion to its horizon.
    """
    weight = 0.0
    for spec in scenario.controllers.values():
        kind = getattr(spec, "type", "")
        if kind == "eco-cacc":
            weight += float(spec.horizon_s) / scenario.spec.ts_s
        elif kind == "offline-optimal":
            weight += 200.0
        else:
            weight += 1.0
    return float(scenario.trace.steps) * weight


def _random_forecast(resolved: dict[str, Any]) -> bool:
    fc = resolved.get("forecast") or {}
    return bool(fc.get("noise_std_mps", 0) or fc.get("dropout_prob", 0))


def load_study(path: str | Path) -> Study:
    """Read a study file, expand and validate every point before anything runs; InputError on a problem."""
    from .scenario import load_scenario, read_yaml

    path = Path(path)
    sname = str(path)
    if not path.is_file():
        raise InputError(sname, None, Problem("missing file"), "the path of an existing study YAML file")
    raw = read_yaml(path)
    try:
        spec = StudySpec.model_validate(raw)
        grids = spec.all_grids()
    except ValidationError as exc:
        from .scenario import _from_validation

        raise _from_validation(sname, exc) from None
    except ValueError as exc:
        raise InputError(sname, "grid", Problem("both grid and grids"), str(exc)) from None
    keys: list[str] = []
    for g in grids:
        for k, vals in g.items():
            if not isinstance(vals, list) or not vals:
                raise InputError(sname, f"grid.{k}", vals, "a non-empty list of values")
            if k.split(".")[0] in ("name", "baseline"):
                raise InputError(sname, f"grid.{k}", Problem("not sweepable"), "a path into target, ego, vehicle, "
                                 "ts_s, forecast, evaluator or controllers")
            if k not in keys:
                keys.append(k)
    seeds = spec.seeds or [None]
    with tempfile.TemporaryDirectory(prefix="ecocacc-study-") as scratch_dir:
        scratch = Path(scratch_dir)
        runs: list[StudyRun] = []
        for si, sfile in enumerate(spec.scenarios):
            scen_path = (path.parent / sfile).resolve()
            if not scen_path.exists():
                raise InputError(sname, f"scenarios[{si}]", sfile, f"an existing scenario file (looked for {scen_path})")
            base = read_yaml(scen_path)
            if "controllers" not in base or "target" not in base:
                raise InputError(sname, f"scenarios[{si}]", sfile, "a closed-loop scenario file (with target and controllers)")
            base_spec = load_scenario(scen_path).spec
            trace_file = (scen_path.parent / base_spec.target.trace).resolve()
            if not trace_file.exists():
                raise InputError(str(scen_path), "target.trace", base_spec.target.trace,
                                 f"an existing trace file (looked for {trace_file})")
            base = copy.deepcopy(base)
            base["target"]["trace"] = str(trace_file)
            # controllers: the requested subset and the baseline
            names = list(base["controllers"])
            if spec.controllers:
                unknown = [c for c in spec.controllers if c not in names]
                if unknown:
                    raise InputError(sname, "controllers", unknown[0],
                                     f"one of the controllers of {sfile}: {', '.join(names)}")
                keep = set(spec.controllers) | {base["baseline"]}
                base["controllers"] = {c: v for c, v in base["controllers"].items() if c in keep}
            # every grid key and value alone first, so that an error names the key that caused it
            for gi, g in enumerate(grids):
                for k, vals in g.items():
                    for v in vals:
                        trial = copy.deepcopy(base)
                        try:
                            set_path(trial, k, v)
                            resolve(trial, scen_path, scratch)
                        except (ValueError, InputError) as exc:
                            if isinstance(exc, InputError):
                                why = f"{exc.value}; expected {exc.accepted}" if isinstance(exc.value, Problem) \
                                    else exc.accepted
                                inner = f"{exc.key}: {why}"
                            else:
                                inner = str(exc)
                            raise InputError(sname, f"grid.{k}", v,
                                             f"a path and value that {sfile} accepts ({inner})") from None
            for gi, g in enumerate(grids):
                gkeys = list(g)
                for combo in itertools.product(*(g[k] for k in gkeys)):
                    for seed in seeds:
                        r = copy.deepcopy(base)
                        for k, v in zip(gkeys, combo):
                            set_path(r, k, v)
                        if seed is not None:
                            set_path(r, "forecast.seed", int(seed))
                        try:
                            rsc, resolved = resolve(r, scen_path, scratch)
                        except InputError as exc:
                            point = ", ".join(f"{k}={v!r}" for k, v in zip(gkeys, combo))
                            raise InputError(sname, f"grid ({point})", Problem(f"rejected by {sfile}: {exc}"),
                                             "values that work together") from None
                        if not _random_forecast(resolved):
                            resolved["forecast"]["seed"] = 0
                            set_path(r, "forecast.seed", 0)
                        values = {}
                        for k in keys:
                            try:
                                values[k] = get_path(resolved, k)
                            except KeyError:
                                try:
                                    values[k] = get_path(r, k)
                                except KeyError:
                                    values[k] = None
                        runs.append(StudyRun(run_id_of(resolved, trace_file), rsc.name, scen_path, r, values,
                                             int(seed if seed is not None else resolved["forecast"]["seed"]), gi,
                                             list(rsc.controllers), cost_estimate(rsc)))
    return Study(spec, path, runs, keys)


# --------------------------------------------------------------------------- running
def run_dir(out: Path, run_id: str) -> Path:
    return Path(out) / "runs" / run_id


def is_complete(out: Path, run_id: str) -> bool:
    from .rundir import load_run

    try:
        load_run(run_dir(out, run_id))
        return True
    except InputError:
        return False


def prepare(study: Study, out: Path) -> tuple[dict[str, StudyRun], dict[str, StudyRun]]:
    """Write each run's resolved scenario to DIR/scenarios/; (runs to do, completed runs reused)."""
    out = Path(out)
    (out / "scenarios").mkdir(parents=True, exist_ok=True)
    runs_dir = out / "runs"
    if runs_dir.exists():  # scratch folders of runs that were killed while being written
        for stale in runs_dir.glob(".*.tmp-*"):
            shutil.rmtree(stale, ignore_errors=True)
    todo, done = {}, {}
    for rid, r in study.unique_runs().items():
        f = out / "scenarios" / f"{rid}.yaml"
        if not f.exists():
            f.write_text(yaml.safe_dump(r.raw, sort_keys=False))
        (done if is_complete(out, rid) else todo)[rid] = r
    return todo, done


def execute_run(run_id: str, scenario_file: str, out: str, plots: bool = True) -> dict[str, Any]:
    """Run one resolved scenario into DIR/runs/<run_id>/ (a worker's task); never raises.

    Returns {run_id, status: ok | failed, error, wall_s}. A failure is also
    written to DIR/failed/<run_id>.json.
    """
    from .report import write_run
    from .runner import run_scenario
    from .scenario import load_scenario

    out_p = Path(out)
    t0 = time.perf_counter()
    failed = out_p / "failed" / f"{run_id}.json"
    try:
        sc = load_scenario(scenario_file)
        result = run_scenario(sc)
        write_run(result, run_dir(out_p, run_id), plots=plots)
        failed.unlink(missing_ok=True)
        return {"run_id": run_id, "status": "ok", "error": "", "wall_s": time.perf_counter() - t0}
    except Exception as exc:  # recorded, the study goes on
        res = record_failure(out_p, run_id, f"{type(exc).__name__}: {exc}", traceback.format_exc())
        res["wall_s"] = time.perf_counter() - t0
        return res


def record_failure(out: Path, run_id: str, error: str, trace: str = "") -> dict[str, Any]:
    """Write DIR/failed/<run_id>.json; the task result of a failed run."""
    failed = Path(out) / "failed" / f"{run_id}.json"
    failed.parent.mkdir(parents=True, exist_ok=True)
    failed.write_text(json.dumps({"run_id": run_id, "error": error, "traceback": trace}, indent=1))
    return {"run_id": run_id, "status": "failed", "error": error, "wall_s": float("nan")}


# --------------------------------------------------------------------------- collecting
def study_table(study: Study, out: Path) -> pd.DataFrame:
    """One row per point and controller (columns of DESIGN §6), read back from the run folders."""
    from .rundir import load_run

    out = Path(out)
    rows = []
    cache: dict[str, Any] = {}
    safety: dict[str, dict[str, dict[str, Any]]] = {}
    for r in study.runs:
        if r.run_id not in cache:
            try:
                cache[r.run_id] = load_run(run_dir(out, r.run_id)).summary
            except InputError:
                f = out / "failed" / f"{r.run_id}.json"
                err = json.loads(f.read_text())["error"] if f.exists() else "not run"
                cache[r.run_id] = err
        got = cache[r.run_id]
        if isinstance(got, dict) and r.run_id not in safety:
            safety[r.run_id] = safety_figures(run_dir(out, r.run_id), got)
        for c in r.controllers:
            row: dict[str, Any] = {"run_id": r.run_id, "scenario": r.scenario, "controller": c, "seed": r.seed}
            row.update(r.values)
            if isinstance(got, dict):
                s = got["runs"].get(c, {})
                for k in RESULT_COLUMNS:
                    row[k] = s.get(k)
                row.update(safety[r.run_id].get(c, dict.fromkeys(SAFETY_COLUMNS)))
                row["baseline"] = c == got.get("baseline")
                row["status"], row["error"] = "ok", ""
            else:
                for k in RESULT_COLUMNS + SAFETY_COLUMNS:
                    row[k] = None
                row["baseline"] = None
                row["status"], row["error"] = ("failed" if got != "not run" else "missing"), got
            row["grid"] = r.grid_index
            rows.append(row)
    df = pd.DataFrame(rows)
    for k in ("energy_kWh", "savings_pct", "savings_corrected_pct", "min_gap_m", "solve_ms_median",
              "gap_rule_shortfall_m"):
        df[k] = pd.to_numeric(df[k], errors="coerce").astype(float)
    for k in ("fallback_steps", "infeasible_steps", "emergency_steps"):
        df[k] = pd.to_numeric(df[k], errors="coerce").astype("Int64")
    df["collision"] = df["collision"].astype("boolean")
    for k in study.keys:  # mixed types (e.g. null and numbers) would not go into Parquet; lists do not group
        if (df[k].map(type).nunique() > 1 and not pd.api.types.is_numeric_dtype(df[k])) \
                or df[k].map(lambda x: isinstance(x, (list, dict))).any():
            df[k] = df[k].map(lambda x: x if x is None or isinstance(x, str) else json.dumps(x))
    return df


def _run_envelope(summary: dict[str, Any], vehicle):
    """The plant envelope the run's closed loops had (:func:`ecocacc.registry.run_envelope`), rebuilt from its
    summary's vehicle and evaluator parameters; None for a folder written before they were recorded."""
    from .params import PowerModelParams, VehiclePreset
    from .qss.envelope import plant_envelope
    from .qss.params import QSSParams

    if "evaluator_params" not in summary:
        return None
    preset = VehiclePreset(vehicle=vehicle, power_model=PowerModelParams(), evaluator=summary.get("evaluator_preset"))
    return plant_envelope(preset, QSSParams(**summary["evaluator_params"]), float(summary["ts_s"]))


def safety_figures(folder: Path, summary: dict[str, Any] | None = None) -> dict[str, dict[str, Any]]:
    """SAFETY_COLUMNS of every controller of one run folder that has a ``dmin_m`` (its emergency monitor).

    ``summary``: the folder's summary.json when the caller has already read it."""
    from .mpc.safety import GAP_TOLERANCE_M, first_impossible_sample
    from .mpc.spec import EcoCACCSpec
    from .params import VehicleParams

    folder = Path(folder)
    if summary is None:
        summary = json.loads((folder / "summary.json").read_text())
    raw = yaml.safe_load((folder / "scenario.yaml").read_text()) or {}
    vehicle = VehicleParams(**summary["vehicle_params"])
    envelope = _run_envelope(summary, vehicle)
    ts = pd.read_parquet(folder / "timeseries.parquet",
                         columns=["controller", "gap_m", "ego_speed_mps", "target_speed_mps", "command_source"])
    figures: dict[str, dict[str, Any]] = {}
    for name, spec in (raw.get("controllers") or {}).items():
        if not isinstance(spec, dict) or spec.get("type") != "eco-cacc":
            continue
        dmin = EcoCACCSpec.model_fields["dmin_m"].default if spec.get("dmin_m") is None else float(spec["dmin_m"])
        c = ts[ts["controller"] == name]
        if c.empty:
            continue
        margin = dmin - GAP_TOLERANCE_M
        gap = c["gap_m"].to_numpy(float)
        k = first_impossible_sample(gap, c["ego_speed_mps"].to_numpy(float), c["target_speed_mps"].to_numpy(float),
                                    float(summary["ts_s"]), margin, vehicle, envelope)
        upto = len(gap) if k is None else k
        figures[name] = {"emergency_steps": int((c["command_source"] == "emergency").sum()),
                         "gap_rule_shortfall_m": float(max(0.0, margin - gap[:upto].min())) if upto else 0.0}
    return figures


def eta_text(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{s:02d}s" if m else f"{s}s"


# --------------------------------------------------------------------------- figures
def _numeric(values: pd.Series) -> bool:
    return pd.api.types.is_numeric_dtype(values) and not pd.api.types.is_bool_dtype(values)


def plot_study(df: pd.DataFrame, keys: list[str], folder: Path) -> list[Path]:
    """Per grid key: savings at equal end state against the key, one line per scenario (and controller).

    Rows of the grids that sweep the key; the band is the spread (min to max)
    over seeds and the other keys of those grids; points with collisions are
    marked with a red cross and the largest fallback count is written beside
    each point where it is not zero.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    ok = df[(df["status"] == "ok") & (df["baseline"] == False)]  # noqa: E712 (nullable booleans)
    for key in keys:
        grids = sorted(ok.loc[ok[key].notna(), "grid"].unique())
        sub = ok[ok["grid"].isin([g for g in grids if _sweeps(df, g, key)])]
        if sub.empty:
            continue
        fig, ax = plt.subplots(figsize=(7, 4.2))
        numeric = _numeric(sub[key])
        cats = sorted(sub[key].astype(str).unique()) if not numeric else None
        for (scen, ctrl), g in sub.groupby(["scenario", "controller"], sort=True):
            agg = g.groupby(key)["savings_corrected_pct"].agg(["mean", "min", "max"])
            x = agg.index.to_numpy(dtype=float) if numeric else np.array([cats.index(str(v)) for v in agg.index])
            order = np.argsort(x)
            x = x[order]
            agg = agg.iloc[order]
            label = scen if sub["controller"].nunique() == 1 else f"{scen} / {ctrl}"
            line, = ax.plot(x, agg["mean"], "o-", label=label)
            if (agg["max"] > agg["min"]).any():
                ax.fill_between(x, agg["min"], agg["max"], color=line.get_color(), alpha=0.2)
            coll = g.groupby(key)["collision"].any().reindex(agg.index)
            if coll.any():
                ax.plot(x[coll.to_numpy(dtype=bool)], agg["mean"][coll.to_numpy(dtype=bool)], "rx", ms=11, mew=2,
                        label=f"{label}: collision")
            fb = g.groupby(key)["fallback_steps"].max().reindex(agg.index)
            for xi, yi, f in zip(x, agg["mean"], fb):
                if pd.notna(f) and f > 0:
                    ax.annotate(f"{int(f)} fb", (xi, yi), textcoords="offset points", xytext=(4, 4), fontsize=7)
        if cats is not None:
            ax.set_xticks(range(len(cats)), cats)
        ax.set_xlabel(key)
        ax.set_ylabel("savings at equal end state [%]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(f"savings against {key}\n(band: min-max over seeds and the grid's other values; 'fb': fallback steps)",
                     fontsize=8)
        fig.tight_layout()
        p = folder / f"savings_vs_{key.replace('.', '_')}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    return written


def _sweeps(df: pd.DataFrame, grid: int, key: str) -> bool:
    """Whether grid number ``grid`` varies ``key`` (a one-at-a-time grid holds the others at one value)."""
    vals = df.loc[df["grid"] == grid, key]
    return vals.astype(str).nunique() > 1
