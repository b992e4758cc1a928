"""Offline benchmark (thesis ch. 5): Pontryagin optimality, agreement of PMP/DP/NLP, config, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from ecocacc.cli import main
from ecocacc.errors import InputError
from ecocacc.offline.dp import solve_dp, split_inputs
from ecocacc.offline.nlp import solve_nlp
from ecocacc.offline.pmp import PmpModel, solve_pmp
from ecocacc.offline.problem import DpGrid, DpSpec, NlpSpec, config_from_dict, load_config
from ecocacc.offline.run import run_offline

from .paths import CONFIGS

COARSE = DpGrid(speed_points=61, position_points=201, accel_points=41, time_step_s=0.5)


@pytest.fixture(scope="module")
def bench():
    return load_config(CONFIGS / "offline_200m_24s.yaml").problem


@pytest.fixture(scope="module")
def pmp(bench):
    return solve_pmp(bench, t_eval=np.linspace(0, 24, 24001))


@pytest.fixture(scope="module")
def tight():
    return load_config(CONFIGS / "offline_tight.yaml").problem


def test_pmp_meets_terminal_conditions(bench, pmp):
    assert pmp.success, pmp.message
    ds, dv = pmp.terminal_errors(bench)
    assert abs(ds) < 1e-6 and abs(dv) < 1e-6
    assert pmp.pos_m[0] == 0 and pmp.speed_mps[0] == 0
    assert np.all(pmp.speed_mps >= -1e-9)


def test_pmp_costate_equations_hold(bench, pmp):
    """dλv/dt = −∂H/∂v = −(b1·k·T + b0·k + λs) along the solution (central differences)."""
    m = PmpModel(bench)
    t, lam = pmp.t_s, pmp.extra["costate_v"]
    dl = np.gradient(lam, t)
    rhs = -(m.b1 * m.k * pmp.torque_Nm + m.b0 * m.k + pmp.extra["lambda_s"])
    inner = slice(2, -2)
    err = np.abs(dl - rhs)[inner]
    assert np.max(err) < 1e-5 * np.max(np.abs(rhs)), f"largest costate residual {np.max(err):.3g}"
    # and the state equations: dv/dt matches the model's acceleration
    per_nm = m.h1
    eff = np.where(pmp.torque_Nm > 0, m.eta, 1 / m.eta)
    acc = per_nm * eff * pmp.torque_Nm - m.h0 - pmp.brake_N / bench.vehicle.mass_kg
    dv = np.gradient(pmp.speed_mps, t)
    jump = np.abs(np.diff(acc)) > 1e-3  # the brake's switch-on
    smooth = np.ones_like(acc, dtype=bool)
    for j in np.flatnonzero(jump):
        smooth[max(j - 2, 0):j + 3] = False
    smooth[:2] = smooth[-2:] = False
    assert np.max(np.abs(dv - acc)[smooth]) < 1e-4


def test_pmp_inputs_minimise_the_hamiltonian(bench, pmp):
    """The switching functions: at every sample, T* and w* minimise H over the admissible set."""
    m = PmpModel(bench)
    T_grid = np.linspace(m.tmin, m.tmax, 4001)
    lam_v = pmp.extra["costate_v"]
    for i in range(0, len(pmp.t_s), 97):
        v, lv, T = pmp.speed_mps[i], lam_v[i], pmp.torque_Nm[i]
        h_star = m.hamiltonian_torque_part(T, v, lv)
        assert h_star <= np.min(m.hamiltonian_torque_part(T_grid, v, lv)) + 1e-9 * (1 + abs(h_star))
        # unsaturated, non-coasting torque: ∂H/∂T = 0 on its side
        if 1e-6 < abs(T) < m.tmax - 1e-6:
            eff = m.eta if T > 0 else 1 / m.eta
            dH = m.b1 * m.k * v + 2 * m.b2 * T + m.b1p + lv * m.h1 * eff
            assert abs(dH) < 1e-6 * m.b2 * m.tmax
        # brake: ∂H/∂w = −λv, so w = W iff λv > 0
        assert (pmp.brake_N[i] > 0) == (lv > 0)


def test_pmp_phases_and_tight_config(pmp, tight):
    names = [p["name"] for p in pmp.extra["phases"]]
    assert names == ["T+ ramp", "coasting", "T- ramp", "braking, T- ramp"]
    sol = solve_pmp(tight)
    assert sol.success
    names = [p["name"] for p in sol.extra["phases"]]
    assert names == ["full torque", "T+ ramp", "coasting", "T- ramp", "braking, T- ramp",
                     "braking, minimum torque"]
    times = [p["t0_s"] for p in sol.extra["phases"]]
    assert times == sorted(times)
    assert np.isclose(sol.torque_Nm.max(), 450) and np.isclose(sol.torque_Nm.min(), -450)


def test_nlp_agrees_and_pmp_is_lowest(bench, pmp):
    sol = solve_nlp(bench, NlpSpec(intervals=120, drag_variant=False))
    assert sol.success, sol.message
    ds, dv = sol.terminal_errors(bench)
    assert abs(ds) < 1e-2 and abs(dv) < 1e-2
    assert pmp.cost_J <= sol.cost_J * (1 + 1e-9)
    assert (sol.cost_J - pmp.cost_J) / pmp.cost_J < 1e-3
    assert sol.extra["max_split_product_Nm2"] < 1.0


def test_dp_coarse_within_one_percent(bench, pmp):
    sol = solve_dp(bench, DpSpec(), COARSE)
    assert sol.success, sol.message
    assert abs(sol.cost_J - pmp.cost_J) / pmp.cost_J < 0.01
    assert sol.cost_J >= pmp.cost_J * (1 - 1e-9)


def test_dp_split_is_the_cheapest(bench):
    """The closed-form regen/brake split beats every other split on a fine torque grid."""
    from ecocacc.powertrain import motor_power_model_W
    from ecocacc.vehicle import traction_force_N

    p = bench.vehicle
    per_nm = float(traction_force_N(1.0, p))
    for v, a in [(3.0, -0.5), (10.0, -3.0), (1.0, -6.0), (12.0, 1.0)]:
        T, B, ok = split_inputs(bench, v, a)
        assert ok
        need = p.mass_kg * a + bench.h0 * p.mass_kg
        assert np.isclose(float(traction_force_N(T, p, efficiency=bench.eta)) - B, need)
        if need < 0:
            Ts = np.linspace(-700, 0, 7001)
            Bs = -need + Ts * per_nm / bench.eta
            feas = (Bs >= 0) & (Bs <= p.brake_force_max_N)
            cost = motor_power_model_W(Ts, v / p.wheel_radius_m, bench.power)
            assert motor_power_model_W(T, v / p.wheel_radius_m, bench.power) <= cost[feas].min() + 1e-6


def test_drag_makes_it_costlier_and_pmp_declines(bench):
    sol = solve_nlp(bench.with_air_drag(), NlpSpec(intervals=120))
    assert sol.success
    assert sol.cost_J > solve_nlp(bench, NlpSpec(intervals=120)).cost_J
    na = solve_pmp(bench.with_air_drag())
    assert not na.success and na.status == "not_applicable"


def test_infeasible_problem_is_recorded_not_raised():
    cfg = config_from_dict({"name": "x", "vehicle": {"motor_torque_max_Nm": 60},
                            "dp": {"grid": {"speed_points": 11, "position_points": 21, "accel_points": 5,
                                            "time_step_s": 2.0}},
                            "nlp": {"intervals": 40, "drag_variant": False, "max_iter": 50}})
    rep = run_offline(cfg)
    assert set(rep.solutions) == {"pmp", "dp", "nlp"}
    assert not any(s.success for s in rep.solutions.values())
    json.dumps(rep.summary(), default=str)


@pytest.mark.parametrize("patch, key, text", [
    ({"colour": "red"}, "colour", "unknown key"),
    ({"problem": {"distance_m": -5}}, "problem.distance_m", "greater than 0"),
    ({"vehicle": {"mass_kg": "heavy"}}, "mass_kg", "heavy"),
    ({"dp": {"grid": {"speed_points": 2, "position_points": 11, "accel_points": 5, "time_step_s": 1}}},
     "dp.grid.speed_points", "greater than or equal to 5"),
    ({"methods": ["pmp", "magic"]}, "methods", "magic"),
    ({"problem": {"rolling": True}}, "problem.rolling", "unknown key"),
])
def test_config_errors_name_file_key_value(tmp_path, patch, key, text):
    raw = yaml.safe_load((CONFIGS / "offline_200m_24s.yaml").read_text())
    for k, v in patch.items():
        if isinstance(v, dict) and isinstance(raw.get(k), dict):
            raw[k] = {**raw[k], **v}
        else:
            raw[k] = v
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(InputError) as exc:
        load_config(path)
    msg = str(exc.value)
    assert "bad.yaml" in msg and key in msg and text in msg
    res = CliRunner().invoke(main, ["offline", str(path), "-o", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert res.output.count("\n") == 1 and res.output.startswith("Error: ")
    assert not (tmp_path / "o").exists()


def test_cli_outputs(tmp_path):
    raw = yaml.safe_load((CONFIGS / "offline_200m_24s.yaml").read_text())
    raw["dp"]["grid"] = COARSE.model_dump()
    raw["dp"]["compare_grids"] = []
    raw["nlp"]["intervals"] = 60
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(raw))
    out = tmp_path / "out"
    res = CliRunner().invoke(main, ["offline", str(path), "-o", str(out), "--format", "json"],
                             catch_exceptions=False)
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)  # progress lines go to stderr
    for key in ("pmp", "dp", "nlp", "nlp_drag"):
        assert np.isfinite(data[key]["cost_J"]) and data[key]["success"]
    assert {"offline.json", "trajectories.parquet", "table.txt", "plots"} <= {p.name for p in out.iterdir()}
    from ecocacc.outputs import run_kind

    assert run_kind(out) == "offline"  # its own kind: compare skips it, simulate -o refuses it
    import pandas as pd

    df = pd.read_parquet(out / "trajectories.parquet")
    assert set(df["method"]) == {"pmp", "dp", "nlp", "nlp_drag"}
    res = CliRunner().invoke(main, ["offline", str(path), "-o", str(out), "--no-plots", "--overwrite"],
                             catch_exceptions=False)
    assert res.exit_code == 0 and "T+ ramp" in res.output and "vs pmp" in res.output


def test_help_has_example():
    res = CliRunner().invoke(main, ["offline", "--help"])
    assert res.exit_code == 0 and "Example" in res.output and "offline_200m_24s.yaml" in res.output
