"""Issue 10: never lose a user's data, stop when asked, say clearly when a result is impossible.

Table-driven CLI tests (CliRunner) for output safety, bad input and implausible
results, plus SIGINT/SIGTERM on a real subprocess.
"""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from ecocacc.cli import main
from ecocacc.errors import InputError, Problem, short
from ecocacc.outputs import MARKER, run_kind, safe_component
from ecocacc.plausibility import result_problems

from .paths import CONFIGS, ROOT, TRACES, trace_csv

SCENARIO = """\
name: {name}
target:
  trace: trace.csv
  initial_gap_m: 12
baseline: acc
controllers:
  acc: {{type: fixed-gap, gap_m: 12}}
"""
SHORT_TRACE = "t_s,speed_mps\n0,10\n5,12\n10,10\n"


def _run(args, **kw):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False, **kw)


def _scenario(folder: Path, name: str = "t", text: str | None = None, trace: str = SHORT_TRACE) -> Path:
    (folder / "trace.csv").write_text(trace)
    f = folder / "s.yaml"
    f.write_text(text if text is not None else SCENARIO.format(name=name))
    return f


def _one_error_line(res, *fragments):
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), res.output
    assert "Traceback" not in res.output
    for frag in fragments:
        assert frag in lines[0], (frag, lines[0])
    return lines[0]


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*") if ".tmp-" in p.name or ".old-" in p.name or "probe" in p.name)


# ---------------------------------------------------------------------------------------------
# 1. Output safety
# ---------------------------------------------------------------------------------------------

def _user_folder(tmp):
    d = tmp / "results"
    d.mkdir()
    (d / "user.txt").write_text("precious")
    return d, ["exists and holds files that are not an ecocacc run"]


def _cwd(tmp):
    return Path("."), ["current folder"]


def _parent_of_cwd(tmp):
    return Path(".."), ["current folder or one of its parents"]


def _through_file(tmp):
    (tmp / "afile").write_text("x")
    return tmp / "afile" / "sub", ["is a file, not a folder"]


def _existing_file(tmp):
    (tmp / "afile").write_text("x")
    return tmp / "afile", ["exists and is not a folder"]


def _unwritable(tmp):
    return Path("/proc/ecocacc-x"), ["cannot write"]


def _offline_run(tmp):
    d = tmp / "off"
    d.mkdir()
    (d / MARKER).write_text('{"kind": "offline", "format": 1}')
    (d / "offline.json").write_text("{}")
    return d, ["`ecocacc offline` run"]


def _symlink(tmp):
    d = tmp / "real"
    d.mkdir()
    (d / "user.txt").write_text("x")
    (tmp / "link").symlink_to(d)
    return tmp / "link", ["is a symbolic link"]


OUTPUT_CASES = {
    "a symbolic link": _symlink,
    "folder with a user's file": _user_folder,
    "-o .": _cwd,
    "-o ..": _parent_of_cwd,
    "path through a file": _through_file,
    "an existing file": _existing_file,
    "unwritable place": _unwritable,
    "an offline run folder": _offline_run,
}


@pytest.mark.parametrize("case", list(OUTPUT_CASES))
def test_refused_outputs_leave_everything_as_it_was(tmp_path, monkeypatch, case):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    s = _scenario(tmp_path)
    out, fragments = OUTPUT_CASES[case](work)
    before = sorted(str(p) for p in tmp_path.rglob("*"))
    for extra in ([], ["--overwrite"]):
        _one_error_line(_run(["simulate", s, "-o", out, "-q", *extra]), *fragments)
    assert sorted(str(p) for p in tmp_path.rglob("*")) == before
    if case == "folder with a user's file":
        assert (work / "results" / "user.txt").read_text() == "precious"


def test_run_folder_replaced_only_with_overwrite(tmp_path):
    s = _scenario(tmp_path)
    out = tmp_path / "runs" / "deep" / "r"
    assert _run(["simulate", s, "-o", out, "-q", "--no-plots"]).exit_code == 0
    assert run_kind(out) == "simulate" and (out / "summary.json").exists()
    first = (out / "summary.json").stat().st_mtime_ns
    _one_error_line(_run(["simulate", s, "-o", out, "-q"]), "already holds an `ecocacc simulate` run", "--overwrite")
    assert (out / "summary.json").stat().st_mtime_ns == first
    res = _run(["simulate", s, "-o", out, "-q", "--no-plots", "--overwrite"])
    assert res.exit_code == 0, res.output
    assert _leftovers(tmp_path) == []
    # a user's file dropped into a run folder: --overwrite refuses to take it along
    (out / "my_notes.md").write_text("mine")
    _one_error_line(_run(["simulate", s, "-o", out, "-q", "--overwrite"]), "did not write (my_notes.md)")
    assert (out / "my_notes.md").read_text() == "mine"
    # an empty folder is fine too
    (tmp_path / "empty").mkdir()
    assert _run(["simulate", s, "-o", tmp_path / "empty", "-q", "--no-plots"]).exit_code == 0


def test_run_folders_have_normal_permissions(tmp_path):
    s = _scenario(tmp_path)
    old = os.umask(0o022)
    try:
        assert _run(["simulate", s, "-o", tmp_path / "r", "-q", "--no-plots"]).exit_code == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "r").stat().st_mode) == 0o755
    assert stat.S_IMODE((tmp_path / "r" / "summary.json").stat().st_mode) == 0o644


@pytest.mark.parametrize("name, folder", [
    ("../escaped", "escaped"), ("/tmp/abs", "tmp_abs"), ("..", "run"), ("a b/c", "a_b_c"), ("ok-name_1.2", "ok-name_1.2"),
])
def test_scenario_names_become_one_path_component(tmp_path, monkeypatch, name, folder):
    assert safe_component(name) == folder
    monkeypatch.chdir(tmp_path)
    s = _scenario(tmp_path, text=SCENARIO.format(name=json.dumps(name)))
    assert _run(["simulate", s, "-q", "--no-plots"]).exit_code == 0
    assert [p.name for p in (tmp_path / "runs").iterdir()] == [folder]
    assert not (tmp_path / "escaped").exists() and not Path("/tmp/abs").exists()


# ---------------------------------------------------------------------------------------------
# 3-4. Bad input: one line naming file, key, value and what is accepted
# ---------------------------------------------------------------------------------------------

def _alias_bomb(n_levels=9):
    lines = ["a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    for i in range(1, n_levels):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    return "\n".join(lines)


BAD_INPUT = {
    # name: (scenario text or None for the default, trace text, extra args, fragments)
    "duplicate key": (SCENARIO.format(name="t") + "name: again\n", SHORT_TRACE, [], ["line 8", "duplicate key 'name'", "line 1"]),
    "duplicate nested key": (SCENARIO.format(name="t").replace("gap_m: 12}", "gap_m: 12, gap_m: 3}"), SHORT_TRACE, [],
                             ["duplicate key 'gap_m'"]),
    "alias bomb in description": ("description: &x\n" + "  " + _alias_bomb().replace("\n", "\n  ") + "\n"
                                  + SCENARIO.format(name="t"), SHORT_TRACE, [], ["aliases"]),
    "alias bomb in evaluator": (SCENARIO.format(name="t") + "x: &a [1, 2]\nevaluator: {vehicle: [" + ", ".join(["*a"] * 30) + "]}\n",
                                SHORT_TRACE, [], ["more than 20 YAML aliases"]),
    "a few aliases, wrong type": (SCENARIO.format(name="t") + "ego: &d {initial_speed_mps: 3}\nevaluator: {vehicle: *d}\n", SHORT_TRACE, [],
                                  ["evaluator.vehicle.initial_speed_mps", "unknown key"]),
    "type as a list": (SCENARIO.format(name="t").replace("type: fixed-gap", "type: [fixed-gap]"), SHORT_TRACE, [],
                       ["controllers.acc.type", "['fixed-gap']", "fixed-gap"]),
    "type missing": (SCENARIO.format(name="t").replace("type: fixed-gap, ", ""), SHORT_TRACE, [],
                     ["controllers.acc.type", "missing key"]),
    "tiny ts_s": (SCENARIO.format(name="t") + "ts_s: 1.0e-6\n", SHORT_TRACE, [], ["ts_s", "1e-06", "0.01"]),
    "initial speed above top speed": (SCENARIO.format(name="t") + "ego: {initial_speed_mps: 300}\n", SHORT_TRACE, [],
                                      ["ego.initial_speed_mps", "300", "top speed 45.0 m/s"]),
    "absurd mass": (SCENARIO.format(name="t") + "vehicle: {mass_kg: 1.0e9}\n", SHORT_TRACE, [],
                    ["vehicle.mass_kg", "1000000000.0", "[50, 100000] kg"]),
    "trace above top speed": (None, "t_s,speed_mps\n0,0\n1,10000\n2,3\n", [], ["target.trace", "reaches 1e+04 m/s", "top speed"]),
    "text in pos_m": (None, "t_s,speed_mps,pos_m\n0,1,abc\n1,1,2\n", [], ["trace.csv", "pos_m (line 2)", "'abc'", "finite numbers"]),
    "empty pos_m": (None, "t_s,speed_mps,pos_m\n0,1,\n1,1,2\n", [], ["pos_m (line 2)", "empty value"]),
    "empty speed": (None, "t_s,speed_mps\n0,1\n1,\n2,2\n", [], ["speed_mps (line 3)", "empty value"]),
    "text speed": (None, "t_s,speed_mps\n0,1\n1,fast\n2,2\n", [], ["speed_mps (line 3)", "'fast'"]),
    "nan speed shows nan": (None, "t_s,speed_mps\n0,1\n1,nan\n", [], ["speed_mps (line 3)", ": nan is not accepted"]),
    "window outside the trace": (SCENARIO.format(name="t").replace("initial_gap_m: 12", "initial_gap_m: 12\n  window_s: [0, 500]"),
                                 SHORT_TRACE, [], ["s.yaml: target.window_s", "[0.0, 500.0]", "[0, 10] s"]),
    "missing baseline": (SCENARIO.format(name="t").replace("baseline: acc", "baseline: nope"), SHORT_TRACE, [],
                         ["s.yaml: baseline: 'nope'", "acc"]),
    "no baseline key": (SCENARIO.format(name="t").replace("baseline: acc\n", ""), SHORT_TRACE, [], ["baseline", "missing key"]),
    "top level is a list": ("- a\n- b\n", SHORT_TRACE, [], ["(top level)", "is a list"]),
    "blank line inside a trace": (None, "t_s,speed_mps\n0,10\n\n10,12\n", [], ["t_s (line 3)", "empty value"]),
    "binary trace": (None, "t_s,speed_mps\n\x00\xff\xfe,1\n", [], ["trace.csv"]),
    "trace with one sample": (None, "t_s,speed_mps\n0,1\n", [], ["has 1 samples", "at least 2"]),
    "controllers empty": (SCENARIO.format(name="t").split("controllers:")[0] + "controllers: {}\n", SHORT_TRACE, [],
                          ["controllers"]),
    "deep nesting": ("description: " + "[" * 50_000 + "\n", SHORT_TRACE, [], ["nested too deeply"]),
    "tab indentation": (SCENARIO.format(name="t").replace("  acc:", "\tacc:"), SHORT_TRACE, [], ["line", "valid YAML"]),
    "--only ,": (None, SHORT_TRACE, ["--only", ","], ["--only", "','", "controller names"]),
    "--only unknown": (None, SHORT_TRACE, ["--only", "zzz"], ["controllers", "'zzz'"]),
}


@pytest.mark.parametrize("case", list(BAD_INPUT))
def test_bad_input_is_one_line(tmp_path, monkeypatch, case):
    text, trace, extra, fragments = BAD_INPUT[case]
    monkeypatch.chdir(tmp_path)
    s = _scenario(tmp_path, text=text, trace=trace)
    t0 = time.process_time()
    line = _one_error_line(_run(["simulate", s, "-o", tmp_path / "out", "-q", *extra]), *fragments)
    assert time.process_time() - t0 < 60  # a hang guard (alias bombs), not a timing check
    assert len(line) < 400 and "np.float64" not in line
    assert not (tmp_path / "out").exists() and not (tmp_path / "runs").exists() and _leftovers(tmp_path) == []


BAD_COMMAND_LINES = {
    "unknown option": (["simulate", "--bogus"], ["simulate", "'--bogus'", "simulate --help"]),
    "unknown command": (["simulat"], ["'simulat'", "--help"]),
    "missing argument": (["compare"], ["compare", "RUN_DIRS", "compare --help"]),
    "bad choice": (["compare", "--format", "xx", "r"], ["'--format'", "'xx'", "'table'"]),
    "option without its value": (["simulate", "s.yaml", "--only"], ["simulate", "'--only'", "requires an argument"]),
    "top-level unknown option": (["--bogus"], ["'--bogus'"]),
    "not a number": (["evaluate", "t.csv", "--ts-s", "abc"], ["evaluate", "'--ts-s'", "'abc'"]),
}


@pytest.mark.parametrize("case", list(BAD_COMMAND_LINES))
def test_bad_command_line_is_one_line(case):
    args, fragments = BAD_COMMAND_LINES[case]
    line = _one_error_line(_run(args), *fragments)
    assert "Usage:" not in line and len(line) < 300


def test_trailing_blank_lines_in_a_trace_are_fine(tmp_path):
    s = _scenario(tmp_path, trace=SHORT_TRACE + "\n\n")
    assert _run(["simulate", s, "-o", tmp_path / "r", "-q", "--no-plots"]).exit_code == 0


def test_huge_scenario_file_is_refused(tmp_path):
    s = _scenario(tmp_path, text=SCENARIO.format(name="t") + "#" * 1_100_000 + "\n")
    _one_error_line(_run(["simulate", s, "-q"]), "MB", "up to 1 MB")


@pytest.mark.parametrize("args, fragments", [
    (["--ts-s", "1e-7"], ["--ts-s", "samples", "at most 2,000,000"]),
    (["--ts-s", "0"], ["--ts-s", "positive"]),
])
def test_evaluate_bad_step(tmp_path, args, fragments):
    _one_error_line(_run(["evaluate", TRACES / "hwfet.csv", *args]), *fragments)


def test_evaluate_refuses_speeds_above_top_speed(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text("t_s,speed_mps\n0,0\n1,100\n")
    _one_error_line(_run(["evaluate", f]), "speed_mps", "top speed")


@pytest.mark.parametrize("value, limit", [
    (list(range(10**6)), 80), ({"a": [[[[[["deep"]]]]]]}, 80), ("x" * 10**6, 80), (np.float64("nan"), 10), (np.int64(3), 5),
])
def test_short_is_bounded_and_plain(value, limit):
    text = short(value)
    assert len(text) <= 80
    assert "np." not in text
    msg = str(InputError("f.yaml", "k", value, "something"))
    assert len(msg) < 200


def test_short_of_an_expanded_alias_bomb_is_fast():
    node = ["lol"] * 9
    for _ in range(9):
        node = [node] * 9  # 9**10 leaves when walked in full
    t0 = time.process_time()
    assert len(short(node)) <= 80
    assert time.process_time() - t0 < 5


def test_parameter_error_is_an_input_error():
    from ecocacc.params import ParameterError, VehicleParams, build

    with pytest.raises(ParameterError) as exc:
        build(VehicleParams, {"mass_kg": -1}, "vehicle")
    assert isinstance(exc.value, InputError) and exc.value.key == "vehicle.mass_kg"
    assert str(InputError(None, None, Problem("missing"), "x")) == "missing; expected x"


# ---------------------------------------------------------------------------------------------
# 3. Impossible results: a warning per controller, summary fields, --strict
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("run, expected", [
    ({"collision": False, "energy_balance_relative": 1e-13}, []),
    ({"collision": True, "min_gap_m": -3.0}, ["collision"]),
    ({"qss_over_battery_power_steps": 4}, ["could not deliver"]),
    ({"qss_over_torque_steps": 2, "qss_over_speed_steps": 1}, ["2 steps need more motor torque", "1 step above"]),
    ({"qss_over_battery_current_steps": 7}, ["current limits"]),
    ({"energy_balance_relative": 1e-3}, ["balance does not close"]),
    ({"energy_balance_relative": float("nan")}, ["balance does not close"]),
])
def test_result_problems(run, expected):
    got = result_problems(run)
    assert len(got) == len(expected)
    for g, e in zip(got, expected):
        assert e in g


COLLISION = """\
name: crash
target:
  trace: trace.csv
  initial_gap_m: 2
baseline: acc
controllers:
  acc: {type: fixed-gap, gap_m: 2}
"""


@pytest.mark.parametrize("strict", [False, True])
def test_collision_warns_and_strict_exits_1(tmp_path, strict):
    # the target brakes at 20 m/s² from 30 m/s; the ego's brakes give 5 m/s²
    s = _scenario(tmp_path, text=COLLISION, trace="t_s,speed_mps\n0,30\n2,30\n3.5,0\n10,0\n")
    res = _run(["simulate", s, "-o", tmp_path / "r", "-q", "--no-plots", *(["--strict"] if strict else [])])
    assert res.exit_code == (1 if strict else 0), res.output
    warnings = [ln for ln in res.output.splitlines() if ln.startswith("warning: acc:")]
    assert len(warnings) == 1 and "collision" in warnings[0]
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["runs"]["acc"]["plausible"] is False
    assert any("collision" in p for p in summary["runs"]["acc"]["problems"])


def test_plausible_run_has_no_warnings(tmp_path):
    s = _scenario(tmp_path)
    res = _run(["simulate", s, "-o", tmp_path / "r", "-q", "--no-plots", "--strict"])
    assert res.exit_code == 0 and "warning" not in res.output
    assert json.loads((tmp_path / "r" / "summary.json").read_text())["runs"]["acc"]["plausible"] is True


def test_balance_fails_when_the_battery_cannot_deliver():
    from ecocacc.params import preset
    from ecocacc.qss import evaluate, qss_params_for

    pr = preset("thesis")
    tiny = qss_params_for(pr).with_overrides({"battery": {"cells_series": 1}}, "evaluator")
    v = np.concatenate([np.linspace(0, 25, 101), np.full(50, 25.0)])
    r = evaluate(v, None, 0.1, pr, tiny)
    assert r.counts["over_battery_power_steps"] > 0
    assert r.totals["battery_unmet_J"] > 0
    assert r.totals["balance_relative"] > 1e-6
    assert abs(r.totals["bookkeeping_residual_J"]) < 1e-6 * abs(r.totals["battery_chem_J"])
    ok = evaluate(v, None, 0.1, pr, qss_params_for(pr))
    assert ok.counts["over_battery_power_steps"] == 0 and ok.totals["balance_relative"] < 1e-9


# ---------------------------------------------------------------------------------------------
# 2. Interrupts on a real subprocess
# ---------------------------------------------------------------------------------------------

MPC_SCENARIO = """\
name: intr
target:
  trace: trace.csv
  initial_gap_m: 12
baseline: acc
controllers:
  acc: {type: fixed-gap, gap_m: 12}
  eco: {type: eco-cacc, horizon_s: 10}
"""


@pytest.mark.parametrize("sig", [signal.SIGINT, pytest.param(signal.SIGTERM, marks=pytest.mark.slow)])
def test_signal_stops_an_mpc_run_with_130_and_nothing_written(tmp_path, sig):
    t = np.arange(0, 120.1, 1.0)
    v = 15 + 5 * np.sin(t / 15)
    trace = trace_csv(t, v)
    s = _scenario(tmp_path, text=MPC_SCENARIO, trace=trace)
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "ecocacc", "simulate", str(s), "-o", str(out)],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    # wait until the MPC runs (its progress line 'intr/eco: started'), then let it solve a while
    lines = []
    while True:
        line = proc.stderr.readline()
        if not line:
            break
        lines.append(line)
        if line.startswith("intr/eco: started"):
            break
    assert any(ln.startswith("intr/eco:") for ln in lines), "".join(lines)
    time.sleep(3.0)
    stopped_by_signal(proc, sig, out, tmp_path)


def stopped_by_signal(proc, sig, out, folder, group: bool = False) -> None:
    """Send ``sig`` to the running command ``proc`` (``group``: to its process group, as Ctrl-C in a terminal
    does; it must lead its own session): it exits 130 within a minute, says so, writes nothing."""
    if group:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=60)  # a hang guard; it stops within a second or two
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "Interrupted" in err and "Traceback" not in err
    assert not out.exists()
    assert sorted(p.name for p in folder.iterdir()) == ["s.yaml", "trace.csv"]


# ---------------------------------------------------------------------------------------------
# 6. Package data (the wheel-install test itself is .ci/wheel_install_test)
# ---------------------------------------------------------------------------------------------

def test_motor_maps_are_package_data():
    import ecocacc
    from ecocacc.qss.params import MotorParams

    path = MotorParams().map_path()
    assert path.exists()
    assert Path(ecocacc.__file__).parent in path.parents
    assert not list((ROOT / "configs").glob("maps/*.csv"))


# ---------------------------------------------------------------------------------------------
# 5. compare reads only simulate run folders
# ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def one_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cmp")
    s = _scenario(tmp)
    out = tmp / "runs" / "t"
    assert _run(["simulate", s, "-o", out, "-q", "--no-plots"]).exit_code == 0
    return out


def test_compare_skips_what_is_not_a_simulate_run(one_run, tmp_path):
    import shutil

    off = tmp_path / "offline"
    off.mkdir()
    (off / MARKER).write_text('{"kind": "offline", "format": 1}')
    (off / "offline.json").write_text("{}")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("x")
    copy = tmp_path / "copy"
    shutil.copytree(one_run, copy)
    res = _run(["compare", one_run, off, mine, copy, "--format", "json"])
    assert res.exit_code == 0, res.output
    err = res.stderr
    assert "is an `ecocacc offline` run" in err and str(off) in err
    assert str(mine) in err and "summary.json" in err
    assert f"the same run as {one_run}" in err
    rows = json.loads(res.stdout)
    assert [r["controller"] for r in rows] == ["acc"]


@pytest.mark.parametrize("make, fragment", [
    (lambda d: d.mkdir(), "summary.json"),
    (lambda d: (d.mkdir(), (d / MARKER).write_text('{"kind": "offline"}')), "`ecocacc offline` run"),
    (lambda d: d.write_text("x"), "not a folder"),
    (lambda d: (d.mkdir(), (d / "summary.json").write_text("[1, 2]")), "not a JSON object"),
])
def test_compare_refuses_when_nothing_is_a_run(tmp_path, make, fragment):
    d = tmp_path / "x"
    make(d)
    res = CliRunner().invoke(main, ["compare", str(d)])
    assert res.exit_code == 2 and fragment in res.output and "Traceback" not in res.output


# ---------------------------------------------------------------------------------------------
# 8. The engine records Command.extra; solver status and command source are separate columns
# ---------------------------------------------------------------------------------------------

class _Scripted:
    """A controller that replays a fixed list of commands (torque 0, statuses and extras as given)."""

    name = "scripted"
    horizon_steps = 0

    def __init__(self, commands):
        self.commands = commands

    def reset(self):
        self.k = 0

    def step(self, t, obs):
        from ecocacc.control import Command

        status, extra = self.commands[min(self.k, len(self.commands) - 1)]
        self.k += 1
        return Command(0.0, 0.0, status=status, extra=dict(extra))


def test_engine_records_extra_and_separates_source_from_solver_status():
    from ecocacc.closedloop import simulate
    from ecocacc.forecast import PerfectForecast
    from ecocacc.params import preset
    from ecocacc.traces import trace_from_arrays

    tr = trace_from_arrays([0, 0.3], [10, 10], 0.1)
    ctrl = _Scripted([
        ("ok", {"solver_status": "Solve_Succeeded", "max_slack": 0.0, "note": "a"}),
        ("fallback-plan", {"solver_status": "Maximum_Iterations_Exceeded", "max_slack": 2.5, "flag": True}),
        ("ok; plan Solve_Succeeded", {"plan_status": "Solve_Succeeded", "plan": [1, 2]}),
    ])
    c = simulate(ctrl, tr, preset("thesis"), PerfectForecast(tr), 12.0).columns
    assert list(c["command_source"]) == ["ok", "fallback-plan", "ok", ""]
    assert list(c["solver_status"]) == ["Solve_Succeeded", "Maximum_Iterations_Exceeded", "Solve_Succeeded", ""]
    assert c["max_slack"][:2].tolist() == [0.0, 2.5] and np.isnan(c["max_slack"][2:]).all()
    assert list(c["note"]) == ["a", "", "", ""]
    assert c["flag"][1] == 1.0 and np.isnan(c["flag"][0])
    assert "plan" not in c  # not a scalar


# ---------------------------------------------------------------------------------------------
# 7. Progress on and off a terminal
# ---------------------------------------------------------------------------------------------

class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_progress_off_a_terminal_logs_every_tenth_and_each_controller():
    import io

    from ecocacc.cli.progress import Progress

    out, clock = io.StringIO(), _Clock()
    with Progress("sc", {"acc": 1000, "eco": 1000}, stream=out, tty=False, clock=clock) as p:
        for name in ("acc", "eco"):
            p.start(name)
            for _ in range(20):
                clock.t += 1.0
                p.update(50)
    lines = out.getvalue().splitlines()
    for name in ("acc", "eco"):
        mine = [ln for ln in lines if ln.startswith(f"sc/{name}:")]
        assert mine[0] == f"sc/{name}: started" and mine[-1].startswith(f"sc/{name}: done, 1000 steps")
        assert len(mine) == 2 + 8  # 25 %, 35 %, ... 95 %: nothing before LOG_AFTER_S = 5 s, then every 10 %
    assert "ETA 15s" in lines[1]  # 250 of 1000 steps in 5 s: 15 s to go, from the average rate


def test_progress_off_a_terminal_quick_controller_two_lines():
    import io

    from ecocacc.cli.progress import Progress

    out, clock = io.StringIO(), _Clock()
    with Progress("sc", {"acc": 2200}, stream=out, tty=False, clock=clock) as p:
        p.start("acc")
        for _ in range(22):
            clock.t += 0.05
            p.update(100)
    assert out.getvalue().splitlines() == ["sc/acc: started", "sc/acc: done, 2200 steps in 1s"]


def test_progress_off_a_terminal_logs_every_30_s_when_slow():
    import io

    from ecocacc.cli.progress import Progress

    out, clock = io.StringIO(), _Clock()
    with Progress("sc", {"eco": 100_000}, stream=out, tty=False, clock=clock) as p:
        p.start("eco")
        for _ in range(10):
            clock.t += 31.0
            p.update(10)
    assert len([ln for ln in out.getvalue().splitlines() if "elapsed" in ln]) == 10


def test_progress_on_a_terminal_one_named_bar_per_controller():
    import io

    from ecocacc.cli.progress import Progress

    out, clock = io.StringIO(), _Clock()
    with Progress("sc", {"acc": 3000, "eco": 3000}, stream=out, tty=True, clock=clock) as p:
        for name in ("acc", "eco"):
            p.start(name)
            for _ in range(30):
                clock.t += 1.0
                p.update(100)
    finished = out.getvalue().split("\n")
    assert finished[0].rsplit("\r", 1)[-1].startswith("sc/acc [") and "100%" in finished[0].rsplit("\r", 1)[-1]
    assert finished[1].rsplit("\r", 1)[-1].startswith("sc/eco [")


def test_progress_is_silent_for_short_runs_and_when_quiet():
    import io

    from ecocacc.cli.progress import Progress

    for kw in ({"steps": {"acc": 100}}, {"steps": {"acc": 10_000}, "enabled": False}):
        out = io.StringIO()
        with Progress("sc", stream=out, tty=False, **kw) as p:
            p.start("acc")
            p.update(100)
        assert out.getvalue() == ""


@pytest.mark.parametrize("make, fragment", [
    (lambda t: (t / "adir").mkdir() or t / "adir", "is a folder"),
    (lambda t: (t / "afile").write_text("x") and t / "afile" / "x.parquet", "is a file, not a folder"),
    (lambda t: Path("/proc/ecocacc-x.parquet"), "cannot write"),
])
def test_compare_output_file_checked_first(one_run, tmp_path, make, fragment):
    out = make(tmp_path)
    before = sorted(str(p) for p in tmp_path.rglob("*"))
    _one_error_line(_run(["compare", one_run, "-o", out]), "-o", fragment)
    assert sorted(str(p) for p in tmp_path.rglob("*")) == before


def test_compare_output_file_in_new_folders(one_run, tmp_path):
    import pandas as pd

    res = _run(["compare", one_run, "-o", tmp_path / "new" / "t.parquet"])
    assert res.exit_code == 0, res.output
    assert list(pd.read_parquet(tmp_path / "new" / "t.parquet")["controller"]) == ["acc"]


def test_compare_flags_two_runs_of_one_scenario(one_run, tmp_path):
    s = _scenario(tmp_path)
    again = tmp_path / "again"
    assert _run(["simulate", s, "-o", again, "-q", "--no-plots"]).exit_code == 0
    res = _run(["compare", one_run, again, "--format", "json"])
    assert res.exit_code == 0
    assert "warning: scenario 't' appears in several runs" in res.stderr
    assert len(json.loads(res.stdout)) == 2


@pytest.mark.slow
def test_signal_stops_ecocacc_offline_during_dp(tmp_path):
    """About 15 s: `ecocacc offline` interrupted in its dynamic programme exits 130 and writes nothing."""
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "ecocacc", "offline", str(CONFIGS / "offline_200m_24s.yaml"),
                             "-o", str(out)], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    while True:
        line = proc.stderr.readline()
        if not line or "/dp: started" in line:
            break
    assert line, "no progress line from ecocacc offline"
    time.sleep(2.0)
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=60)  # a hang guard
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("cmd", ["evaluate", "compare"])
def test_output_files_have_normal_permissions(one_run, tmp_path, cmd):
    out = tmp_path / "t.parquet"
    args = ["evaluate", TRACES / "hwfet.csv", "-o", out] if cmd == "evaluate" else ["compare", one_run, "-o", out]
    old = os.umask(0o022)
    try:
        assert _run(args).exit_code == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == 0o644


def test_two_identical_runs_give_identical_results(tmp_path):
    """Issue 10 acceptance: two runs of one scenario, in two fresh processes, give bit-identical energies
    and time series (no dependence on hash seeds, thread timing or the state of the code cache)."""
    import pandas as pd

    t = np.arange(0, 20.1, 1.0)
    v = 15 + 5 * np.sin(t / 4)
    trace = trace_csv(t, v)
    s = _scenario(tmp_path, text=MPC_SCENARIO.replace("eco: {type: eco-cacc, horizon_s: 10}",
                                                      "eco: {type: eco-cacc, horizon_s: 5}\n"
                                                      "  optimal: {type: offline-optimal}"), trace=trace)
    outs = []
    for k, seed in enumerate(("1", "2")):
        out = tmp_path / f"out{k}"
        env = {**os.environ, "PYTHONHASHSEED": seed}
        subprocess.run([sys.executable, "-m", "ecocacc", "simulate", str(s), "-o", str(out), "-q", "--no-plots"],
                       cwd=tmp_path, check=True, env=env, capture_output=True)
        outs.append(out)
    runs = [json.loads((o / "summary.json").read_text())["runs"] for o in outs]
    for name in ("acc", "eco", "optimal"):
        assert runs[0][name]["energy_kWh"] == runs[1][name]["energy_kWh"], name
    cols = ["ego_pos_m", "ego_speed_mps", "motor_torque_Nm", "brake_force_N"]
    a, b = (pd.read_parquet(o / "timeseries.parquet")[cols] for o in outs)
    pd.testing.assert_frame_equal(a, b, check_exact=True)
