"""Time-gap ACC, IDM, CACC and SUMO's models (issue 12): laws, equilibria, collisions, compare --baseline."""

from __future__ import annotations

import importlib.util
import json
import math
import sys

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from ecocacc.acc.cacc import CACC, CACCSpec
from ecocacc.acc.idm import IDM, IDMSpec, idm_acceleration_mps2
from ecocacc.acc.time_gap import TimeGapACC, TimeGapSpec, xiao_margin_m
from ecocacc.cli import main
from ecocacc.closedloop import simulate
from ecocacc.forecast import PerfectForecast
from ecocacc.params import preset
from ecocacc.runner import run_scenario
from ecocacc.scenario import load_scenario, parse_controller
from ecocacc.traces import trace_from_arrays

from .paths import CONFIGS, TRACES, closed_loop_scenarios

HAVE_SUMO = importlib.util.find_spec("libsumo") is not None
NEW = {"tgap": {"type": "time-gap"}, "idm": {"type": "idm"}, "cacc": {"type": "cacc"}}
SUMO = {f"sumo_{m.lower()}": {"type": "sumo", "model": m} for m in ("IDM", "ACC", "CACC", "Krauss")}


# -- the laws --------------------------------------------------------------------

def test_idm_exact_cases():
    s = IDMSpec()
    assert idm_acceleration_mps2(s, 1e9, 0.0, 0.0) == pytest.approx(s.a_max_mps2)  # free road, at rest: a
    assert idm_acceleration_mps2(s, 1e9, s.v0_mps, s.v0_mps) == pytest.approx(0.0, abs=1e-9)  # at v0: none
    assert idm_acceleration_mps2(s, s.s0_m, 0.0, 0.0) == pytest.approx(0.0, abs=1e-12)  # jam gap at rest: none
    # gap = s* at the desired speed halved: a·(1 − (1/2)^4 − 1)
    v = s.v0_mps / 2
    s_star = s.s0_m + v * s.time_gap_s
    assert idm_acceleration_mps2(s, s_star, v, v) == pytest.approx(-s.a_max_mps2 / 16)


def test_xiao_margin_continuous():
    assert xiao_margin_m(10.0) == 2.0 and xiao_margin_m(20.0) == 0.0
    assert 75 / 10.8 - 5 == pytest.approx(1.944, abs=1e-3) and xiao_margin_m(15.0) == pytest.approx(0.0)


def _behind_constant(ctrl, v=20.0, gap0=12.0, seconds=150.0):
    pr = preset("thesis")
    tr = trace_from_arrays([0, seconds], [v, v], 0.1)
    return simulate(ctrl, tr, pr, PerfectForecast(tr), gap0, v).columns


@pytest.mark.parametrize("kind", ["tgap", "idm", "cacc"])
def test_equilibrium_gap_behind_constant_speed(kind):
    """Behind a target at 20 m/s each law settles on its own equilibrium gap (exact answers)."""
    p, v = preset("thesis").vehicle, 20.0
    if kind == "tgap":
        sp = TimeGapSpec()
        ctrl, expect = TimeGapACC("x", sp, p, 0.1), sp.standstill_m + sp.time_gap_s * v
    elif kind == "cacc":
        sp = CACCSpec()
        ctrl, expect = CACC("x", sp, p, 0.1), sp.standstill_m + sp.time_gap_s * v
    else:
        sp = IDMSpec()
        ctrl = IDM("x", sp, p, 0.1)
        # dv/dt = 0 at Δv = 0: s = s*(v) / sqrt(1 − (v/v0)^δ)
        expect = (sp.s0_m + v * sp.time_gap_s) / math.sqrt(1 - (v / sp.v0_mps) ** sp.delta)
    c = _behind_constant(ctrl, v)
    assert c["gap_m"][-1] == pytest.approx(expect, abs=0.05)
    assert c["ego_speed_mps"][-1] == pytest.approx(v, abs=0.01)
    assert c["gap_m"].min() > 0


def test_cacc_feedforward_keeps_the_gap_while_the_target_accelerates():
    """With the target's acceleration fed forward the CACC tracks r + h·v during a ramp; without, it lags."""
    pr = preset("thesis")
    sp = CACCSpec()
    tr = trace_from_arrays([0, 30, 40, 70], [15, 15, 25, 25], 0.1)  # 1 m/s² for 10 s
    errs = {}
    for name, sp_ in (("cacc", sp), ("no-ff", sp)):
        ctrl = CACC("x", sp_, pr.vehicle, 0.1)
        if name == "no-ff":
            ctrl_step = ctrl.step

            def step(t, obs, ctrl=ctrl, ctrl_step=ctrl_step):
                ctrl.prev = None if ctrl.prev is None else (ctrl.prev[0], obs.target_speed_mps)  # hide u_target
                return ctrl_step(t, obs)

            ctrl.step = step
        c = simulate(ctrl, tr, pr, PerfectForecast(tr), sp.standstill_m + sp.time_gap_s * 15, 15.0).columns
        errs[name] = np.abs(c["gap_m"] - (sp.standstill_m + sp.time_gap_s * c["ego_speed_mps"])).max()
    assert errs["cacc"] < 0.5 * errs["no-ff"], errs


# -- collision-free on every bundled scenario ------------------------------------------

def _run_new(name: str, extra: dict) -> dict[str, np.ndarray]:
    """Gap trace of every new-type controller of configs/NAME (its own and ``extra``), without the baseline."""
    from ecocacc.forecast import make_forecast
    from ecocacc.runner import build_controller

    f = CONFIGS / name
    sc = load_scenario(f)
    for n, raw in extra.items():
        sc.controllers.setdefault(n, parse_controller(str(f), n, raw))
    types = {r["type"] for r in extra.values()}
    fc = make_forecast(sc.spec.forecast.type, sc.trace)
    return {n: simulate(build_controller(sc, n), sc.trace, sc.preset, fc, sc.spec.target.initial_gap_m,
                        sc.spec.ego.initial_speed_mps).columns["gap_m"]
            for n in sc.controllers if sc.controllers[n].type in types}


FULL_CYCLES = {"hwfet.yaml", "udds.yaml", "urban.yaml"}
SHORT = [n for n in closed_loop_scenarios() if n not in FULL_CYCLES]


def _check_collision_free(name):
    extra = {**NEW, **(SUMO if HAVE_SUMO else {})}
    gaps = _run_new(name, extra)
    assert {"tgap", "idm", "cacc"} <= set(gaps)
    for n, gap in gaps.items():
        assert gap.min() > 0.5, (name, n, gap.min())


def test_collision_free_sudden_brake():
    _check_collision_free("sudden_brake.yaml")


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(FULL_CYCLES) + [n for n in SHORT if n != "sudden_brake.yaml"])
def test_collision_free_every_bundled_scenario(name):
    """Every new controller on every other bundled scenario (5-6 min in all on 2 busy cores, UDDS and HWFET most of it)."""
    _check_collision_free(name)


def test_bundled_scenarios_have_the_user_baselines():
    for name in closed_loop_scenarios():
        doc = yaml.safe_load((CONFIGS / name).read_text())["controllers"]
        assert doc.get("tgap") == {"type": "time-gap", "time_gap_s": 1.5}, name
        assert doc.get("idm") == {"type": "idm"}, name


# -- compare --baseline -------------------------------------------------------------

SCEN = {"name": "mini", "target": {"trace": str(TRACES / "hwfet.csv"), "window_s": [300, 360], "initial_gap_m": 12},
        "baseline": "acc", "controllers": {"acc": {"type": "fixed-gap"}, **NEW}}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("base")
    (d / "s.yaml").write_text(yaml.safe_dump(SCEN))
    res = CliRunner().invoke(main, ["simulate", str(d / "s.yaml"), "-o", str(d / "run"), "-q"])
    assert res.exit_code == 0, res.output
    return d / "run"


def test_rebaselined_savings_equal_simulates_for_the_own_baseline(run_dir):
    from ecocacc.analysis import rebaselined_savings
    from ecocacc.rundir import load_run

    run = load_run(run_dir)
    again = rebaselined_savings(run, "acc")
    for name, r in run.summary["runs"].items():
        if name != "acc":
            assert again[name]["savings_pct"] == pytest.approx(r["savings_pct"], rel=1e-9)
            assert again[name]["savings_corrected_pct"] == pytest.approx(r["savings_corrected_pct"], rel=1e-9)


@pytest.mark.parametrize("base", ["acc", "tgap", "idm", "cacc"])
def test_compare_baseline_any_controller(run_dir, base):
    res = CliRunner().invoke(main, ["compare", str(run_dir), "--baseline", base, "--format", "json"])
    assert res.exit_code == 0, res.output
    rows = {r["controller"]: r for r in json.loads(res.output)}
    summary = json.loads((run_dir / "summary.json").read_text())["runs"]
    e_b = summary[base]["energy_kWh"]
    for name, r in rows.items():
        assert r["baseline_controller"] == base
        if name == base:
            assert r["baseline"] and r["savings_pct"] is None and r["savings_corrected_pct"] is None
        else:
            assert r["savings_pct"] == pytest.approx(100 * (e_b - summary[name]["energy_kWh"]) / e_b)
            assert r["savings_corrected_pct"] is not None


def test_compare_unknown_baseline_one_line(run_dir):
    res = CliRunner().invoke(main, ["compare", str(run_dir), "--baseline", "nope"])
    assert res.exit_code == 2
    assert res.output.count("\n") == 1 and "'nope'" in res.output and all(n in res.output for n in ("acc", "tgap", "idm", "cacc"))


def test_compare_column_order(run_dir):
    table = CliRunner().invoke(main, ["compare", str(run_dir)]).output.splitlines()[0]
    i_eq, i_raw, i_model = (table.index(h) for h in ("savings % (equal end state)", "raw %", "own model %"))
    assert i_eq < i_raw < i_model
    row = json.loads(CliRunner().invoke(main, ["compare", str(run_dir), "--format", "json"]).output)[1]
    keys = list(row)
    assert keys.index("savings_corrected_pct") < keys.index("savings_pct") < keys.index("model_savings_pct")


# -- the sumo controller without the extra ----------------------------------------------

def test_sumo_without_extra_one_line(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "libsumo", None)  # import libsumo now raises ImportError
    doc = {**SCEN, "controllers": {"acc": {"type": "fixed-gap"}, "s": {"type": "sumo", "model": "IDM"}}}
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(doc))
    res = CliRunner().invoke(main, ["simulate", str(tmp_path / "s.yaml"), "-o", str(tmp_path / "out"), "-q"])
    assert res.exit_code == 2, res.output
    assert res.output.count("\n") == 1 and "ecocacc[sumo]" in res.output and "controllers.s.type" in res.output
    assert not (tmp_path / "out").exists()


@pytest.mark.skipif(not HAVE_SUMO, reason="the optional extra ecocacc[sumo] is not installed")
def test_sumo_rejects_a_misspelt_attribute(tmp_path):
    doc = {**SCEN, "controllers": {"acc": {"type": "fixed-gap"}, "s": {"type": "sumo", "model": "IDM", "params": {"tauu": 1}}}}
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(doc))
    res = CliRunner().invoke(main, ["simulate", str(tmp_path / "s.yaml"), "-o", str(tmp_path / "out"), "-q"])
    assert res.exit_code == 2, res.output
    assert res.output.count("\n") == 1 and "controllers.s.params" in res.output and "tauu" in res.output


def test_baseline_table_script(run_dir):
    import importlib.util as iu

    from .paths import ROOT

    spec = iu.spec_from_file_location("baseline_table", ROOT / "scripts" / "baseline_table.py")
    mod = iu.module_from_spec(spec)
    spec.loader.exec_module(mod)
    lines = mod.table([run_dir], subjects=("cacc",)).splitlines()
    assert lines[0] == "| scenario | controller | vs `acc` | vs `idm` | vs `tgap` |"
    rows = json.loads(CliRunner().invoke(main, ["compare", str(run_dir), "--baseline", "tgap", "--format", "json"]).output)
    cacc = next(r for r in rows if r["controller"] == "cacc")
    assert f"{cacc['savings_corrected_pct']:.1f} % ({cacc['savings_pct']:.1f} %)" == lines[2].split(" | ")[4].removesuffix(" |")
