"""Evaluator preset files: the output of ``ecocacc calibrate``, named by scenarios and commands.

A preset file is YAML::

    vehicle: bmw-i3            # the vehicle preset it was calibrated for
    source: ...                # the command that wrote it
    evaluator:                 # overrides of the evaluator's parameters, {block: {field: value}}
      motor: {copper_loss_scale: 1.44, ...}
      climate: {...}
    fit: {...}                 # the fit's report (files, phases, intervals, residuals): informative

Only ``evaluator`` is applied; it is validated like a scenario's ``evaluator:``
overrides (unknown block or field, value out of range: one-line error naming
the file and the key). A scenario names one with ``evaluator: {preset: FILE}``
(relative to the scenario file), the commands with ``--preset FILE``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import yaml

from ..errors import InputError, Problem
from ..params import ParameterError
from .params import QSSParams

TOP_KEYS = ("vehicle", "source", "evaluator", "fit")


def read_preset_file(path: str | Path) -> dict[str, Any]:
    """The validated content of a preset file (InputError naming the file and key)."""
    path = Path(path)
    name = str(path)
    if not path.exists():
        raise InputError(name, None, Problem("missing file"), "an evaluator preset YAML written by `ecocacc calibrate`")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError:
        raise InputError(name, None, Problem("not valid YAML"), "an evaluator preset YAML written by `ecocacc calibrate`") from None
    if not isinstance(raw, Mapping):
        raise InputError(name, None, Problem("not a mapping"), f"a YAML mapping with the keys {', '.join(TOP_KEYS)}")
    for k in raw:
        if k not in TOP_KEYS:
            raise InputError(name, str(k), Problem("unknown key"), f"the keys {', '.join(TOP_KEYS)}")
    ev = raw.get("evaluator")
    if not isinstance(ev, Mapping):
        raise InputError(name, "evaluator", Problem("missing or not a mapping"),
                         "evaluator: {block: {field: value}} overrides of the evaluator's parameters")
    if "preset" in ev:
        raise InputError(name, "evaluator.preset", ev["preset"], "no nested presets in a preset file")
    return dict(raw)


def apply_preset_file(q: QSSParams, path: str | Path, vehicle: str | None = None) -> QSSParams:
    """``q`` with the preset file's evaluator overrides; the file's vehicle must match ``vehicle`` if given."""
    raw = read_preset_file(path)
    if vehicle is not None and raw.get("vehicle") not in (None, vehicle):
        raise InputError(str(path), "vehicle", raw.get("vehicle"), f"a preset calibrated for vehicle {vehicle!r}")
    try:
        out = q.with_overrides(raw["evaluator"], "evaluator")
    except ParameterError as exc:
        raise InputError(str(path), exc.key, exc.value, exc.accepted) from None
    return out.replace(source=str(raw.get("source") or f"evaluator preset {path}"))


def split_preset(overrides: Mapping[str, Any] | None, base_dir: Path | None = None,
                 file: str | None = None) -> tuple[Path | None, dict[str, Any]]:
    """A scenario's ``evaluator:`` mapping → (preset file path or None, the remaining overrides)."""
    over = dict(overrides or {})
    p = over.pop("preset", None)
    if p is None:
        return None, over
    if not isinstance(p, str) or not p:
        raise InputError(file, "evaluator.preset", p, "the path of an evaluator preset YAML (relative to the scenario)")
    path = Path(p)
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    if not path.exists():
        raise InputError(file, "evaluator.preset", p, f"an existing evaluator preset file (looked for {path})")
    return path, over


def write_preset_file(path: str | Path, vehicle: str, source: str, evaluator: Mapping[str, Any],
                      fit: Mapping[str, Any]) -> None:
    """Write a preset file atomically (nothing half-written)."""
    import os
    import tempfile

    path = Path(path)
    text = (f"# Evaluator preset written by `ecocacc calibrate` (do not edit by hand: re-run the command).\n"
            + yaml.safe_dump({"vehicle": vehicle, "source": source, "evaluator": _plain(evaluator), "fit": _plain(fit)},
                             sort_keys=False, allow_unicode=True, width=110))
    fd, tmp = tempfile.mkstemp(dir=path.parent if str(path.parent) else ".", prefix=".preset-", suffix=".yaml")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _plain(x):
    if isinstance(x, Mapping):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if hasattr(x, "item"):
        return x.item()
    if isinstance(x, float):
        return float(f"{x:.6g}")
    return x
