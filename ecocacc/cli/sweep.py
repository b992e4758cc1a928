"""``ecocacc sweep``: a parameter study on Dask distributed, with progress and resume."""

from __future__ import annotations

import logging
import os
import signal
import sys
import time
from pathlib import Path

import click

from .common import UserError, handle_errors, progress_wanted, quiet_option


THREAD_ENV = {k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                 "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")}
"""Each worker process does single-threaded math: one run is one core's work, so N workers use N cores
and do not fight over them (BLAS/OpenMP pools read these when they load, so they are set before the
worker process starts). Workers of an existing cluster (--scheduler) are configured by whoever started them."""


class Interrupted(BaseException):
    """SIGTERM, raised like KeyboardInterrupt (not an Exception: no handler of task errors may swallow it)."""


def _raise_interrupt(signum, frame):
    raise Interrupted(signal.Signals(signum).name)


def _client(workers: int, scheduler: str | None):
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:  # pragma: no cover - dask is a dependency
        raise UserError("ecocacc sweep needs dask[distributed]: pip install -e . installs it") from None
    if scheduler:
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError) as exc:
            raise UserError(f"--scheduler: {scheduler!r} is not accepted; the address of a running Dask "
                            f"scheduler, e.g. tcp://host:8786 ({type(exc).__name__}: {exc})") from None
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address="127.0.0.1:0",
                           silence_logs=logging.ERROR, env=dict(THREAD_ENV))
    return Client(cluster), cluster


@click.command()
@click.argument("study_file", metavar="STUDY.yaml", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--out", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Study folder: runs/<run_id>/, study.parquet, plots/. Rerunning resumes.")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Worker processes of the local Dask cluster (default: the number of CPUs).")
@click.option("--scheduler", metavar="ADDRESS", default=None,
              help="Use a running Dask scheduler (tcp://host:8786) instead of a local cluster; the "
                   "workers must see the same files (configs, traces, the study folder).")
@click.option("--no-run-plots", is_flag=True, help="Skip the per-run PNG figures (the study's plots/ are kept).")
@quiet_option
@handle_errors
def sweep(study_file: Path, out: Path, workers: int | None, scheduler: str | None, no_run_plots: bool,
          quiet: bool):
    """Run every point of the parameter study STUDY.yaml, in parallel on Dask.

    Each point is a normal run folder DIR/runs/<run_id>/ (run_id: a stable
    hash of the resolved scenario); completed runs are reused, failed ones
    recorded (DIR/failed/) and tried again next time. Writes
    DIR/study.parquet (one row per point and controller) and DIR/plots/.

    \b
    Example:
      ecocacc sweep configs/studies/forecast_robustness.yaml -o studies/robustness --workers 2
    """
    from ..study import eta_text, execute_run, load_study, plot_study, prepare, record_failure, study_table

    study = load_study(study_file)          # every point validated before anything runs
    out = out.resolve()
    todo, done = prepare(study, out)
    n_points, n_runs = len(study.runs), len(todo) + len(done)
    log = sys.stderr
    click.echo(f"{study.name}: {n_points} points, {n_runs} distinct runs, {len(done)} reused, {len(todo)} to run",
               err=True)
    failures = 0
    if todo:
        old = {s: signal.signal(s, _raise_interrupt) for s in (signal.SIGTERM,)}
        client = cluster = None
        try:
            client, cluster = _client(workers or min(os.cpu_count() or 1, len(todo)), scheduler)
            # largest runs first (submission order and priority), so no worker is left alone with a long one
            order = sorted(todo, key=lambda rid: -todo[rid].cost)
            futures = {client.submit(execute_run, rid, str(out / "scenarios" / f"{rid}.yaml"), str(out),
                                     not no_run_plots, key=f"ecocacc-run-{rid}", pure=False,
                                     priority=len(order) - i): rid
                       for i, rid in enumerate(order)}
            from dask.distributed import as_completed

            t0 = time.perf_counter()
            bar = progress_wanted(quiet)
            status = {"failed": 0}
            pb = (click.progressbar(length=len(todo), label="runs", show_eta=True, file=log,
                                    item_show_func=lambda _: f"{status['failed']} failed") if bar else None)
            if pb is not None:
                pb.__enter__()
            try:
                for i, fut in enumerate(as_completed(futures), start=1):
                    try:
                        res = fut.result()
                    except Exception as exc:  # the worker died (e.g. a crash in a solver): record, go on
                        res = record_failure(out, futures[fut], f"{type(exc).__name__}: {exc}")
                    if res["status"] != "ok":
                        failures += 1
                        status["failed"] = failures
                    if pb is not None:
                        pb.update(1, res["run_id"])
                    elif not quiet:
                        el = time.perf_counter() - t0
                        eta = el / i * (len(todo) - i)
                        r = todo[res["run_id"]]
                        extra = f": {res['error']}" if res["status"] != "ok" else ""
                        click.echo(f"[{i}/{len(todo)}] {res['run_id']} {r.scenario} {res['status']} "
                                   f"({res['wall_s']:.1f} s){extra}; {failures} failed, ETA {eta_text(eta)}",
                                   err=True)
            finally:
                if pb is not None:
                    pb.__exit__(None, None, None)
        except (KeyboardInterrupt, Interrupted):
            click.echo(f"interrupted: the completed runs are kept in {out / 'runs'}; rerun the same command "
                       "to finish the others", err=True)
            _close(client, cluster)
            sys.exit(130)
        finally:
            for s, h in old.items():
                signal.signal(s, h)
        _close(client, cluster)
    df = study_table(study, out)
    from ..report import atomic_file

    with atomic_file(out / "study.parquet") as tmp:
        df.to_parquet(tmp, index=False)
        tmp.chmod(0o644)
    plots = plot_study(df, study.keys, out / "plots")
    bad = df[df["status"] != "ok"]["run_id"].nunique()
    coll = int(df["collision"].fillna(False).sum())
    click.echo(f"wrote {out / 'study.parquet'} ({len(df)} rows; {bad} failed runs, {coll} rows with a collision) "
               f"and {len(plots)} plots")


def _close(client, cluster):
    for obj in (client, cluster):
        if obj is not None:
            try:
                obj.close()
            except Exception:  # already gone on an interrupt
                pass
