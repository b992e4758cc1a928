"""The controllers of one run side by side: forked worker processes (``ecocacc simulate --jobs N``).

JOBS_NOTE: a run's time is almost all in two controllers, the Eco-CACC's closed loop and the
optimum's whole-trace NLP (highway1: 6.3 s and 3.1 s; udds: 44 s and 78 s, one after the other
before this). :func:`lanes` shares the controllers of a run out into at most ``jobs`` lanes: the
heavy ones (``HEAVY``) one per lane in scenario order, the baselines (a fraction of a second each)
in the first lane, which the main process runs itself; each further lane runs in a worker made by
``os.fork`` once every controller is built (:func:`ecocacc.runner.run_scenario`). Fork, not a fresh
interpreter (the figures' helpers, :mod:`ecocacc.background_plots`) and not a pool (Dask in
``ecocacc sweep``): the worker starts at once with the built controllers, the loaded compiled
code and the recorded baseline run already in its memory (a fresh process would spend ~2 s of CPU
importing and building them again on the same two cores), and it runs the very same objects with
the same code, so its trajectories are the sequential run's to the bit (tests/test_jobs.py hashes
them). Only the finished trajectories and summaries travel back (pickled through a pipe). Inside its lane
the optimum's NLP forks once more (:func:`ecocacc.optimum.nlp._map_windows`, WINDOWS_NOTE): its windows run in
two independent chains, the second in a child, so the core of a lane that finished early works on the optimum.

A worker's progress reaches the main process's display through a second, non-blocking pipe:
small messages (start, count, status, finish), each written whole or not at all, so a worker never
waits for a busy main process (a count lost then is made good by the next, they are totals). The
main process reads them whenever its own display is called (:attr:`ecocacc.cli.progress.Progress.poll`)
and while it waits.

Stopping: a worker keeps the command's signal handling (:mod:`ecocacc.interrupt`), so Ctrl-C in the
terminal (which signals the whole process group) stops it as it stops the main process; the main
process, on its way out for any reason (an interrupt, an error in its own lane), ends the workers
still running (SIGTERM, then SIGKILL after ``STOP_GRACE_S``) and reaps them, before the run folder
would be written, so nothing is written. An error raised in a worker (an exception a controller's
own failure policy did not handle) is raised again in the main process, as the sequential run
would raise it; a worker that dies without an answer (a crash in compiled code, killed) is a
:class:`WorkerError`, one line. Forking needs a process with no other threads (locks another thread
holds would stay locked in the child): otherwise, and where there is no fork, the run is sequential.
"""

from __future__ import annotations

import os
import pickle
import select
import signal
import struct
import threading
import time
import traceback
from typing import Any, Callable, Iterable

HEAVY = ("eco-cacc", "offline-optimal")
"""Controller types that take seconds to minutes (an MPC solve per step, one whole-trace NLP); the
baselines take a fraction of a second (benchmarks/bench_simulate.py)."""

STOP_GRACE_S = 2.0
"""Time a worker has to stop on SIGTERM (its solve returns within a second, ecocacc.interrupt) before SIGKILL."""

_SEND_EVERY_S = 0.2   # a worker's count and status at most this often (the display redraws at this rate)
_HEADER = struct.Struct("!I")


class WorkerError(RuntimeError):
    """A worker process ended without an answer; the CLI prints it as one line."""


def available_cores() -> int:
    """The cores this process may run on (``os.sched_getaffinity``; ``os.cpu_count`` where it is missing)."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def lanes(types: dict[str, str], jobs: int) -> list[list[str]]:
    """Controller names (``{name: type}``, scenario order) in at most ``jobs`` lanes; the first for the main process.

    The heavy controllers go one per lane, round robin in scenario order; the others join the first lane.
    Each lane keeps scenario order. One lane when ``jobs`` is 1 or there is at most one heavy controller."""
    heavy = [n for n, t in types.items() if t in HEAVY]
    count = max(1, min(int(jobs), len(heavy)))
    groups: list[set[str]] = [set() for _ in range(count)]
    for i, name in enumerate(heavy):
        groups[i % count].add(name)
    groups[0].update(n for n in types if n not in heavy)
    return [[n for n in types if n in g] for g in groups]


def can_fork() -> bool:
    return hasattr(os, "fork") and threading.active_count() == 1


# ---------------------------------------------------------------------------- the worker's side
class _Reporter:
    """In a worker: the display of :mod:`ecocacc.cli.progress` as messages to the main process."""

    def __init__(self, fd: int | None):
        self.fd = fd
        self.name: str | None = None
        self.done = 0
        self._last = 0.0

    def send(self, *message: Any) -> None:
        if self.fd is None:
            return
        body = pickle.dumps(message)
        if len(body) > 3000:  # a status text that long is cut (each message must stay under PIPE_BUF)
            body = pickle.dumps(message[:-1] + (str(message[-1])[:500],))
        try:
            os.write(self.fd, _HEADER.pack(len(body)) + body)
        except BlockingIOError:  # the main process is busy: skip this one (the next count is a total)
            pass

    def update(self, n: int, name: str | None = None) -> None:  # noqa: ARG002 - as Progress.update
        self.done += int(n)
        now = time.monotonic()
        if now - self._last >= _SEND_EVERY_S:
            self._last = now
            self.send("count", self.name, self.done)

    __call__ = update

    def status(self, text: str, force: bool = False, name: str | None = None) -> None:  # noqa: ARG002
        now = time.monotonic()
        if force or now - self._last >= _SEND_EVERY_S:
            self._last = now
            self.send("status", self.name, bool(force), str(text))


def _work(names: list[str], run_one: Callable, result_fd: int, progress_fd: int | None) -> int:
    from . import interrupt
    from .cli import progress as progress_display

    reporter = _Reporter(progress_fd)
    # the display the controllers find (the optimum's NLP status) is the main process's, through the pipe
    progress_display._ACTIVE[:] = [reporter] if progress_fd is not None and progress_display._ACTIVE else []
    status = 0
    try:
        results = {}
        for name in names:
            reporter.name, reporter.done = name, 0
            reporter.send("start", name)
            results[name] = run_one(name, reporter.update if progress_fd is not None else None)
            reporter.send("count", name, reporter.done)
            reporter.send("finish", name)
        interrupt.check()
        payload = pickle.dumps(("ok", results), protocol=pickle.HIGHEST_PROTOCOL)
    except KeyboardInterrupt:
        return 130
    except Exception as exc:  # raised again in the main process
        text = traceback.format_exc()
        try:
            payload = pickle.dumps(("error", exc, text))
        except Exception:  # an exception that does not pickle: its text
            payload = pickle.dumps(("error", RuntimeError(f"{type(exc).__name__}: {exc}"), text))
        status = 1
    view = memoryview(payload)
    while view:
        view = view[os.write(result_fd, view):]
    return status


def _child(names, run_one, result_fd, progress_fd) -> None:
    """The forked process: run the lane, answer, and end here whatever happens (never return into the caller)."""
    from . import interrupt

    status = 1
    try:
        try:
            for s in (signal.SIGINT, signal.SIGTERM):
                signal.signal(s, interrupt._handler)  # at most one KeyboardInterrupt, as in the command
            status = _work(names, run_one, result_fd, progress_fd)
        except KeyboardInterrupt:
            status = 130
        except BaseException:  # noqa: BLE001 - nothing may return from a forked child
            status = 1
    finally:
        try:
            os._exit(status)
        finally:
            os._exit(130)


# ---------------------------------------------------------------------------- the main process's side
class Worker:
    """One forked lane, seen from the main process."""

    def __init__(self, names: list[str], run_one: Callable[[str, Callable | None], Any], progress: bool):
        self.names = list(names)
        r_res, w_res = os.pipe()
        r_prog, w_prog = os.pipe()
        os.set_blocking(w_prog, False)
        pid = os.fork()
        if pid == 0:  # pragma: no cover - the child's coverage is not collected
            os.close(r_res)
            os.close(r_prog)
            _child(self.names, run_one, w_res, w_prog if progress else None)
        os.close(w_res)
        os.close(w_prog)
        self.pid = pid
        self.result_fd: int | None = r_res
        self.progress_fd: int | None = r_prog
        os.set_blocking(r_prog, False)
        self.result = bytearray()
        self._pending = bytearray()
        self.status: int | None = None

    def read_progress(self, on_message: Callable[[tuple], None]) -> None:
        """Hand every whole message that arrived to ``on_message`` (non-blocking)."""
        if self.progress_fd is None:
            return
        while True:
            try:
                chunk = os.read(self.progress_fd, 65536)
            except BlockingIOError:
                break
            if not chunk:
                os.close(self.progress_fd)
                self.progress_fd = None
                break
            self._pending += chunk
        while len(self._pending) >= _HEADER.size:
            (n,) = _HEADER.unpack_from(self._pending)
            if len(self._pending) < _HEADER.size + n:
                break
            message = pickle.loads(bytes(self._pending[_HEADER.size:_HEADER.size + n]))
            del self._pending[:_HEADER.size + n]
            on_message(message)

    def read_result(self) -> bool:
        """Read what is there of the answer; True once it is complete (the worker closed its end)."""
        chunk = os.read(self.result_fd, 1 << 20)
        if chunk:
            self.result += chunk
            return False
        os.close(self.result_fd)
        self.result_fd = None
        _, status = os.waitpid(self.pid, 0)
        self.status = status
        return True

    def answer(self) -> dict[str, Any]:
        """The lane's results ``{name: run_one's value}``; a worker's exception raised again; WorkerError if none."""
        try:
            answer = pickle.loads(bytes(self.result)) if self.result else None
        except Exception:  # noqa: BLE001 - a truncated answer: the worker died while writing
            answer = None
        if isinstance(answer, tuple) and answer and answer[0] == "ok":
            return answer[1]
        if isinstance(answer, tuple) and answer and answer[0] == "error":
            raise answer[1]
        if self.status is not None and os.WIFEXITED(self.status) and os.WEXITSTATUS(self.status) == 130:
            raise KeyboardInterrupt
        how = (f"signal {signal.Signals(os.WTERMSIG(self.status)).name}" if self.status is not None
               and os.WIFSIGNALED(self.status) else f"exit status {os.waitstatus_to_exitcode(self.status or 0)}")
        raise WorkerError(f"the worker process running {', '.join(self.names)} ended without a result ({how}); "
                          "run again with --jobs 1 to run them in this process")

    def stop(self) -> None:
        """End the worker if it still runs (SIGTERM, SIGKILL after STOP_GRACE_S) and reap it; close the pipes."""
        for attr in ("result_fd", "progress_fd"):
            fd = getattr(self, attr)
            if fd is not None:
                os.close(fd)
                setattr(self, attr, None)
        if self.status is not None:
            return
        try:
            os.kill(self.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        deadline = time.monotonic() + STOP_GRACE_S
        while True:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.status = status
                return
            if time.monotonic() > deadline:
                os.kill(self.pid, signal.SIGKILL)
                _, self.status = os.waitpid(self.pid, 0)
                return
            time.sleep(0.02)


def wait(workers: Iterable[Worker], on_message: Callable[[tuple], None] | None) -> dict[str, Any]:
    """Every worker's results (their lanes merged), showing their progress meanwhile."""
    workers = list(workers)
    ignore = (lambda m: None)
    busy = {w for w in workers if w.result_fd is not None}
    while busy:
        fds = {w.result_fd: w for w in busy}
        fds.update({w.progress_fd: w for w in workers if w.progress_fd is not None})
        ready, _, _ = select.select(list(fds), [], [], 1.0)
        for fd in ready:
            w = fds[fd]
            if fd == w.progress_fd:
                w.read_progress(on_message or ignore)
            elif fd == w.result_fd and w.read_result():  # (not a pipe closed since the select)
                w.read_progress(on_message or ignore)  # its last messages (written before its answer)
                busy.discard(w)
    results: dict[str, Any] = {}
    for w in workers:
        results.update(w.answer())
    return results
