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

Controllers that run at the same time (``simulate --jobs``, :mod:`ecocacc.runner`): each is started
with ``start(name, concurrent=True)``, counted and given a status by name (``update(n, name=...)``,
``status(text, name=...)``) and ended with :meth:`Progress.finish`. Off a terminal their lines
interleave, each named as above; on a terminal the one line shows every running controller side by
side (``label/eco [####----] 40% 880/2200 3s ETA 4s | optimal: NLP ...``) and a controller that
finishes leaves its own finished bar on a line above.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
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


@dataclass
class _Item:
    """One controller's count and clock."""

    name: str
    unit: str
    total: int
    t0: float
    done: int = 0
    last_log_t: float = 0.0
    last_log_frac: float = 0.0
    status: str | None = None


class Progress:
    """``with Progress(label, {controller: steps}) as p``: ``p.start(name)``, ``p.update(n)``; all no-ops when off."""

    def __init__(self, label: str, steps: dict[str, int], enabled: bool = True, stream: TextIO | None = None,
                 min_steps: int = 2000, tty: bool | None = None, clock=time.monotonic):
        self.label = label
        self.steps = dict(steps)
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)()) if tty is None else tty
        self.enabled = enabled and sum(self.steps.values()) >= min_steps
        self.clock = clock
        self.items: dict[str, _Item] = {}
        """The controllers started and not finished, in starting order (the last is the present one)."""
        self._last_draw = 0.0
        self.poll = None
        """Called first by ``update`` and ``status`` while workers run (their messages shown: ecocacc.jobs)."""

    @property
    def name(self) -> str | None:
        """The controller started last and not finished (the one ``update`` counts without a name)."""
        return next(reversed(self.items)) if self.items else None

    def __enter__(self) -> "Progress":
        if self.enabled:
            _ACTIVE.append(self)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self in _ACTIVE:
            _ACTIVE.remove(self)
        if self.enabled and self.items and exc_type is None:
            for name in list(self.items):
                self.finish(name)
        elif self.enabled and self.tty and self.items:
            self.stream.write("\n")
            self.stream.flush()

    # ------------------------------------------------------------------
    def start(self, name: str, total: int | None = None, unit: str = "steps", concurrent: bool = False) -> None:
        """Count ``name`` from now; without ``concurrent`` the controllers still running are finished first."""
        if self.enabled and not concurrent:
            for other in list(self.items):
                self.finish(other)
        now = self.clock()
        self.items.pop(name, None)
        self.items[name] = _Item(name, unit, int(total if total is not None else self.steps.get(name, 0)), now,
                                 last_log_t=now)
        self._last_draw = now
        if self.enabled and not self.tty:
            self._log(self.items[name], "started")

    def _item(self, name: str | None) -> _Item | None:
        """The item ``name`` (the present one without a name, or when ``name`` has not been started)."""
        if self.poll is not None:
            self.poll()
        if not self.enabled:
            return None
        return self.items.get(name) if name in self.items else self.items.get(self.name)

    def update(self, n: int, name: str | None = None) -> None:
        item = self._item(name)
        if item is None:
            return
        item.done = min(item.done + int(n), item.total) if item.total else item.done + int(n)
        now = self.clock()
        if self.tty:
            if now - self._last_draw >= REDRAW_S:
                self._draw(now)
        else:
            frac = item.done / item.total if item.total else 0.0
            if item.total and item.done >= item.total:
                return  # the 'done' line follows
            if now - item.t0 < LOG_AFTER_S:
                return
            if frac - item.last_log_frac >= LOG_EVERY_FRACTION - 1e-12 or now - item.last_log_t >= LOG_EVERY_S:
                self._log(item, None)
                item.last_log_frac = frac
                item.last_log_t = now

    __call__ = update

    def set(self, done: int, total: int | None = None, name: str | None = None) -> None:
        """Set the count of the present item (or of ``name``) directly (``done`` of ``total``)."""
        item = self._item(name)
        if item is None:
            return
        if total is not None:
            item.total = int(total)
        self.update(int(done) - item.done, name=item.name)

    def status(self, text: str, force: bool = False, name: str | None = None) -> None:
        """A status of the present item (or of ``name``: e.g. solver iterations) without changing its count.

        Terminal: the item's line shows ``text`` (redrawn at most every 0.2 s). Off a terminal:
        one log line at most every 30 s; ``force`` logs it anyway (first and last status)."""
        item = self._item(name)
        if item is None:
            return
        item.status = text
        now = self.clock()
        if self.tty:
            if force or now - self._last_draw >= REDRAW_S:
                self._draw(now)
        elif force or now - item.last_log_t >= LOG_EVERY_S:
            self.stream.write(f"{self.label}/{item.name}: {text}\n")
            self.stream.flush()
            item.last_log_t = now

    def finish(self, name: str) -> None:
        """``name`` is done: its last line (a full bar on a terminal, ``done, N steps in T`` off it)."""
        item = self.items.get(name)
        if item is None:
            return
        if not self.enabled:
            del self.items[name]
            return
        now = self.clock()
        if self.tty:
            item.done = item.total or item.done
            item.status = None
            others = [i for i in self.items.values() if i is not item]
            self.stream.write(f"\r{self._segment(item, now, 24)}" + " " * self._pad(others, now) + "\n")
            del self.items[name]
            if self.items:
                self._draw(now)
        else:
            count = f", {item.done} {item.unit}" if item.total != 1 else ""
            self.stream.write(f"{self.label}/{item.name}: done{count} in {_fmt_s(now - item.t0)}\n")
            del self.items[name]
        self.stream.flush()

    # ------------------------------------------------------------------
    def _eta(self, item: _Item, now: float) -> str:
        if not item.done or not item.total:
            return "ETA --"
        rate = (now - item.t0) / item.done
        return f"ETA {_fmt_s(rate * (item.total - item.done))}"

    def _text(self, item: _Item, now: float) -> str:
        pct = 100.0 * item.done / item.total if item.total else 0.0
        return (f"{self.label}/{item.name}: {pct:3.0f}% ({item.done}/{item.total} {item.unit}), "
                f"{_fmt_s(now - item.t0)} elapsed, {self._eta(item, now)}")

    def _segment(self, item: _Item, now: float, width: int) -> str:
        if item.status is not None:
            return f"{self.label}/{item.name}: {item.status} ({_fmt_s(now - item.t0)} elapsed)"
        frac = item.done / item.total if item.total else 0.0
        bar = "#" * int(round(width * frac)) + "-" * (width - int(round(width * frac)))
        return (f"{self.label}/{item.name} [{bar}] {100.0 * frac:3.0f}% {item.done}/{item.total} "
                f"{_fmt_s(now - item.t0)} {self._eta(item, now)}")

    def _line(self, items, now: float) -> str:
        width = 24 if len(items) <= 1 else 12
        return " | ".join(self._segment(i, now, width) for i in items)

    def _pad(self, others, now: float) -> int:
        """Spaces that blank what the line of every running controller showed beyond a shorter one."""
        return 3 + (len(self._line(others, now)) + 3 if others else 0)

    def _draw(self, now: float) -> None:
        self.stream.write(f"\r{self._line(list(self.items.values()), now)}   ")
        self.stream.flush()
        self._last_draw = now

    def _log(self, item: _Item, what: str | None) -> None:
        now = self.clock()
        text = f"{self.label}/{item.name}: {what}" if what else self._text(item, now)
        self.stream.write(text + "\n")
        self.stream.flush()
