"""Progress on stderr, on a terminal and off it.

On a terminal: one bar per controller, named, with an ETA from the average
rate since that controller started (steady, not the jumpy last-few-updates
estimate), finished with a newline so each controller keeps its own line.
Off a terminal (CI, nohup, ``2> log``): one line when a controller starts
and one when it finishes, and, once it has run for ``LOG_AFTER_S``, a line at
every further ~10 % or 30 s, whichever comes first (so a controller done in
a second writes two lines, not eleven). Runs shorter than ``min_steps`` in total show nothing.

A long computation inside one step (the optimum's whole-trace NLP) reports
through :func:`active` and :meth:`Progress.status`: a status line on a
terminal, off it a log line at most every 30 s (and the first and last).
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

LOG_EVERY_FRACTION = 0.1
LOG_EVERY_S = 30.0
LOG_AFTER_S = 5.0
REDRAW_S = 0.2

_ACTIVE: list["Progress"] = []


def active() -> "Progress | None":
    """The innermost enabled :class:`Progress` now open (``with``), or None (quiet, tests, library use)."""
    return _ACTIVE[-1] if _ACTIVE else None


def _fmt_s(seconds: float) -> str:
    seconds = int(round(max(seconds, 0.0)))
    if seconds >= 3600:
        return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m"
    if seconds >= 60:
        return f"{seconds // 60}m{seconds % 60:02d}s"
    return f"{seconds}s"


class Progress:
    """``with Progress(label, {controller: steps}) as p``: ``p.start(name)``, ``p.update(n)``; both no-ops when off."""

    def __init__(self, label: str, steps: dict[str, int], enabled: bool = True, stream: TextIO | None = None,
                 min_steps: int = 2000, tty: bool | None = None, clock=time.monotonic):
        self.label = label
        self.steps = dict(steps)
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)()) if tty is None else tty
        self.enabled = enabled and sum(self.steps.values()) >= min_steps
        self.clock = clock
        self.name: str | None = None
        self.unit = "steps"
        self.done = 0
        self.total = 0
        self.t0 = 0.0
        self._last_draw = 0.0
        self._last_log_t = 0.0
        self._last_log_frac = 0.0

    def __enter__(self) -> "Progress":
        if self.enabled:
            _ACTIVE.append(self)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self in _ACTIVE:
            _ACTIVE.remove(self)
        if self.enabled and self.name is not None and exc_type is None:
            self._finish()
        elif self.enabled and self.tty and self.name is not None:
            self.stream.write("\n")
            self.stream.flush()

    # ------------------------------------------------------------------
    def start(self, name: str, total: int | None = None, unit: str = "steps") -> None:
        if self.enabled and self.name is not None:
            self._finish()
        self.name = name
        self.unit = unit
        self.total = int(total if total is not None else self.steps.get(name, 0))
        self.done = 0
        self.t0 = self._last_log_t = self._last_draw = self.clock()
        self._last_log_frac = 0.0
        if self.enabled and not self.tty:
            self._log("started")

    def update(self, n: int) -> None:
        if not self.enabled or self.name is None:
            return
        self.done = min(self.done + int(n), self.total) if self.total else self.done + int(n)
        now = self.clock()
        if self.tty:
            if now - self._last_draw >= REDRAW_S:
                self._draw(now)
        else:
            frac = self.done / self.total if self.total else 0.0
            if self.total and self.done >= self.total:
                return  # the 'done' line follows
            if now - self.t0 < LOG_AFTER_S:
                return
            if frac - self._last_log_frac >= LOG_EVERY_FRACTION - 1e-12 or now - self._last_log_t >= LOG_EVERY_S:
                self._log(None)
                self._last_log_frac = frac
                self._last_log_t = now

    __call__ = update

    def set(self, done: int, total: int | None = None) -> None:
        """Set the count of the present item directly (``done`` of ``total``)."""
        if total is not None:
            self.total = int(total)
        if self.enabled and self.name is not None:
            self.update(int(done) - self.done)

    def status(self, text: str, force: bool = False) -> None:
        """A status of the present item (e.g. solver iterations) without changing its count.

        Terminal: the item's line shows ``text`` (redrawn at most every 0.2 s). Off a terminal:
        one log line at most every 30 s; ``force`` logs it anyway (first and last status)."""
        if not self.enabled or self.name is None:
            return
        now = self.clock()
        if self.tty:
            if force or now - self._last_draw >= REDRAW_S:
                self.stream.write(f"\r{self.label}/{self.name}: {text} ({_fmt_s(now - self.t0)} elapsed)   ")
                self.stream.flush()
                self._last_draw = now
        elif force or now - self._last_log_t >= LOG_EVERY_S:
            self.stream.write(f"{self.label}/{self.name}: {text}\n")
            self.stream.flush()
            self._last_log_t = now

    # ------------------------------------------------------------------
    def _eta(self, now: float) -> str:
        if not self.done or not self.total:
            return "ETA --"
        rate = (now - self.t0) / self.done
        return f"ETA {_fmt_s(rate * (self.total - self.done))}"

    def _text(self, now: float) -> str:
        pct = 100.0 * self.done / self.total if self.total else 0.0
        return (f"{self.label}/{self.name}: {pct:3.0f}% ({self.done}/{self.total} {self.unit}), "
                f"{_fmt_s(now - self.t0)} elapsed, {self._eta(now)}")

    def _draw(self, now: float) -> None:
        width = 24
        frac = self.done / self.total if self.total else 0.0
        bar = "#" * int(round(width * frac)) + "-" * (width - int(round(width * frac)))
        pct = 100.0 * frac
        self.stream.write(f"\r{self.label}/{self.name} [{bar}] {pct:3.0f}% {self.done}/{self.total} "
                          f"{_fmt_s(now - self.t0)} {self._eta(now)}   ")
        self.stream.flush()
        self._last_draw = now

    def _log(self, what: str | None) -> None:
        now = self.clock()
        text = f"{self.label}/{self.name}: {what}" if what else self._text(now)
        self.stream.write(text + "\n")
        self.stream.flush()

    def _finish(self) -> None:
        now = self.clock()
        if self.tty:
            self.done = self.total or self.done
            self._draw(now)
            self.stream.write("\n")
        else:
            count = f", {self.done} {self.unit}" if self.total != 1 else ""
            self.stream.write(f"{self.label}/{self.name}: done{count} in {_fmt_s(now - self.t0)}\n")
        self.stream.flush()
        self.name = None
