"""Parameter studies (issue 11): validation, run ids, a CI-sized sweep on a 2-worker LocalCluster, resume.

The scenarios are cheap on purpose (fixed-gap controllers, short windows):
the machinery is what is tested here, not the Eco-CACC.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from click.testing import CliRunner

from ecocacc.cli import main
from ecocacc.errors import InputError
from ecocacc.study import load_study, study_table

from .paths import CONFIGS, ROOT, TRACES

DESIGN_COLUMNS = ["run_id", "scenario", "controller", "seed", "energy_kWh", "savings_pct", "savings_corrected_pct",
                  "collision", "min_gap_m", "fallback_steps", "infeasible_steps", "solve_ms_median", "status", "error"]


def write_study(tmp: Path, window=(300, 320), grid=None, seeds=(1, 2), name="tiny-study") -> Path:
    (tmp / "scen.yaml").write_text(yaml.safe_dump({
        "name": "tiny",
        "target": {"trace": str(TRACES / "hwfet.csv"), "window_s": list(window), "initial_gap_m": 12},
        "baseline": "acc",
        "controllers": {"acc": {"type": "fixed-gap", "gap_m": 12}, "near": {"type": "fixed-gap", "gap_m": 8},
                        "far": {"type": "fixed-gap", "gap_m": 16}},
    }))
    study = {"name": name, "scenarios": ["scen.yaml"], "controllers": ["near"],
             "grid": grid or {"controllers.near.gap_m": [6, 10], "forecast.noise_std_mps": [0, 0.3]}}
    if seeds:
        study["seeds"] = list(seeds)
    f = tmp / "study.yaml"
    f.write_text(yaml.safe_dump(study, sort_keys=False))
    return f


def test_points_run_ids_and_seed_collapse(tmp_path):
    st = load_study(write_study(tmp_path))
    assert len(st.runs) == 8                        # 2 gaps x 2 noise levels x 2 seeds
    ids = [r.run_id for r in st.runs]
    assert len(set(ids)) == 6                       # noise 0: the seed changes nothing, one run for both seeds
    assert [r.run_id for r in load_study(tmp_path / "study.yaml").runs] == ids   # stable
    r0 = st.runs[0]
    assert set(r0.controllers) == {"acc", "near"}   # subset plus the baseline
    assert r0.values == {"controllers.near.gap_m": 6.0, "forecast.noise_std_mps": 0.0}
    noisy = [r for r in st.runs if r.values["forecast.noise_std_mps"] > 0]
    assert {r.seed for r in noisy} == {1, 2} and len({r.run_id for r in noisy}) == 4


def test_grids_union_and_resolved_values(tmp_path):
    f = write_study(tmp_path, seeds=None)
    data = yaml.safe_load(f.read_text())
    del data["grid"]
    data["grids"] = [{"controllers.near.gap_m": [6, 8]}, {"forecast.type": ["perfect", "constant-speed"]}]
    f.write_text(yaml.safe_dump(data))
    st = load_study(f)
    assert len(st.runs) == 4 and len({r.run_id for r in st.runs}) == 3   # gap 8 + perfect is the base point twice
    assert st.keys == ["controllers.near.gap_m", "forecast.type"]
    # keys a grid does not sweep hold the scenario's resolved value
    assert [r.values["forecast.type"] for r in st.runs[:2]] == ["perfect", "perfect"]
    assert [r.values["controllers.near.gap_m"] for r in st.runs[2:]] == [8.0, 8.0]


@pytest.mark.parametrize("grid, fragment", [
    ({"controllers.near.gap_mm": [6]}, "grid.controllers.near.gap_mm: 6 is not accepted; a path and value that "
                                       "scen.yaml accepts (controllers.near.gap_mm: unknown key"),
    ({"forecast.nois_std_mps": [0.1]}, "grid.forecast.nois_std_mps: 0.1 is not accepted"),
    ({"forecast.delay_s": [0.25]}, "forecast.delay_s: a multiple of ts_s = 0.1 s"),
    ({"controllers.near.gap_m": [-3]}, "grid.controllers.near.gap_m: -3 is not accepted"),
    ({"controllers.nope.gap_m": [3]}, "grid.controllers.nope.gap_m"),
    ({"controllers.near.gap_m": 3}, "grid.controllers.near.gap_m"),
])
def test_bad_grid_keys_are_one_clear_error_before_anything_runs(tmp_path, grid, fragment):
    f = write_study(tmp_path, grid=grid)
    out = tmp_path / "out"
    res = CliRunner().invoke(main, ["sweep", str(f), "-o", str(out)])
    assert res.exit_code == 2, res.output
    assert res.output.count("\n") == 1 and res.output.startswith(f"Error: {f}: ")
    assert fragment in res.output
    assert not out.exists()


def test_unknown_controller_subset(tmp_path):
    f = write_study(tmp_path)
    data = yaml.safe_load(f.read_text())
    data["controllers"] = ["eco"]
    f.write_text(yaml.safe_dump(data))
    with pytest.raises(InputError, match=r"study.yaml: controllers: 'eco' is not accepted; one of the controllers"):
        load_study(f)


def test_ci_study_end_to_end_on_two_workers(tmp_path):
    """≤ 8 runs on a LocalCluster of 2 worker processes; rerun reuses all; same seeds give the same energies."""
    f = write_study(tmp_path)
    out = tmp_path / "out"
    r = CliRunner().invoke(main, ["sweep", str(f), "-o", str(out), "--workers", "2"])
    assert r.exit_code == 0, r.output
    assert "8 points, 6 distinct runs, 0 reused, 6 to run" in r.output
    df = pd.read_parquet(out / "study.parquet")
    assert list(df.columns[:4]) == DESIGN_COLUMNS[:4]
    assert set(DESIGN_COLUMNS) | {"controllers.near.gap_m", "forecast.noise_std_mps"} <= set(df.columns)
    assert len(df) == 16 and (df["status"] == "ok").all() and not df["collision"].any()
    assert len(list((out / "runs").iterdir())) == 6
    for rid in df["run_id"].unique():       # normal run folders
        assert (out / "runs" / rid / "summary.json").exists() and (out / "runs" / rid / "plots").is_dir()
    assert sorted(p.name for p in (out / "plots").iterdir()) == [
        "savings_vs_controllers_near_gap_m.png", "savings_vs_forecast_noise_std_mps.png"]
    near = df[df["controller"] == "near"].set_index(["controllers.near.gap_m", "forecast.noise_std_mps", "seed"])
    # the gap changes the energy; noise makes the ACC chase it; different seeds differ, noise-free ones do not
    assert near.loc[(6.0, 0.0, 1), "energy_kWh"] == near.loc[(6.0, 0.0, 2), "energy_kWh"]
    assert near.loc[(6.0, 0.3, 1), "energy_kWh"] != near.loc[(6.0, 0.3, 2), "energy_kWh"]
    assert near.loc[(6.0, 0.0, 1), "energy_kWh"] != near.loc[(10.0, 0.0, 1), "energy_kWh"]
    assert (df.loc[df["baseline"], "savings_pct"].isna()).all()
    # rerun: nothing recomputed, same table
    stamp = {p.name: (p / "summary.json").stat().st_mtime_ns for p in (out / "runs").iterdir()}
    r2 = CliRunner().invoke(main, ["sweep", str(f), "-o", str(out)])
    assert r2.exit_code == 0 and "6 reused, 0 to run" in r2.output
    assert stamp == {p.name: (p / "summary.json").stat().st_mtime_ns for p in (out / "runs").iterdir()}
    pd.testing.assert_frame_equal(pd.read_parquet(out / "study.parquet"), df)
    # every run computed again elsewhere, in this process: a study.parquet with identical energies (same seeds)
    from ecocacc.study import execute_run

    out2 = tmp_path / "again"
    for rid in df["run_id"].unique():
        assert execute_run(rid, str(out / "scenarios" / f"{rid}.yaml"), str(out2), False)["status"] == "ok"
    again = study_table(load_study(f), out2)
    assert again["energy_kWh"].tolist() == df["energy_kWh"].tolist()
    pd.testing.assert_series_equal(again["savings_corrected_pct"], df["savings_corrected_pct"], rtol=0, atol=0)
    rid = near.loc[(6.0, 0.3, 2), "run_id"]
    assert json.loads((out2 / "runs" / rid / "summary.json").read_text())["runs"]["near"]["energy_kWh"] \
        == near.loc[(6.0, 0.3, 2), "energy_kWh"]


def test_failed_run_is_recorded_and_does_not_stop_the_study(tmp_path):
    from ecocacc.study import execute_run, prepare

    f = write_study(tmp_path, grid={"controllers.near.gap_m": [6, 10]}, seeds=None)
    st = load_study(f)
    out = tmp_path / "out"
    todo, done = prepare(st, out)
    assert len(todo) == 2 and not done
    bad, good = list(todo)
    (out / "scenarios" / f"{bad}.yaml").write_text("name: [broken\n")
    assert execute_run(bad, str(out / "scenarios" / f"{bad}.yaml"), str(out), False)["status"] == "failed"
    assert execute_run(good, str(out / "scenarios" / f"{good}.yaml"), str(out), False)["status"] == "ok"
    df = study_table(st, out)
    failed = df[df["run_id"] == bad]
    assert (failed["status"] == "failed").all() and failed["error"].str.contains("InputError").all()
    assert (df[df["run_id"] == good]["status"] == "ok").all()
    assert (out / "failed" / f"{bad}.json").exists()


def _completed(out: Path) -> dict[str, int]:
    runs = out / "runs"
    if not runs.exists():
        return {}
    return {p.name: (p / "summary.json").stat().st_mtime_ns for p in runs.iterdir()
            if not p.name.startswith(".") and (p / "summary.json").exists()}


def _sweep_cmd(study: Path, out: Path) -> list[str]:
    return [sys.executable, "-m", "ecocacc", "sweep", str(study), "-o", str(out), "--workers", "1", "--no-run-plots"]


def _interrupt_once(study: Path, out: Path, sig, env) -> str:
    """Start a sweep, send ``sig`` once one more run has completed, return its log (exit status 130)."""
    start = len(_completed(out))
    proc = subprocess.Popen(_sweep_cmd(study, out), cwd=study.parent, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 240
    while len(_completed(out)) <= start and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)
    assert proc.poll() is None, proc.communicate()[0]      # still running: the interrupt is real
    proc.send_signal(sig)
    log, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, log
    assert "interrupted" in log and not (out / "study.parquet").exists()
    return log


@pytest.mark.slow
def test_resume_after_real_interrupts(tmp_path):
    """SIGTERM, then SIGINT, while runs are going; the next sweep computes only the missing runs (slow: ~1 min)."""
    f = write_study(tmp_path, window=(0, 300), grid={"controllers.near.gap_m": [4, 6, 8, 10, 11]}, seeds=None)
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    _interrupt_once(f, out, signal.SIGTERM, env)
    first = _completed(out)
    log = _interrupt_once(f, out, signal.SIGINT, env)
    assert f"{len(first)} reused" in log
    before = _completed(out)
    assert len(first) < len(before) < 5 and all(before[k] == v for k, v in first.items()), log
    res = subprocess.run(_sweep_cmd(f, out), cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert f"5 distinct runs, {len(before)} reused, {5 - len(before)} to run" in res.stderr
    assert res.stderr.count("] ") == 5 - len(before)        # one progress line per run computed
    after = _completed(out)
    assert len(after) == 5 and all(after[k] == v for k, v in before.items())   # never recomputed
    df = pd.read_parquet(out / "study.parquet")
    assert len(df) == 10 and (df["status"] == "ok").all()
    assert not list((out / "runs").glob(".*"))     # no scratch folders left behind


def test_bundled_studies_load():
    st = load_study(CONFIGS / "studies" / "forecast_robustness.yaml")
    scen = {r.scenario for r in st.runs}
    assert scen == {"highway1", "urban"}
    assert {"controllers.eco.horizon_s", "forecast.delay_s", "forecast.dropout_prob", "forecast.type",
            "forecast.noise_std_mps"} <= set(st.keys)
    for r in st.runs:
        assert set(r.controllers) == {"acc", "eco"}
    vals = {k: sorted({r.values[k] for r in st.runs}) for k in st.keys if k != "forecast.type"}
    assert vals["controllers.eco.horizon_s"][0] == 2 and vals["controllers.eco.horizon_s"][-1] == 12
    assert vals["forecast.delay_s"] == [0.0, 0.5, 1.0] and vals["forecast.dropout_prob"] == [0.0, 0.25, 0.5]
    assert vals["forecast.noise_std_mps"] == [0.0, 0.5, 1.0]
    # delay and loss with a forecast they can spoil (a perfect plan, however old, still tells the future)
    assert {r.values["forecast.type"] for r in st.runs if r.values["forecast.delay_s"] > 0
            or r.values["forecast.dropout_prob"] > 0} == {"constant-acceleration"}
    assert {r.seed for r in st.runs if r.values["forecast.dropout_prob"] > 0} == {1, 2, 3}
    assert {r.seed for r in st.runs if r.values["forecast.noise_std_mps"] > 0} == {1, 2, 3}
    assert len(st.unique_runs()) == 42


def test_report_of_a_study_and_of_a_run(tmp_path):
    import base64

    from ecocacc.html_report import make_report

    from ecocacc.study import execute_run, plot_study, prepare

    f = write_study(tmp_path, grid={"forecast.noise_std_mps": [0, 0.3]}, seeds=[1])
    out = tmp_path / "out"
    st = load_study(f)
    todo, _ = prepare(st, out)        # what a sweep does, in this process (no cluster: quicker)
    for rid in todo:
        assert execute_run(rid, str(out / "scenarios" / f"{rid}.yaml"), str(out))["status"] == "ok"
    study_table(st, out).to_parquet(out / "study.parquet")
    plot_study(study_table(st, out), st.keys, out / "plots")
    r = CliRunner().invoke(main, ["report", str(out)])
    assert r.exit_code == 0 and (out / "report.html").exists()
    page = (out / "report.html").read_text()
    df = pd.read_parquet(out / "study.parquet")
    assert "Savings against forecast.noise_std_mps" in page and page.count("data:image/png;base64,") == 1
    png = (out / "plots" / "savings_vs_forecast_noise_std_mps.png").read_bytes()
    assert base64.b64encode(png).decode() in page                       # the figure itself, embedded
    noisy = df[(df["controller"] == "near") & (df["forecast.noise_std_mps"] == 0.3)]["savings_corrected_pct"]
    assert f"{noisy.mean():.2f}" in page                                # the table's numbers are the study's
    run = out / "runs" / df["run_id"].iloc[0]
    rpage = make_report(run)
    assert "ecocacc run: tiny" in rpage and rpage.count("data:image/png;base64,") == len(list((run / "plots").glob("*.png")))
    bad = CliRunner().invoke(main, ["report", str(tmp_path)])
    assert bad.exit_code == 2 and "neither summary.json nor study.parquet" in bad.output


def test_sweep_on_an_existing_scheduler_runs_the_largest_first(tmp_path):
    """--scheduler ADDRESS: the study runs on a cluster that was already there (here one in-process worker).

    With one worker the log lines are the execution order: the longest window first, whatever the file's order.
    """
    from dask.distributed import LocalCluster

    windows = [[300, 305], [300, 340], [300, 320]]
    f = write_study(tmp_path, grid={"target.window_s": windows}, seeds=None)
    st = load_study(f)
    assert [r.cost for r in st.runs] == [2 * 50.0, 2 * 400.0, 2 * 200.0]   # steps x (near + the baseline)
    out = tmp_path / "out"
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address="127.0.0.1:0") as cluster:
        r = CliRunner().invoke(main, ["sweep", str(f), "-o", str(out), "--scheduler", cluster.scheduler_address,
                                      "--no-run-plots"])
        assert r.exit_code == 0, r.output
        assert len(cluster.scheduler.workers) == 1           # the cluster is still up: not ours to close
    df = pd.read_parquet(out / "study.parquet")
    assert len(df) == 6 and (df["status"] == "ok").all()
    done = [ln.split()[1] for ln in r.output.splitlines() if ln.startswith("[")]
    assert done == [st.runs[1].run_id, st.runs[2].run_id, st.runs[0].run_id]


def test_cost_estimate_grows_with_the_mpc_horizon(tmp_path):
    f = write_study(tmp_path, grid={"controllers.near.gap_m": [6]}, seeds=None)
    data = yaml.safe_load((tmp_path / "scen.yaml").read_text())
    data["controllers"]["eco"] = {"type": "eco-cacc", "horizon_s": 10}
    (tmp_path / "scen.yaml").write_text(yaml.safe_dump(data))
    study = yaml.safe_load(f.read_text())
    study["controllers"] = ["eco"]
    study["grid"] = {"controllers.eco.horizon_s": [2, 10]}
    f.write_text(yaml.safe_dump(study))
    short, long_ = load_study(f).runs
    assert short.cost == 200 * (20 + 1) and long_.cost == 200 * (100 + 1)   # 200 steps x (N + the baseline)


def test_local_workers_do_single_threaded_math():
    """Two workers must not each start a pool of BLAS/OpenMP threads on the same cores."""
    from ecocacc.cli.sweep import THREAD_ENV, _client

    client, cluster = _client(1, None)
    try:
        seen = client.run(lambda: {k: os.environ.get(k) for k in THREAD_ENV})
    finally:
        client.close()
        cluster.close()
    assert list(seen.values()) == [THREAD_ENV]
    assert {"OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"} <= set(THREAD_ENV)


def test_safety_columns_read_the_margin_rule_from_the_time_series(tmp_path):
    """emergency_steps and gap_rule_shortfall_m of a run folder, on a hand-made time series (exact values)."""
    from ecocacc.params import VehicleParams
    from ecocacc.study import safety_figures

    n = 50
    gap = np.full(n, 2.5)
    gap[20] = 1.985                                   # 5 mm below dmin − 1 cm, the state allowing the margin
    ts = pd.DataFrame({"controller": ["eco"] * n + ["acc"] * n, "gap_m": np.r_[gap, np.full(n, 1.0)],
                       "ego_speed_mps": 10.0, "target_speed_mps": 10.0,
                       "command_source": (["ok"] * 10 + ["emergency"] * 3 + ["ok"] * 37) + ["ok"] * n})
    ts.to_parquet(tmp_path / "timeseries.parquet")
    (tmp_path / "summary.json").write_text(json.dumps({"ts_s": 0.1, "vehicle_params": VehicleParams().model_dump()}))
    (tmp_path / "scenario.yaml").write_text(yaml.safe_dump({"controllers": {
        "acc": {"type": "fixed-gap", "gap_m": 12}, "eco": {"type": "eco-cacc"}}}))
    got = safety_figures(tmp_path)
    assert set(got) == {"eco"}                        # the fixed-gap ACC has no monitor and no dmin
    assert got["eco"]["emergency_steps"] == 3
    assert got["eco"]["gap_rule_shortfall_m"] == pytest.approx(0.005, abs=1e-12)
    # the same dip right after a sample from which even full braking could not keep the margin: not counted
    ts.loc[19, ["gap_m", "ego_speed_mps", "target_speed_mps"]] = [2.0, 30.0, 0.0]
    ts.to_parquet(tmp_path / "timeseries.parquet")
    assert safety_figures(tmp_path)["eco"]["gap_rule_shortfall_m"] == 0.0
    (tmp_path / "scenario.yaml").write_text(yaml.safe_dump({"controllers": {"eco": {"type": "eco-cacc", "dmin_m": 1.5}}}))
    ts.loc[19, ["gap_m", "ego_speed_mps", "target_speed_mps"]] = [2.5, 10.0, 10.0]
    ts.to_parquet(tmp_path / "timeseries.parquet")
    assert safety_figures(tmp_path)["eco"]["gap_rule_shortfall_m"] == 0.0        # dmin 1.5 m: 1.985 m is fine
