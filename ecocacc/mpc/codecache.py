"""Compiled CasADi functions, built once and cached across runs and processes.

:func:`compiled` generates C code for a CasADi function, compiles it with the
system C compiler into a shared library in a user cache folder and loads it
with :func:`casadi.external`. The library's name is a hash of the function's
serialised expression graph (its structure and every constant in it), the
CasADi version and the compiler flags, so a changed model or option gets a
new library and an unchanged one is reused: the build cost is paid once per
machine, not once per run.

Cache folder: ``$ECOCACC_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/ecocacc``,
else ``~/.cache/ecocacc``. ``ECOCACC_CACHE_DIR=off`` (or ``0``/``none``)
disables compilation. Any failure (no compiler, read-only folder, a compile
error) gives the uncompiled function back, with a one-line warning: compiled
code is an optimisation, never a requirement.

The same folder keeps numerical data computed from a key and source files
(:func:`data_file`): the controller model's evaluator surface and the plant
envelope; ``off`` disables those too.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import casadi as ca

CFLAGS = ("-O2", "-fPIC", "-shared")
_DISABLED = {"off", "0", "none", "false", "no"}


def cache_dir() -> Path | None:
    """The cache folder, or None when compiled code is switched off."""
    env = os.environ.get("ECOCACC_CACHE_DIR")
    if env is not None:
        if env.strip().lower() in _DISABLED:
            return None
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "ecocacc"


def data_file(stem: str, key: str, files) -> Path | None:
    """Where the cache keeps numerical data computed from ``key`` and the contents of ``files`` (the sources and
    data files it is computed from), as ``{stem}_{hash}.npz``; None when the cache is off. The hash covers
    ``key``, the numpy, scipy and CasADi versions and every file's name and bytes, so any change computes it anew."""
    from importlib.metadata import version

    folder = cache_dir()
    if folder is None:
        return None
    h = hashlib.sha256(key.encode())
    for pkg in ("numpy", "scipy"):
        h.update(version(pkg).encode())
    h.update(ca.__version__.encode())
    for f in sorted(Path(f) for f in files):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return folder / f"{stem}_{h.hexdigest()[:20]}.npz"


def load_data(path: Path | None) -> dict | None:
    """The arrays of a :func:`data_file` (numpy's .npz), or None (no path, not there, unreadable)."""
    import numpy as np

    try:
        if path is None or not path.exists():
            return None
        with np.load(path) as z:
            return {k: z[k] for k in z.files}
    except Exception:  # noqa: BLE001 - a cache is an optimisation: the caller computes the data
        return None


def store_data(path: Path | None, arrays: dict) -> None:
    """Write ``arrays`` to a :func:`data_file` atomically; nothing when the cache is off or cannot be written."""
    import numpy as np

    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, **arrays)
            os.replace(tmp, path)   # atomic: a concurrent process sees the whole file or none
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    except Exception:  # noqa: BLE001 - read-only folder, full disk: the next run computes it again
        pass


def generated_from(fun: ca.Function, tag: str, build) -> ca.Function:
    """``fun``, marked so that :func:`compiled` generates its code from ``build()`` instead (GENERATED_NOTE).

    ``build()`` must return a function of the same name that computes every output of ``fun`` bit for bit
    (e.g. the same expressions with common subexpressions merged), and be determined by ``fun``'s graph and
    ``tag`` alone: the cache key is ``fun``'s graph and ``tag``, so ``build`` (which may be slow) runs only when
    the library is built, or when compiled code is off or fails (then :func:`compiled` gives ``build()`` back)."""
    memo: list = []

    def get() -> ca.Function:
        if not memo:
            memo.append(build())
        return memo[0]

    fun._ecocacc_codegen = (str(tag), get)
    return fun


def code_function(fun: ca.Function) -> ca.Function:
    """The function :func:`compiled` generates code from: ``build()`` of :func:`generated_from`, else ``fun``."""
    codegen = getattr(fun, "_ecocacc_codegen", None)
    return fun if codegen is None else codegen[1]()


# GENERATED_NOTE: the Eco-CACC RTI's stage functions are compiled with CasADi's common-subexpression elimination
# (rti.py STAGE_NOTE), which took 0.55 s per stage-function set at every build (two sets: exact and convexified
# Hessians; about 1.0 of build eco's 1.43 s on highway1) even when the library was in the cache, since the key was
# the hash of the CSE'd graph. The key is now the plain graph's (built in 0.04 s) with the tag "cse": the CSE'd
# function is built only to generate the code, and the library is the same code as before.


def structure_hash(fun: ca.Function) -> str:
    flags = " ".join(CFLAGS)
    memo = getattr(fun, "_ecocacc_structure_hash", None)   # a Function never changes: hashed once per object
    if memo is not None and memo[0] == flags:              # (compiled() and hpipm_direct both look it up)
        return memo[1]
    h = hashlib.sha256()
    h.update(ca.__version__.encode())
    h.update(flags.encode())
    codegen = getattr(fun, "_ecocacc_codegen", None)
    if codegen is not None:   # the code is generated from another function determined by this graph and the tag
        h.update(f"generated from: {codegen[0]}".encode())
    blob = fun.serialize()          # once: it is ~0.25 s for the optimum's long-trace functions
    h.update(blob.encode() if isinstance(blob, str) else bytes(blob))
    key = h.hexdigest()[:20]
    try:
        fun._ecocacc_structure_hash = (flags, key)
    except AttributeError:   # not a Python-level object that takes attributes: hashed again next time
        pass
    return key


def compiled(fun: ca.Function, label: str = "Eco-CACC functions") -> ca.Function:
    """``fun`` compiled to a cached shared library, or ``fun`` itself (:func:`code_function`) if that is not possible."""
    folder = cache_dir()
    if folder is None:
        return code_function(fun)
    try:
        lib = library_path(fun)
        if not lib.exists():
            _build(code_function(fun), lib, label)
        return ca.external(fun.name(), str(lib))
    except Exception as exc:  # noqa: BLE001 - any failure: run uncompiled
        warnings.warn(f"ecocacc: compiling {fun.name()} failed ({str(exc).strip().splitlines()[-1][:160]}); "
                      "running it uncompiled", RuntimeWarning, stacklevel=2)
        return code_function(fun)


def library_path(fun: ca.Function) -> Path | None:
    """The library :func:`compiled` builds (or finds) for ``fun``; its hash is remembered on the function
    (:func:`structure_hash`), so asking after ``compiled`` does not serialise it again (~10 ms per stage
    function). None when compiled code is switched off."""
    folder = cache_dir()
    if folder is None:
        return None
    return folder / f"{fun.name()}_{structure_hash(fun)}.so"


def _compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        raise RuntimeError("no C compiler (gcc/cc) found")
    return cc


def compile_library(src: Path, lib: Path, args: tuple[str, ...] = ()) -> None:
    """Compile the C file ``src`` (with ``args``: include folders, libraries) into the shared library ``lib``
    with :data:`CFLAGS`; RuntimeError without a compiler or on a compile error."""
    cc = _compiler()
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        out = Path(tmp) / lib.name
        res = subprocess.run([cc, *CFLAGS, str(src), *args, "-o", str(out), "-lm"], capture_output=True, text=True)
        if res.returncode != 0:
            raise RuntimeError(f"{cc} failed: {res.stderr.strip()[-300:]}")
        os.replace(out, lib)  # atomic: a concurrent process sees the whole library or none


def _build(fun: ca.Function, lib: Path, label: str) -> None:
    _compiler()   # before the progress message: without a compiler the caller warns and runs uncompiled
    t0 = time.perf_counter()
    print(f"ecocacc: compiling {label} once ({fun.name()}, cached in {lib.parent}) ...", file=sys.stderr, flush=True)
    lib.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=lib.parent) as tmp:
        src = Path(tmp) / f"{fun.name()}.c"
        cg = ca.CodeGenerator(src.name, {"with_header": False})
        cg.add(fun)
        cg.generate(tmp + os.sep)
        compile_library(src, lib)
    print(f"ecocacc: compiled {fun.name()} in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
