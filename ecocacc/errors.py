"""User-input errors: one line naming the file, the key, the value and what is accepted.

There is one error type for bad input, :class:`InputError` (the parameter
objects' :class:`ecocacc.params.ParameterError` is a subclass without a file),
and one converter from a pydantic ``ValidationError``,
:func:`from_validation`. A value is never ``repr()``-ed whole into a
message: :func:`short` walks at most a few levels and items of a structure
(a YAML alias bomb expands to billions of items) and cuts the text.
"""

from __future__ import annotations

import math
import reprlib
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
        where = ": ".join(short(x, 200, quote=False) for x in (self.file, self.key) if x)
        head = f"{where}: " if where else ""
        accepted = short(self.accepted, 400, quote=False)
        if isinstance(self.value, Problem):
            return f"{head}{short(self.value, 300, quote=False)}; expected {accepted}"
        return f"{head}{short(self.value)} is not accepted; {accepted}"


class _BoundedRepr(reprlib.Repr):
    def __init__(self):
        super().__init__()
        self.maxlevel = 3
        self.maxdict = self.maxlist = self.maxtuple = self.maxset = self.maxfrozenset = 4
        self.maxstring = self.maxother = 60
        self.maxlong = 40

    def repr_float(self, x, level):  # noqa: ARG002 - reprlib signature
        return repr(x) if math.isfinite(x) else str(x)


_REPR = _BoundedRepr()


def _plain(value: Any) -> Any:
    """numpy scalars as the Python numbers they are (``nan``, not ``np.float64(nan)``)."""
    item = getattr(value, "item", None)
    if item is not None and getattr(value, "shape", None) == ():
        try:
            return item()
        except (TypeError, ValueError):
            return value
    return value


def short(value: Any, limit: int = 80, quote: bool = True) -> str:
    """A bounded, one-line text of ``value`` (repr when ``quote``) of at most ``limit`` characters."""
    value = _plain(value)
    if quote or not isinstance(value, str):
        text = _REPR.repr(value)
    else:
        text = value[: limit * 4]
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


_short = short  # the old private name


def from_validation(exc, file: str | None = None, prefix: str = "") -> InputError:
    """The first error of a pydantic ``ValidationError`` as an InputError naming the dotted key path."""
    err = exc.errors()[0]
    # pydantic adds union member and validator names to the location (e.g. `str`,
    # `dict[str,any]`, `function-after[...]`); they mean nothing to a user.
    loc = [str(p) for p in err.get("loc", ()) if p != "__root__"]
    loc = [p for p in loc if not (p in ("str", "int", "float", "bool", "list", "dict") or "[" in p or p.startswith("function-"))]
    key = ".".join(([prefix] if prefix else []) + loc) or None
    value = err.get("input")
    typ = err.get("type", "")
    msg = err.get("msg", "invalid value")
    if typ == "extra_forbidden":
        value = Problem("unknown key")
        msg = "only the keys this section defines (check the spelling; see README or --help)"
    elif typ == "missing":
        value = Problem("missing key")
        msg = "a value for this required key"
    else:
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        if key is None:
            # a check of the whole document: never quote the document itself
            return InputError(file, None, Problem(msg), "a document as the README describes")
    return InputError(file, key, value, msg)
