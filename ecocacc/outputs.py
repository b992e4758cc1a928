"""Where results may be written: run-folder markers, output checks, safe names.

A run folder this tool wrote carries a marker file ``.ecocacc-run`` (JSON:
``{"kind": "simulate" | "offline", "format": 1}``). Only such a folder may
ever be replaced, and only with an explicit ``overwrite``; an existing
folder that holds anything else is refused with one line, so a user's files
are never deleted or overwritten.

:func:`check_output_dir` runs before any simulation: it refuses a folder
that is the current folder or one of its parents, a path through a file, a
place that cannot be written (tested by creating and removing a scratch
folder there), and an existing folder that is not a replaceable run folder.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
from pathlib import Path

from .errors import InputError, Problem

MARKER = ".ecocacc-run"
MARKER_FORMAT = 1
RUN_KINDS = ("simulate", "offline")


def safe_component(name: str, fallback: str = "run") -> str:
    """``name`` as one harmless path component: letters, digits, ``._-``; no leading dot; ≤ 100 chars.

    ``"../escaped"`` → ``"escaped"``, ``"/home/me"`` → ``"home_me"``.
    """
    s = re.sub(r"[^A-Za-z0-9._-]+", "_", str(name))
    s = s.strip("._")
    s = s[:100]
    return s or fallback


def run_kind(path: Path) -> str | None:
    """The kind of run folder ``path`` is (``simulate``/``offline``), or None if it is not one we wrote."""
    f = Path(path) / MARKER
    try:
        data = json.loads(f.read_text()[:1000])
    except (OSError, ValueError):
        return None
    kind = data.get("kind") if isinstance(data, dict) else None
    return kind if kind in RUN_KINDS else None


_OWN_SUFFIXES = (".parquet", ".json", ".yaml", ".txt", ".png")


def foreign_entries(folder: Path) -> list[str]:
    """Entries of a run folder that this tool does not write (a user's notes dropped into it).

    A run folder holds files ending in .parquet/.json/.yaml/.txt, the marker
    and a ``plots/`` folder of PNGs; anything else is foreign.
    """
    out = []
    for p in sorted(Path(folder).iterdir()):
        if p.name == MARKER:
            continue
        if p.is_symlink():
            out.append(p.name)
        elif p.is_dir():
            if p.name != "plots" or any(q.is_dir() or q.is_symlink() or q.suffix != ".png" for q in p.iterdir()):
                out.append(p.name + "/")
        elif p.suffix.lower() not in _OWN_SUFFIXES:
            out.append(p.name)
    return out


def write_marker(folder: Path, kind: str) -> None:
    (Path(folder) / MARKER).write_text(json.dumps({"kind": kind, "format": MARKER_FORMAT}) + "\n")


def _is_empty_dir(path: Path) -> bool:
    try:
        return path.is_dir() and not any(path.iterdir())
    except OSError:
        return False


def _nearest_existing(path: Path) -> Path:
    p = path
    while not p.exists() and not p.is_symlink():
        if p.parent == p:
            break
        p = p.parent
    return p


def check_output_dir(out: str | Path, kind: str, overwrite: bool = False, option: str = "-o") -> Path:
    """Validate the run folder ``out`` before any work; InputError with one line if it cannot be used.

    Accepted: a folder that does not exist yet (its parents are created when the
    run is written), an empty folder, or (with ``overwrite``) a run folder of
    the same ``kind`` written by this tool.
    """
    out = Path(out)
    name = str(out)
    absolute = Path(os.path.abspath(out))
    cwd = Path(os.getcwd())
    if absolute == cwd or absolute in cwd.parents:
        raise InputError(name, option, Problem("is the current folder or one of its parents"),
                         "a new or empty folder for the run, e.g. runs/NAME")
    if absolute.parent == absolute:
        raise InputError(name, option, Problem("is the file-system root"), "a new or empty folder for the run")
    if out.is_symlink():
        raise InputError(name, option, Problem("is a symbolic link"),
                         "a new or empty folder for the run (a link is never replaced: give the folder it points to)")
    if out.exists():
        if not out.is_dir():
            raise InputError(name, option, Problem("exists and is not a folder"),
                             "a new or empty folder for the run (this tool never replaces a file)")
        if not _is_empty_dir(out):
            have = run_kind(out)
            if have is None:
                raise InputError(name, option, Problem("exists and holds files that are not an ecocacc run"),
                                 "a new or empty folder (this tool never deletes files it did not write)")
            if have != kind:
                raise InputError(name, option, Problem(f"holds an `ecocacc {have}` run"),
                                 f"a new or empty folder, or an `ecocacc {kind}` run folder with --overwrite")
            if not overwrite:
                raise InputError(name, option, Problem(f"already holds an `ecocacc {kind}` run"),
                                 "another folder, or --overwrite to replace that run")
            foreign = foreign_entries(out)
            if foreign:
                raise InputError(name, option, Problem(f"holds files this tool did not write ({', '.join(foreign[:3])}"
                                                       f"{', ...' if len(foreign) > 3 else ''})"),
                                 "move them out first; --overwrite replaces only what a run wrote")
    _check_writable_parent(absolute.parent, name, option)
    return out


def check_output_file(out: str | Path, option: str = "-o") -> Path:
    """Validate an output *file* the user named before any work: not a folder, parents are folders, writable.

    An existing file is replaced (the user named it); its parent folders are
    created when it is written.
    """
    out = Path(out)
    name = str(out)
    if out.is_dir():
        raise InputError(name, option, Problem("is a folder"), "a file name, e.g. table.parquet")
    _check_writable_parent(Path(os.path.abspath(out)).parent, name, option)
    return out


def _check_writable_parent(parent: Path, name: str, option: str) -> None:
    """The nearest existing ancestor of ``parent`` is a folder we can create entries in (probed)."""
    base = _nearest_existing(parent)
    if not base.is_dir():
        raise InputError(name, option, Problem(f"{base} is a file, not a folder"), "a path whose parents are folders")
    try:
        probe = tempfile.mkdtemp(prefix=".ecocacc-probe-", dir=base)
        os.rmdir(probe)
    except OSError as exc:
        raise InputError(name, option, Problem(f"cannot write in {base} ({exc.strerror or type(exc).__name__})"),
                         "a folder you can write to") from None


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def normal_permissions(folder: Path) -> None:
    """Give a mkdtemp folder (0700) the mode a plain mkdir would have had (0777 minus the umask)."""
    os.chmod(folder, 0o777 & ~_umask())


def replace_dir(tmp: Path, dest: Path, kind: str, overwrite: bool) -> None:
    """Move the finished folder ``tmp`` to ``dest``, replacing only an empty folder or (with overwrite) a run.

    Checked again here (the folder may have changed during the run); the old run
    is moved aside first and removed only after the new one is in place.
    """
    old = None
    if dest.exists() or dest.is_symlink():
        if dest.is_symlink() or not dest.is_dir():
            raise InputError(str(dest), "-o", Problem("exists and is not a folder"), "a new or empty folder for the run")
        if _is_empty_dir(dest):
            dest.rmdir()
        elif run_kind(dest) == kind and overwrite and not foreign_entries(dest):
            old = dest.parent / f".{dest.name}.old-{tmp.name[-8:]}"
            dest.rename(old)
        else:
            raise InputError(str(dest), "-o", Problem("was filled by something else while the run was computed"),
                             "a new or empty folder (nothing was replaced)")
    tmp.rename(dest)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
