"""Wall and CPU time of a whole ``ecocacc simulate`` by phase, cold and warm code cache (not a test).

    PYTHONPATH=. python benchmarks/bench_simulate.py                               # highway1, cold then warm
    PYTHONPATH=. python benchmarks/bench_simulate.py configs/highway1.yaml configs/udds.yaml --cache warm
    PYTHONPATH=. python benchmarks/bench_simulate.py configs/udds.yaml --no-plots

Each run is a fresh process (``python -m ecocacc simulate`` as a user types it, run through this
file so that the phases can be timed): the parent times the whole process, the child times its
phases by wrapping the library functions the command calls, without changing what they do:

- ``imports``: ``ecocacc.cli`` and the simulate command's module (what runs before the scenario);
- ``load scenario``;
- ``build NAME`` for every controller (the optimum's includes re-running the baseline for its initial guess
  and end state, listed below it as ``optimum: baseline run``);
- ``closed loop NAME`` for every controller (the Eco-CACC's solves; the optimum's includes its
  NLP, listed below it as ``optimum: NLP``);
- ``summaries (runner)``: the runner's kinematic summaries and the baseline priced by each
  controller's model;
- ``evaluator`` (the backward QSS evaluator on every trajectory);
- ``writing`` (Parquet, JSON, scenario copy; plots excluded) and ``plots``: the main process's wait
  for the figures' helper processes (:mod:`ecocacc.background_plots`: they import matplotlib while
  the controllers run; the CPU column counts the main process only, the whole-process CPU the helpers
  too). CPU of child processes is what the process reaped (``os.times``): the figures' helpers
  (``plots: helper processes' CPU``), the ``--jobs`` workers from fork to exit (``jobs: worker processes'
  CPU (whole)``; ``jobs: worker process's CPU`` is its lanes' part), and the rest (``other child
  processes``: the compilers of a cold code cache). ``interpreter start and exit`` is the whole process's
  CPU less the command's and its children's: Python's start-up and imports before the timing starts.

``--cache cold`` runs with an empty code cache (``ECOCACC_CACHE_DIR`` set to a new temporary
folder: the compiled functions are built in that run); ``warm`` runs again with the same folder,
so it reuses what the cold run built. ``--cache user`` uses the user's own cache folder as it is.
Times: wall (perf_counter) and CPU of the whole process (every thread). The load average before
and after each run is printed: on a shared machine wall times include waiting for a core.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PHASE_ORDER = ["imports", "load scenario", "build *", "optimum: baseline run", "closed loop *",
               "optimum: NLP", "jobs: *", "summaries (runner)", "evaluator", "writing", "plots", "plots: *"]
SUB_ROWS = ("optimum:", "plots:", "jobs:")  # parts of the row above (or beside it): not added up
WORKER = " (worker)"  # a phase of a worker's lane (simulate --jobs): beside the main process's, not added up


# ---------------------------------------------------------------- child: one timed simulate
def _children_cpu() -> float:
    """CPU of this process's reaped child processes so far (user + system)."""
    t = os.times()
    return t.children_user + t.children_system


def _child(config: str, out: str, plots: bool, jobs: str) -> None:
    t_start, c_start = time.perf_counter(), time.process_time()
    children_start = _children_cpu()
    phases: dict[str, list[float]] = {}

    def add(name, wall, cpu):
        w, c = phases.setdefault(name, [0.0, 0.0])
        phases[name] = [w + wall, c + cpu]

    active: set[str] = set()

    def timed(name_of, fn):
        def wrapper(*a, **k):
            name = name_of(*a, **k)
            if name in active:  # a call nested in one of the same phase (counted there)
                return fn(*a, **k)
            active.add(name)
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                return fn(*a, **k)
            finally:
                active.discard(name)
                add(name, time.perf_counter() - t0, time.process_time() - c0)
        return wrapper

    t0, c0 = time.perf_counter(), time.process_time()
    import ecocacc.cli as cli
    import ecocacc.cli.simulate  # noqa: F401 - the command; it imports what it runs when it runs:
    import ecocacc.report
    import ecocacc.runner
    import ecocacc.scenario  # noqa: F401 - ... these three, counted here as the command's imports
    add("imports", time.perf_counter() - t0, time.process_time() - c0)

    # wrap the functions the command calls (module attributes: the command imports them when it runs)
    import ecocacc.optimum.controller as opt_ctrl
    import ecocacc.optimum.nlp as opt_nlp
    import ecocacc.report as report
    import ecocacc.runner as runner

    import ecocacc.background_plots as plots_mod  # the figures' helper processes (matplotlib is imported there)

    import ecocacc.scenario as scenario

    scenario.load_scenario = timed(lambda *a, **k: "load scenario", scenario.load_scenario)
    import ecocacc.metrics as metrics

    runner.build_controller = timed(lambda sc, name, *a, **k: f"build {name}", runner.build_controller)
    runner.kinematic_summary = timed(lambda *a, **k: "summaries (runner)", runner.kinematic_summary)
    metrics.model_energy_J = timed(lambda *a, **k: "summaries (runner)", metrics.model_energy_J)
    runner.simulate = timed(lambda ctrl, *a, **k: f"closed loop {ctrl.name}", runner.simulate)
    runner.evaluate_trajectories = timed(lambda *a, **k: "evaluator", runner.evaluate_trajectories)
    runner.prepare_evaluator = timed(lambda *a, **k: "evaluator", runner.prepare_evaluator)  # its imports (--jobs)
    opt_ctrl.baseline_run = timed(lambda *a, **k: "optimum: baseline run", opt_ctrl.baseline_run)
    opt_nlp.solve_full_info = timed(lambda *a, **k: "optimum: NLP", opt_nlp.solve_full_info)
    if plots:  # the main process's wait for the helpers (and whatever it draws itself if one fails)
        start_plots = plots_mod.BackgroundPlotter.start

        def start(self, *a, **k):  # sending the figures' input, and the wait for them after the tables
            c0 = _children_cpu()   # the helpers are reaped in between (and nothing else: not a compiler)
            finish = timed(lambda *a, **k: "plot_run", start_plots)(self, *a, **k)

            def finish_counted(*a, **k):
                try:
                    return timed(lambda *a, **k: "plot_run", finish)(*a, **k)
                finally:  # once for all helpers (each helper's own thread measuring the process's children
                    # counted a helper reaped while another waited twice: the -1.1 s of "interpreter start and exit")
                    add("plots: helper processes' CPU", 0.0, _children_cpu() - c0)
            return finish_counted

        plots_mod.BackgroundPlotter.start = start
    report.write_run = timed(lambda *a, **k: "write_run", report.write_run)
    import ecocacc.jobs as jobs_mod  # simulate --jobs: the phases of a worker's lane come back with its answer

    worker_init, worker_answer = jobs_mod.Worker.__init__, jobs_mod.Worker.answer

    def init(self, names, run_one, *a, **k):
        def run_one_timed(name, report):  # in the worker: its phases are its own copy of the dict
            before = {n: list(v) for n, v in phases.items()}
            c0 = time.process_time()
            value = run_one(name, report)
            delta = {n: [w - before.get(n, [0.0, 0.0])[0], c - before.get(n, [0.0, 0.0])[1]]
                     for n, (w, c) in phases.items() if [w, c] != before.get(n)}
            delta["worker process's CPU"] = [0.0, time.process_time() - c0]
            return value, delta
        worker_init(self, names, run_one_timed, *a, **k)

    def answer(self):
        got = worker_answer(self)
        for name, (_, delta) in got.items():
            for n, (w, c) in delta.items():
                add(f"{n} (worker)" if not n.startswith("worker") else f"jobs: {n}", w, c)
        return {name: value for name, (value, _) in got.items()}

    jobs_mod.Worker.__init__, jobs_mod.Worker.answer = init, answer
    wait_timed = timed(lambda *a, **k: "jobs: wait for the workers", jobs_mod.wait)

    def wait(*a, **k):  # the workers are reaped in there: their whole CPU (fork to exit) is the children's delta
        c0 = _children_cpu()
        try:
            return wait_timed(*a, **k)
        finally:
            add("jobs: worker processes' CPU (whole)", 0.0, _children_cpu() - c0)

    jobs_mod.wait = wait
    import ecocacc.registry  # noqa: F401 - its factories import baseline_run lazily, from the module

    cli.program_setup()  # as the ecocacc program (ecocacc.cli.run): helper processes, the collector's thresholds
    args = ["simulate", config, "-o", out, "--quiet"] + ([] if plots else ["--no-plots"]) + \
        ([] if jobs == "default" else ["--jobs", jobs])
    t0 = time.perf_counter()
    try:
        cli.main(args, standalone_mode=False)
    except SystemExit as exc:  # --strict exits; simulate without it returns
        if exc.code not in (0, None):
            raise
    total = [time.perf_counter() - t_start, time.process_time() - c_start]
    children = _children_cpu() - children_start   # every child process reaped (helpers, workers, compilers)
    w, c = phases.pop("write_run", [0.0, 0.0])
    pw, pc = phases.pop("plot_run", [0.0, 0.0])   # inside write_run
    phases["writing"] = [w - pw, c - pc]
    if plots:
        phases["plots"] = [pw, pc]
    summary = json.loads((Path(out) / "summary.json").read_text())
    energies = {n: r.get("energy_kWh") for n, r in summary["runs"].items()}
    print("BENCH " + json.dumps({"phases": phases, "total_in_process": total, "children_cpu": children,
                                 "energy_kWh": energies}))
    from ecocacc.cli import fast_exit

    fast_exit(0)  # the program's own exit (ecocacc.cli.run): no interpreter teardown


# ---------------------------------------------------------------- parent
def _order(name: str) -> tuple[int, str]:
    for i, p in reversed(list(enumerate(PHASE_ORDER))):  # the longest pattern first ("plots: *" before "plots")
        if name == p or (p.endswith("*") and name.startswith(p[:-1])):
            return i, ""
    return len(PHASE_ORDER), name


def run_one(config: str, cache_env: str | None, plots: bool, jobs: str = "default") -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    if cache_env is not None:
        env["ECOCACC_CACHE_DIR"] = cache_env
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "run")
        load0 = os.getloadavg()[0]
        t0 = time.perf_counter()
        r0 = os.times()
        p = subprocess.run([sys.executable, __file__, "--child", config, out, "1" if plots else "0", jobs],
                           env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        r1 = os.times()
        load1 = os.getloadavg()[0]
    if p.returncode != 0:
        raise SystemExit(f"simulate {config} failed ({p.returncode}):\n{p.stderr[-3000:]}")
    line = next(ln for ln in p.stdout.splitlines() if ln.startswith("BENCH "))
    data = json.loads(line[6:])
    data["wall_s"] = wall
    data["cpu_s"] = (r1.children_user - r0.children_user) + (r1.children_system - r0.children_system)
    data["load"] = (load0, load1)
    data["stderr"] = p.stderr
    return data


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("configs", nargs="*", default=["configs/highway1.yaml"])
    ap.add_argument("--cache", default="cold,warm", help="cold, warm and/or user (comma-separated, in order)")
    ap.add_argument("--no-plots", action="store_true", help="simulate --no-plots")
    ap.add_argument("--jobs", default="default",
                    help="simulate --jobs for each run, comma-separated to alternate them (e.g. 1,2: every "
                         "config and cache state run once with each, in that order); default: simulate's own")
    args = ap.parse_args()
    states = [s.strip() for s in args.cache.split(",") if s.strip()]
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} (cores {os.cpu_count()}); "
          f"python {sys.version.split()[0]}")
    results = []
    with tempfile.TemporaryDirectory(prefix="ecocacc-bench-cache-") as cache:
        for cfg in args.configs:
            for state, jobs in ((st, j) for st in states for j in args.jobs.split(",")):
                env = None if state == "user" else cache if state in ("cold", "warm") else None
                if state == "cold":  # empty the shared temporary cache: this run builds everything
                    for f in Path(cache).iterdir():
                        f.unlink()
                d = run_one(cfg, env, not args.no_plots, jobs.strip())
                results.append((cfg, state, d))
                builds = sum("compiling" in ln for ln in d["stderr"].splitlines())
                print(f"\n{Path(cfg).stem}, code cache {state}, --jobs {jobs} ({builds} builds): whole process {d['wall_s']:.2f} s "
                      f"wall, {d['cpu_s']:.2f} s CPU; load average {d['load'][0]:.2f} -> {d['load'][1]:.2f}")
                print(f"  {'phase':28s} {'wall s':>8s} {'CPU s':>8s}")
                for name in sorted(d["phases"], key=_order):
                    w, c = d["phases"][name]
                    indent = "    " if name.startswith(SUB_ROWS) or name.endswith(WORKER) else "  "
                    print(f"{indent}{name:{30 - len(indent)}s} {w:8.2f} {c:8.2f}")
                inside = d["total_in_process"]
                added = [n for n in d["phases"] if not n.startswith(SUB_ROWS) and not n.endswith(WORKER)]
                accounted = sum(d["phases"][n][0] for n in added) + d["phases"].get("jobs: wait for the workers",
                                                                                    [0.0, 0.0])[0]
                cpu_acc = sum(d["phases"][n][1] for n in added)
                helpers_cpu = (d["phases"].get("plots: helper processes' CPU", [0.0, 0.0])[1]
                               + d["phases"].get("jobs: worker processes' CPU (whole)", [0.0, 0.0])[1])
                print(f"  {'rest of the command':28s} {inside[0] - accounted:8.2f} {inside[1] - cpu_acc:8.2f}")
                print(f"  {'other child processes (gcc)':28s} {0.0:8.2f} {d['children_cpu'] - helpers_cpu:8.2f}")
                print(f"  {'interpreter start and exit':28s} {d['wall_s'] - inside[0]:8.2f} "
                      f"{d['cpu_s'] - inside[1] - d['children_cpu']:8.2f}")
                print(f"  energies kWh: " + ", ".join(f"{n} {e:.6f}" for n, e in d["energy_kWh"].items()
                                                      if e is not None))
                sys.stdout.flush()
    print(f"\nload average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f}")


if __name__ == "__main__":
    if len(sys.argv) == 6 and sys.argv[1] == "--child":
        _child(sys.argv[2], sys.argv[3], sys.argv[4] == "1", sys.argv[5])
    else:
        main()
