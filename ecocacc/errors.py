"""User-input errors: one line naming the file, the key, the value and what is accepted."""

from __future__ import annotations

from typing import Any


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
        value = _short(self.value)
        head = f"{where}: " if where else ""
        return f"{head}{value} is not accepted; {self.accepted}"


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."
