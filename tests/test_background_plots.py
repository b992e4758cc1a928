"""The figures' helper processes (ecocacc.background_plots): the same PNGs as in-process, a fallback."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest
from click.testing import CliRunner

import ecocacc.background_plots as bp
from ecocacc.cli import main
from ecocacc.report import write_run
from ecocacc.runner import run_scenario
from ecocacc.scenario import load_scenario

from .paths import ROOT, TRACES

SCENARIO = """\
name: t
target:
  trace: trace.csv
  window_s: [300, 360]
  initial_gap_m: 12
vehicle: thesis
ts_s: 0.1
baseline: acc
controllers:
  acc: {type: fixed-gap, gap_m: 12}
  tgap: {type: time-gap}
"""


@pytest.fixture()
def scenario(tmp_path):
    (tmp_path / "s.yaml").write_text(SCENARIO)
    shutil.copy(TRACES / "hwfet.csv", tmp_path / "trace.csv")
    return tmp_path / "s.yaml"


def test_the_program_draws_the_same_figures_as_the_command_in_process(scenario, tmp_path):
    res = CliRunner().invoke(main, ["simulate", str(scenario), "-o", str(tmp_path / "here"), "-q"])
    assert res.exit_code == 0, res.output
    subprocess.run([sys.executable, "-m", "ecocacc", "simulate", str(scenario), "-o", str(tmp_path / "helper"), "-q"],
                   cwd=ROOT, check=True, capture_output=True)
    here = sorted(p.name for p in (tmp_path / "here" / "plots").iterdir())
    assert here == ["energy_breakdown.png", "energy_cumulative.png", "soc.png", "speed_gap.png"]
    assert sorted(p.name for p in (tmp_path / "helper" / "plots").iterdir()) == here
    for name in here:
        assert (tmp_path / "helper" / "plots" / name).read_bytes() == (tmp_path / "here" / "plots" / name).read_bytes()


@pytest.mark.parametrize("form", ["plot_run", "start"])
def test_two_helpers_draw_every_figure(scenario, tmp_path, form):
    """Called after the tables are written (plot_run), or started before them and waited for after (the plotter)."""
    result = run_scenario(load_scenario(scenario))
    with bp.BackgroundPlotter(helpers=2) as plotter:
        write_run(result, tmp_path / "run", plots=plotter.plot_run if form == "plot_run" else plotter)
    assert plotter.drawn_by_helpers == bp.run_figures(result)
    assert all((tmp_path / "run" / "plots" / n).stat().st_size > 10_000 for n in bp.run_figures(result))


def test_a_failing_helper_leaves_the_figures_to_the_main_process(scenario, tmp_path, monkeypatch):
    monkeypatch.setattr(bp, "_SERVE", "import sys; sys.stdin.buffer.read(); sys.exit(1)  # {root}")
    result = run_scenario(load_scenario(scenario))
    with bp.BackgroundPlotter(helpers=2) as plotter:
        write_run(result, tmp_path / "run", plots=plotter)
    assert plotter.drawn_by_helpers == []
    assert sorted(p.name for p in (tmp_path / "run" / "plots").iterdir()) == sorted(bp.run_figures(result))


def test_share_out_keeps_every_figure_once():
    names = ["speed_gap.png", "relative_speed_gap.png", "open_loop_plans.png", "solve_times.png",
             "energy_cumulative.png", "soc.png", "energy_breakdown.png"]
    for parts in (1, 2, 3):
        groups = bp.share_out(names, parts)
        assert sorted(n for g in groups for n in g) == sorted(names)
        assert all(g == [n for n in names if n in g] for g in groups)  # drawing order kept


def test_long_lines_are_drawn_decimated_to_their_extremes():
    import numpy as np

    from ecocacc.plots import MAX_LINE_POINTS, _line

    t = np.arange(13_691) * 0.1
    y = np.sin(t / 7.0) + 0.05 * np.random.default_rng(0).normal(size=t.size)
    tt, yy = _line(t, y)
    assert len(tt) <= MAX_LINE_POINTS + 2 and tt[0] == t[0] and tt[-1] == t[-1] and np.all(np.diff(tt) > 0)
    width = -(-len(t) // (MAX_LINE_POINTS // 2))
    for a in range(0, len(t), width):  # every run of samples keeps its minimum and maximum
        run = y[a:a + width]
        inside = (tt >= t[a]) & (tt <= t[min(a + width, len(t)) - 1])
        assert yy[inside].min() == run.min() and yy[inside].max() == run.max()
    short = np.arange(2201) * 0.1
    assert len(_line(short, np.sin(short))[0]) == 2201  # short lines as they are
