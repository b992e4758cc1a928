"""Stopping when asked: SIGINT and SIGTERM end a command within a second or two.

CasADi catches a Ctrl-C that arrives inside a solve: IPOPT returns with
``NonIpopt_Exception_Thrown`` and Python never sees the KeyboardInterrupt,
so the run went on as if nothing had happened (and recorded the aborted
solve). Here the signal handler records the request in a flag before it
raises; every solver call site and the closed-loop engine call
:func:`check` after each solve, which re-raises the interrupt, so an
interrupted solve is never recorded as a result.

Only the first signal raises; later ones just set the flag, so the clean-up
of temporary folders that the first one started is not cut short.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator

_requested = False


def requested() -> bool:
    """Whether SIGINT/SIGTERM arrived since :func:`handling_signals` started."""
    return _requested


def request() -> None:
    global _requested
    _requested = True


def check() -> None:
    """Raise KeyboardInterrupt if an interrupt was requested (call after every solver call)."""
    if _requested:
        raise KeyboardInterrupt


def _handler(signum, frame):  # noqa: ARG001 - signal handler signature
    global _requested
    first = not _requested
    _requested = True
    if first:
        raise KeyboardInterrupt


@contextmanager
def handling_signals() -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM set the flag and raise KeyboardInterrupt (once).

    Restores the previous handlers afterwards. Outside the main thread (where
    Python allows no handlers) it only resets the flag.
    """
    global _requested
    _requested = False
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    for s in old:
        signal.signal(s, _handler)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        _requested = False
