"""A run's figures drawn by helper processes, so that matplotlib's import overlaps the simulation.

The ``ecocacc simulate`` program starts a :class:`BackgroundPlotter` before it simulates: a
fresh Python process (``sys.executable``; two on a machine of two cores or more,
:func:`default_helpers`) imports :mod:`ecocacc.plots` (matplotlib: ~0.4 s of CPU that a run
would otherwise wait for) while the closed loops run on the main process, then waits. When
the run is written, :meth:`BackgroundPlotter.start` (called by :func:`ecocacc.report.write_run` before
it writes the tables, waited for after them; :meth:`BackgroundPlotter.plot_run` does both at once)
sends each what the figures show
(:func:`plot_input`: the columns, plans and evaluator steps the plot functions read, pickled
through a pipe) and its share of the figure names; each draws its figures with the same code
(:func:`ecocacc.plots.plot_run`) into the run's temporary folder, and the main process waits
for them before the folder is moved into place. (Called in-process, as the tests call
:data:`ecocacc.cli.main`, the command draws the figures itself.) The figures are those
drawn in the main process, byte for byte (tests/test_cli_simulate.py).

Whatever goes wrong with a helper (it cannot start, dies, answers anything else, takes longer
than ``timeout_s``), the main process draws that helper's figures itself: never a run without its
plots. A helper ends when its input pipe closes (the main process ended or was killed), so it
never outlives the run; :meth:`close` ends them at once. Their stderr is discarded (a failure
shows as the fallback, not as a traceback on the user's terminal).
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Callable

# what the plot functions of ecocacc.plots read
_TRAJ_COLUMNS = ("t_s", "target_speed_mps", "ego_speed_mps", "gap_m", "solve_time_s")
_PLAN_KEYS = ("t_s", "target_speed_mps", "ego_speed_mps", "gap_m")
_ENERGY_STEPS = ("t_s", "battery_chem_J", "soc")

_SERVE = ("import sys; sys.path.insert(0, {root!r}); "
          "from ecocacc.background_plots import serve; serve()")


def mpc_trajectories(result) -> dict:
    """Eco-CACC trajectories that carry an open-loop plan at step 0.

    (The offline-optimal controller's "plan" spans the whole trace; it is not
    a receding-horizon plan and is left out of these figures.)
    """
    types = {n: getattr(spec, "type", None) for n, spec in result.scenario.controllers.items()}
    return {n: t for n, t in result.trajectories.items() if 0 in t.plans and types.get(n) == "eco-cacc"}


def run_figures(result) -> list[str]:
    """The file names of a run's figures (:func:`ecocacc.plots.plot_run`), in drawing order."""
    names = ["speed_gap.png"]
    if mpc_trajectories(result):
        names += ["relative_speed_gap.png", "open_loop_plans.png", "solve_times.png"]
    if result.energy:
        names += ["energy_cumulative.png", "soc.png", "energy_breakdown.png"]
    return names


# CPU of each figure relative to the others (measured on highway1), to share them out evenly
_COST = {"speed_gap.png": 1.5, "relative_speed_gap.png": 1.7, "open_loop_plans.png": 1.0, "solve_times.png": 1.4,
         "energy_cumulative.png": 0.8, "soc.png": 0.75, "energy_breakdown.png": 1.0}


def share_out(names: list[str], parts: int) -> list[list[str]]:
    """``names`` in ``parts`` groups of about equal drawing time (largest first, each to the lightest group)."""
    groups: list[list[str]] = [[] for _ in range(parts)]
    load = [0.0] * parts
    for name in sorted(names, key=lambda n: -_COST.get(n, 1.0)):
        i = load.index(min(load))
        groups[i].append(name)
        load[i] += _COST.get(name, 1.0)
    return [[n for n in names if n in g] for g in groups]


def plot_input(result) -> SimpleNamespace:
    """The part of a RunResult the figures show, as plain picklable objects with the same attribute names."""
    sc = result.scenario
    trajectories = {}
    for name, t in result.trajectories.items():
        plans = {0: {k: t.plans[0][k] for k in _PLAN_KEYS if k in t.plans[0]}} if 0 in t.plans else {}
        trajectories[name] = SimpleNamespace(columns={k: t.columns[k] for k in _TRAJ_COLUMNS if k in t.columns},
                                             plans=plans)
    energy = {name: SimpleNamespace(steps={k: r.steps[k] for k in _ENERGY_STEPS}, ts_s=r.ts_s,
                                    soc_final=r.soc_final, totals=dict(r.totals))
              for name, r in result.energy.items()}
    controllers = {n: SimpleNamespace(type=getattr(spec, "type", None)) for n, spec in sc.controllers.items()}
    return SimpleNamespace(scenario=SimpleNamespace(name=sc.name, ts_s=sc.ts_s, controllers=controllers),
                           trajectories=trajectories, energy=energy)


def serve() -> None:
    """A helper's side: import the plotting code, read (folder, input, names) from stdin, draw, answer the paths."""
    import ecocacc.plots as plots

    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    try:
        folder, data, names = pickle.load(stdin)
    except EOFError:  # the main process ended without asking
        os._exit(0)
    paths = plots.plot_run(data, Path(folder), only=names)
    pickle.dump([str(p) for p in paths], stdout)
    stdout.flush()
    os._exit(0)


def default_helpers() -> int:
    """Two helpers (the figures drawn side by side) on a machine of two cores or more, one on a single core.

    On 2 cores two helpers do not slow the closed loops while they import, and the run's wait for its figures
    halves: highway1, `benchmarks/bench_simulate.py --cache user`, two runs each alternating, load 0.6-0.85:
    plots 0.61-0.69 s against 1.16-1.20 s with one helper, Eco-CACC loop 4.71-4.91 s against 4.88-5.15 s."""
    return 2 if (os.cpu_count() or 1) > 1 else 1


class BackgroundPlotter:
    """The helper processes of one run (module docstring)."""

    def __init__(self, helpers: int = 2, timeout_s: float = 300.0):
        self.timeout_s = timeout_s
        self.drawn_by_helpers: list[str] = []
        root = str(Path(__file__).resolve().parent.parent)
        self.procs: list[subprocess.Popen] = []
        for _ in range(helpers):
            try:
                self.procs.append(subprocess.Popen([sys.executable, "-c", _SERVE.format(root=root)],
                                                   stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                                   stderr=subprocess.DEVNULL))
            except OSError:
                break

    def plot_run(self, result, folder: Path) -> list[Path]:
        """The figures of ``result`` in ``folder`` (:func:`ecocacc.plots.plot_run`), drawn by the helpers if they can."""
        return self.start(result, folder)()

    def start(self, result, folder: Path) -> Callable[[], list[Path]]:
        """Send the helpers their figures now; the function returned waits for them (:meth:`plot_run` in two halves).

        :func:`ecocacc.report.write_run` writes the run's tables in between, while the helpers draw
        (highway1: the tables' ~0.2 s taken off the wait for the figures)."""
        import threading

        folder = Path(folder)
        names = run_figures(result)
        procs, self.procs = self.procs, []
        answers: list[list[Path] | None] = [None] * len(procs)
        threads = []
        if procs:
            groups = share_out(names, len(procs))
            data = plot_input(result)
            payloads = [pickle.dumps((str(folder), data, g)) for g in groups]

            def ask(i: int) -> None:
                answers[i] = self._ask(procs[i], payloads[i], groups[i])

            threads = [threading.Thread(target=ask, args=(i,), daemon=True) for i in range(len(procs))]
            for t in threads:
                t.start()

        def finish() -> list[Path]:
            for t in threads:
                t.join()
            drawn = {p.name: p for a in answers if a for p in a}
            self.drawn_by_helpers = [n for n in names if n in drawn]
            missing = [n for n in names if n not in drawn]
            if missing:
                from .plots import plot_run

                drawn.update({p.name: p for p in plot_run(result, folder, only=missing)})
            return [drawn[n] for n in names]

        return finish

    def _ask(self, proc: subprocess.Popen, payload: bytes, names: list[str]) -> list[Path] | None:
        try:
            out, _ = proc.communicate(payload, timeout=self.timeout_s)
            answer: Any = pickle.loads(out) if proc.returncode == 0 and out else None
        except (OSError, ValueError, EOFError, pickle.UnpicklingError, subprocess.TimeoutExpired):
            answer = None
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        if not isinstance(answer, list) or [Path(p).name for p in answer] != names:
            return None
        paths = [Path(p) for p in answer]
        return paths if all(p.is_file() for p in paths) else None

    def close(self) -> None:
        """End the helpers now (a run that failed or was interrupted, or one without plots after all)."""
        procs, self.procs = self.procs, []
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()

    def __enter__(self) -> "BackgroundPlotter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
