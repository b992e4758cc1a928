"""User-input errors: one line naming the file, the key, the value and what is accepted."""

from __future__ import annotations

from typing import Any


class Problem(str):
    """What is wrong, when there is no value to quote (a missing file, a missing key): printed as is."""


class InputError(ValueError):
    """Bad user input. The CLI prints ``str(err)`` on one line and exits with status 2."""

    def __init__(self, file: str | None, key: str | None, value: Any, accepted: str):
        self.file = file
        self.key = key
        self.value = value
        self.accepted = accepted
        super().__init__(self._format())

    def _format(self) -> str:
        where = ": ".join(str(x) for x in (self.file, self.key) if x)
        head = f"{where}: " if where else ""
        if isinstance(self.value, Problem):
            return f"{head}{self.value}; expected {self.accepted}"
        return f"{head}{_short(self.value)} is not accepted; {self.accepted}"


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."
