"""`simulate --jobs`: the controllers of a run side by side in forked workers (ecocacc.jobs, JOBS_NOTE).

The same results to the bit as one after the other, the option's bad values, a worker's error
or crash, and an interrupt with workers running."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from ecocacc import jobs
from ecocacc.cli import main

from .test_cli_simulate import GOOD
from .test_cli_simulate import _setup as setup_scenario
from .paths import trace_csv
from .test_safety import MPC_SCENARIO, stopped_by_signal

SHORT = GOOD.replace("  initial_gap_m: 12", "  window_s: [300, 340]\n  initial_gap_m: 12") + """\
  eco: {type: eco-cacc, horizon_s: 5}
  idm: {type: idm}
  optimal: {type: offline-optimal}
"""


def _setup(tmp_path, text=SHORT):
    return setup_scenario(tmp_path, text)


def _timing(key: str) -> bool:
    """Clock readings, different in every run: left out of the comparison."""
    return "time" in key or key.startswith("solve_ms")


def _digests(run: Path) -> dict[str, str]:
    """sha256 of every timeseries column of every controller, and of summary.json's numbers (clocks left out)."""
    out = {}
    ts = pd.read_parquet(run / "timeseries.parquet")
    for name, df in ts.groupby("controller", sort=False):
        for col in df.columns:
            if not _timing(col):
                values = df[col].to_numpy()
                data = values.astype(str).tobytes() if values.dtype == object else np.ascontiguousarray(values).tobytes()
                out[f"{name}/{col}"] = hashlib.sha256(data).hexdigest()
    summary = json.loads((run / "summary.json").read_text())
    for name, s in summary["runs"].items():
        numbers = {k: v for k, v in s.items() if isinstance(v, (int, float)) and not _timing(k)}
        out[f"{name}/summary"] = hashlib.sha256(json.dumps(numbers, sort_keys=True).encode()).hexdigest()
    return out


def test_lanes_heavy_controllers_one_per_lane_baselines_in_the_first():
    types = {"acc": "fixed-gap", "eco": "eco-cacc", "idm": "idm", "optimal": "offline-optimal"}
    assert jobs.lanes(types, 1) == [["acc", "eco", "idm", "optimal"]]
    assert jobs.lanes(types, 2) == [["acc", "eco", "idm"], ["optimal"]]
    assert jobs.lanes(types, 8) == [["acc", "eco", "idm"], ["optimal"]]
    three = {"acc": "fixed-gap", "e1": "eco-cacc", "e2": "eco-cacc", "e3": "eco-cacc"}
    assert jobs.lanes(three, 2) == [["acc", "e1", "e3"], ["e2"]]
    assert jobs.lanes({"acc": "fixed-gap", "tgap": "time-gap"}, 4) == [["acc", "tgap"]]


def test_parallel_run_is_the_sequential_run_to_the_bit(tmp_path, monkeypatch):
    s = _setup(tmp_path)
    forks = []
    real = jobs.Worker.__init__

    def counted(self, names, *a, **k):
        forks.append(list(names))
        real(self, names, *a, **k)

    monkeypatch.setattr(jobs.Worker, "__init__", counted)
    runner = CliRunner()
    for jobs_arg, out in (("1", "seq"), ("2", "par")):
        res = runner.invoke(main, ["simulate", str(s), "-o", str(tmp_path / out), "--no-plots", "-q",
                                   "--jobs", jobs_arg], catch_exceptions=False)
        assert res.exit_code == 0, res.output
    assert forks == [["optimal"]]  # --jobs 2 ran the optimum in a worker, --jobs 1 forked nothing
    seq, par = _digests(tmp_path / "seq"), _digests(tmp_path / "par")
    assert len(seq) > 4 * 10 and seq == par
    a = json.loads((tmp_path / "seq" / "summary.json").read_text())
    b = json.loads((tmp_path / "par" / "summary.json").read_text())
    assert list(a["runs"]) == list(b["runs"]) == ["acc", "eco", "idm", "optimal"]
    assert b["runs"]["optimal"]["optimum_plan_status"] == "Solve_Succeeded"


@pytest.mark.parametrize("value", ["0", "-1", "two"])
def test_bad_jobs_value_one_line_exit_2(tmp_path, value):
    s = _setup(tmp_path)
    res = CliRunner().invoke(main, ["simulate", str(s), "-o", str(tmp_path / "o"), "--jobs", value])
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: ") and "--jobs" in lines[0] and value in lines[0]
    assert not (tmp_path / "o").exists()


def test_worker_exception_raised_again_in_the_main_process():
    def run_one(name, report):
        raise ValueError(f"bad {name}")

    w = jobs.Worker(["x"], run_one, progress=False)
    try:
        with pytest.raises(ValueError, match="bad x"):
            jobs.wait([w], None)
    finally:
        w.stop()


def test_worker_answers_and_reports_progress():
    def run_one(name, report):
        for _ in range(3):
            report(50)
        return {"name": name, "array": np.arange(3.0)}

    seen = []
    w = jobs.Worker(["a", "b"], run_one, progress=True)
    got = jobs.wait([w], seen.append)
    assert list(got) == ["a", "b"] and got["b"]["name"] == "b" and list(got["a"]["array"]) == [0.0, 1.0, 2.0]
    assert ("start", "a") in seen and ("count", "a", 150) in seen and ("finish", "b") in seen
    assert seen.index(("finish", "a")) < seen.index(("start", "b"))


def test_worker_crash_is_one_line_error_not_a_hang(tmp_path, monkeypatch):
    """A worker that dies (here SIGKILL from itself, as a crash in compiled code would end it): exit 1, one line."""
    import ecocacc.runner as runner

    parent = os.getpid()
    real = runner.simulate

    def crash_in_worker(ctrl, *a, **k):
        if os.getpid() != parent:
            os.kill(os.getpid(), signal.SIGKILL)
        return real(ctrl, *a, **k)

    monkeypatch.setattr(runner, "simulate", crash_in_worker)
    s = _setup(tmp_path)
    res = CliRunner().invoke(main, ["simulate", str(s), "-o", str(tmp_path / "o"), "--no-plots", "-q", "--jobs", "2"])
    assert res.exit_code == 1
    lines = res.output.strip().splitlines()
    assert lines == ["Error: the worker process running optimal ended without a result (signal SIGKILL); "
                     "run again with --jobs 1 to run them in this process"]
    assert not (tmp_path / "o").exists()


TWO_HEAVY = MPC_SCENARIO + "  optimal: {type: offline-optimal}\n"


def _processes_naming(text: str) -> list[int]:
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if text in (d / "cmdline").read_bytes().decode(errors="replace"):
                    pids.append(int(d.name))
            except OSError:
                pass
    return pids


@pytest.mark.parametrize("sig, group", [(signal.SIGINT, False), (signal.SIGTERM, False), (signal.SIGINT, True)],
                         ids=["SIGINT", "SIGTERM", "ctrl-c"])
def test_signal_stops_a_parallel_run_with_130_nothing_written_no_worker_left(tmp_path, sig, group):
    """To the main process only (it ends its worker), or to the whole process group as Ctrl-C in a terminal."""
    t = np.arange(0, 600.1, 1.0)
    v = 15 + 5 * np.sin(t / 15)
    (tmp_path / "trace.csv").write_text(trace_csv(t, v))
    (tmp_path / "s.yaml").write_text(TWO_HEAVY)
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "ecocacc", "simulate", "s.yaml", "-o", str(out), "--jobs", "2"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    lines = []
    while True:  # both running: the main process's eco and the worker's optimum
        line = proc.stderr.readline()
        if not line:
            break
        lines.append(line)
        if any(ln.startswith("intr/eco: started") for ln in lines) and \
                any(ln.startswith("intr/optimal: solving") for ln in lines):
            break
    assert any(ln.startswith("intr/optimal: solving") for ln in lines), "".join(lines)
    assert len(_processes_naming(str(out))) == 2  # the command and its worker
    time.sleep(2.0)
    stopped_by_signal(proc, sig, out, tmp_path, group=group)
    assert _processes_naming(str(out)) == []  # the worker ended with it


def test_progress_of_controllers_side_by_side():
    import io

    from ecocacc.cli.progress import Progress

    class Clock:
        t = 0.0

        def __call__(self):
            return self.t

    clock = Clock()
    out = io.StringIO()
    with Progress("sc", {"eco": 1000, "optimal": 1000}, stream=out, tty=False, clock=clock) as p:
        p.start("eco", concurrent=True)
        p.start("optimal", concurrent=True)
        p.status("solving the whole-trace NLP", force=True, name="optimal")
        for _ in range(20):
            clock.t += 1.0
            p.update(50, name="eco")
        p.finish("eco")
        p.set(1000, name="optimal")
    lines = out.getvalue().splitlines()
    assert lines[:3] == ["sc/eco: started", "sc/optimal: started", "sc/optimal: solving the whole-trace NLP"]
    assert "sc/eco: done, 1000 steps in 20s" in lines and lines[-1] == "sc/optimal: done, 1000 steps in 20s"
    tty = io.StringIO()
    with Progress("sc", {"eco": 1000, "optimal": 1000}, stream=tty, tty=True, clock=clock) as p:
        p.start("eco", concurrent=True)
        p.start("optimal", concurrent=True)
        clock.t += 1.0
        p.status("NLP iteration 3", name="optimal")
        clock.t += 1.0
        p.update(500, name="eco")
    drawn = tty.getvalue().split("\r")
    assert any(d.startswith("sc/eco [") and "| sc/optimal: NLP iteration 3" in d for d in drawn), drawn
    assert tty.getvalue().endswith("\n") and tty.getvalue().count("\n") == 2  # each bar finished on its line


def test_answer_and_progress_pipes_closing_in_the_same_select(monkeypatch):
    """The worker's two pipes both at their end in one select, the answer's listed first: the progress pipe,
    closed while the answer's end is read, is not read again (the race of a loaded machine, forced here: the
    progress pipe is shown ready only once the answer pipe is at its end)."""
    import fcntl
    import termios

    real = jobs.select.select

    def unread(fd: int) -> int:
        return struct.unpack("i", fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0"))[0]

    def late_progress(r, w, x, timeout):
        time.sleep(0.2)  # the worker has written what it will write
        ready = real(r, w, x, 0)[0]
        answer = r[0]
        at_end = answer in ready and unread(answer) == 0
        return [fd for fd in ready if fd == answer or at_end], [], []

    monkeypatch.setattr(jobs.select, "select", late_progress)

    def run_one(name, report):
        report(50)
        return np.arange(25_000.0)  # 200 kB: several reads of the answer pipe

    w = jobs.Worker(["a"], run_one, progress=True)
    got = jobs.wait([w], lambda m: None)
    assert np.array_equal(got["a"], np.arange(25_000.0))


def test_a_sweep_worker_runs_its_scenario_in_one_job(tmp_path, monkeypatch):
    """No forks inside a sweep's worker (`ecocacc sweep` already runs one scenario per core): run_scenario's
    default is one job."""
    from ecocacc.study import execute_run

    def no_fork(self, *a, **k):
        raise AssertionError("a sweep's run forked a worker")

    monkeypatch.setattr(jobs.Worker, "__init__", no_fork)
    s = _setup(tmp_path)
    res = execute_run("r1", str(s), str(tmp_path / "study"), plots=False)
    assert res["status"] == "ok", res
