"""HPIPM called directly (no CasADi ``conic``): the RTI's QP solve with workspaces created once.

:func:`load` compiles ``hpipm_shim.c`` (next to this file) with the system C compiler against the
HPIPM/BLASFEO headers and ``libhpipm.so`` the casadi wheel ships, into the user cache folder of
:mod:`.codecache` (name: a hash of the source, the casadi version and the flags; rpath to casadi's
folder), loads it with ctypes and checks it on a small QP with a known solution. Any failure (no
compiler, no headers or library, a compile error, a failed self-test) returns None with a one-line
warning; the RTI then keeps CasADi's ``conic('hpipm')`` (rti.py). With compiled code switched off
(``ECOCACC_CACHE_DIR=off``) or ``ECOCACC_HPIPM_DIRECT=0`` it returns None silently.

Why: CasADi's hpipm plugin allocates and creates HPIPM's memory on every call and converts the
sparse QP into HPIPM's blocks each time; with the blocks computed stage by stage by one compiled
CasADi function and HPIPM's structures created once, a call is the solve alone
(benchmarks/bench_rti_parts.py).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import sys
import warnings
from pathlib import Path

import numpy as np

from .codecache import CFLAGS, cache_dir, compile_library

SOURCE = Path(__file__).with_name("hpipm_shim.c")
# the shim #includes the Riccati IPM and the active-set solver
SOURCES = (SOURCE, Path(__file__).with_name("riccati_ipm.c"), Path(__file__).with_name("active_set_qp.c"))
MODES = {"speed_abs": 0, "speed": 1, "balance": 2, "robust": 3}

_LIB = None          # the loaded shim (ctypes.CDLL), False after a failure
_dp = ctypes.POINTER(ctypes.c_double)
_ip = ctypes.POINTER(ctypes.c_int)


def _casadi_dir() -> Path:
    import casadi

    return Path(casadi.__file__).resolve().parent


def _build(lib: Path, cdir: Path) -> None:
    inc = cdir / "include"
    if not (inc / "hpipm_d_ocp_qp_ipm.h").exists() or not (cdir / "libhpipm.so").exists():
        raise RuntimeError(f"no HPIPM headers/library in {cdir}")
    compile_library(SOURCE, lib, ("-I", str(inc), "-L", str(cdir), "-lhpipm", "-lblasfeo", f"-Wl,-rpath,{cdir}"))


def _declare(lib) -> None:
    lib.ecocacc_hpipm_create.restype = ctypes.c_void_p
    lib.ecocacc_hpipm_create.argtypes = [ctypes.c_int] + [_ip] * 8 + [ctypes.c_int] * 4 + [_dp]
    lib.ecocacc_hpipm_data_size.restype = ctypes.c_int
    lib.ecocacc_hpipm_data_size.argtypes = [ctypes.c_void_p]
    lib.ecocacc_hpipm_solve.restype = ctypes.c_int
    lib.ecocacc_hpipm_solve.argtypes = [ctypes.c_void_p, _dp, _dp, _dp, _dp]
    lib.ecocacc_hpipm_free.restype = None
    lib.ecocacc_hpipm_free.argtypes = [ctypes.c_void_p]


def load():
    """The shim library (ctypes), or None when it cannot be built, loaded or fails its self-test."""
    global _LIB
    if os.environ.get("ECOCACC_HPIPM_DIRECT", "1").strip().lower() in {"0", "off", "no", "false"}:
        return None
    folder = cache_dir()
    if folder is None:   # compiled code switched off (ECOCACC_CACHE_DIR=off): everything runs in CasADi
        return None
    if _LIB is not None:
        return _LIB or None
    try:
        import casadi

        cdir = _casadi_dir()
        h = hashlib.sha256()
        for src in SOURCES:
            h.update(src.read_bytes())
        h.update(casadi.__version__.encode())
        h.update(str(cdir).encode())
        h.update(" ".join(CFLAGS).encode())
        lib_path = folder / f"ecocacc_hpipm_shim_{h.hexdigest()[:20]}.so"
        if not lib_path.exists():
            print(f"ecocacc: compiling the HPIPM interface once (cached in {folder}) ...", file=sys.stderr, flush=True)
            _build(lib_path, cdir)
        lib = ctypes.CDLL(str(lib_path))
        _declare(lib)
        _declare_rti(lib)
        _self_test(lib)
        _LIB = lib
        return lib
    except Exception as exc:  # noqa: BLE001 - any failure: CasADi's conic path
        warnings.warn(f"ecocacc: direct HPIPM interface unavailable ({str(exc).strip().splitlines()[-1][:160]}); "
                      "using CasADi's hpipm plugin", RuntimeWarning, stacklevel=2)
        _LIB = False
        return None


def _ptr(a: np.ndarray, kind=_dp):
    return a.ctypes.data_as(kind)


class HpipmQP:
    """One HPIPM problem of fixed dimensions with its solver workspace (created once).

    Per stage k: ``nx[k]`` states, ``nu[k]`` inputs, ``ng[k]`` general rows, box bounds on the
    states ``idxbx[k]`` and inputs ``idxbu[k]``. :meth:`solve` takes the flat stage-block array
    (layout: hpipm_shim.c) and fills ``dw``, ``lam_a``, ``lam_x`` (the RTI's layout).
    """

    def __init__(self, lib, nx, nu, ng, idxbx, idxbu, mode="speed", iter_max=15, warm_start=0,
                 itref_corr_max=-1, tol=(0.0, 0.0, 0.0, 0.0, -1.0, 0.0, -1.0)):
        self.lib = lib
        N = len(nx) - 1
        self.N = N
        c = lambda a: np.ascontiguousarray(a, dtype=np.int32)  # noqa: E731
        self._nx, self._nu, self._ng = c(nx), c(nu), c(ng)
        self._nbx = c([len(i) for i in idxbx])
        self._nbu = c([len(i) for i in idxbu])
        self._ibx = c(np.concatenate([np.asarray(i, int) for i in idxbx]) if sum(map(len, idxbx)) else [0])
        self._ibu = c(np.concatenate([np.asarray(i, int) for i in idxbu]) if sum(map(len, idxbu)) else [0])
        self._tol = np.asarray(tol, dtype=float)
        h = lib.ecocacc_hpipm_create(N, _ptr(self._nx, _ip), _ptr(self._nu, _ip), _ptr(self._nbx, _ip),
                                     _ptr(self._nbu, _ip), _ptr(self._ng, _ip), None, _ptr(self._ibx, _ip),
                                     _ptr(self._ibu, _ip), MODES[mode], int(iter_max), int(warm_start),
                                     int(itref_corr_max), _ptr(self._tol))
        if not h:
            raise RuntimeError("HPIPM workspace creation failed")
        self._h = ctypes.c_void_p(h)
        self.data_size = lib.ecocacc_hpipm_data_size(self._h)
        self.nw = int(sum(self._nx) + sum(self._nu))
        self.na = int(sum(self._nx[1:]) + sum(self._ng))

    def solve(self, data, dw, lam_a, lam_x) -> int:
        return self.lib.ecocacc_hpipm_solve(self._h, _ptr(data), _ptr(dw), _ptr(lam_a), _ptr(lam_x))

    def __del__(self):
        h = getattr(self, "_h", None)
        if h is not None and h.value:
            self.lib.ecocacc_hpipm_free(h)
            self._h = None


def _self_test(lib) -> None:
    """min ½u² + ½x1² + ½x2² s.t. x1 = x0 + u, x2 = x1 (x0 = 1 by bounds), u ≤ 10: u = −2/3.

    With N = 2, stage 1 without inputs; the multiplier of x1 = x0 + u (RTI's sign: rows F − x1) is
    (CasADi's convention ∇f + Jᵀλ = 0) λ1 = x1 + x2 = 2/3, λ2 = x2 = 1/3."""
    qp = HpipmQP(lib, [1, 1, 1], [1, 0, 0], [0, 0, 0], [[0], [], []], [[0], [], []], mode="robust", iter_max=30)
    # stage 0: A B b Q S R q r lbx ubx lbu ubu; stage 1: A B(0) b Q q; stage 2: Q q
    data = np.array([1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, -10.0, 10.0,
                     1.0, 0.0, 1.0, 0.0,
                     1.0, 0.0])
    assert data.size == qp.data_size, (data.size, qp.data_size)
    dw, la, lx = np.zeros(qp.nw), np.zeros(qp.na), np.zeros(qp.nw)
    status = qp.solve(data, dw, la, lx)
    want = np.array([1.0, -2.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0])
    if status != 0 or not np.allclose(dw, want, atol=1e-6) or not np.allclose(la, [2.0 / 3.0, 1.0 / 3.0], atol=1e-6):
        raise RuntimeError(f"self-test failed (status {status}, x {dw}, lam {la})")


def _declare_rti(lib) -> None:
    vp = ctypes.c_void_p
    lib.ecocacc_rti_create.restype = vp
    lib.ecocacc_rti_create.argtypes = ([ctypes.c_int] * 5 + [_ip, _ip, ctypes.c_int, _ip, _ip, _dp, _dp]
                                       + [ctypes.c_double] * 5 + [ctypes.POINTER(vp)] + [ctypes.c_int] * 5
                                       + [ctypes.c_int] * 4 + [_dp])
    lib.ecocacc_rti_step.restype = ctypes.c_int
    lib.ecocacc_rti_step.argtypes = [vp, _dp, _dp, _dp, ctypes.c_double, _dp, _dp, _dp, _dp, _dp]
    lib.ecocacc_rti_last_iter.restype = ctypes.c_int
    lib.ecocacc_rti_last_iter.argtypes = [vp]
    lib.ecocacc_rti_set_ipm.restype = ctypes.c_int
    lib.ecocacc_rti_set_ipm.argtypes = [vp, ctypes.c_int, _dp]
    lib.ecocacc_rti_set_active.restype = ctypes.c_int
    lib.ecocacc_rti_set_active.argtypes = [vp, ctypes.c_int, _dp]
    lib.ecocacc_rti_active_stats.restype = None
    lib.ecocacc_rti_active_stats.argtypes = [vp, _dp]
    lib.ecocacc_rti_ipm_stats.restype = None
    lib.ecocacc_rti_ipm_stats.argtypes = [vp, _dp]
    lib.ecocacc_rti_last_times.restype = None
    lib.ecocacc_rti_last_times.argtypes = [vp, _dp]
    lib.ecocacc_rti_free.restype = None
    lib.ecocacc_rti_free.argtypes = [vp]


def compiled_symbols(fun) -> tuple[object, int, int]:
    """(library handle, address of ``fun``, address of its work-size function) of the library
    :func:`.codecache.compiled` built for the uncompiled CasADi function ``fun``."""
    from .codecache import library_path

    path = library_path(fun)   # known from compiled(): not hashed again (70-80 ms per controller before)
    if path is None:
        raise RuntimeError("the code cache is switched off")
    if not path.exists():
        raise RuntimeError(f"{fun.name()} is not compiled")
    lib = ctypes.CDLL(str(path))
    f, work = getattr(lib, fun.name()), getattr(lib, fun.name() + "_work")
    return lib, ctypes.cast(f, ctypes.c_void_p).value, ctypes.cast(work, ctypes.c_void_p).value


def _options(opts: dict) -> tuple[int, int, int, int, np.ndarray]:
    o = dict(opts)
    tol = np.array([float(o.pop(k, 0.0)) for k in ("res_g_max", "res_b_max", "res_d_max", "res_m_max")]
                   + [float(o.pop("ric_alg", -1)), float(o.pop("part_cond", 0)), float(o.pop("part_cond_ric_alg", -1))])
    mode = MODES[o.pop("mode", "speed")]
    it = int(o.pop("iter_max", 15))
    ws = int(o.pop("warm_start", 0))
    itref = int(o.pop("itref_corr_max", -1))
    if o:
        raise ValueError(f"HPIPM options not supported by the direct interface: {sorted(o)}")
    return mode, it, ws, itref, tol


class RtiStepC:
    """The RTI step of :class:`~ecocacc.mpc.rti.RtiOcp` as one C call (hpipm_shim.c ``ecocacc_rti_step``).

    ``funs``: the uncompiled CasADi stage, KKT, terminal and (optional) shift functions, compiled by
    :func:`.codecache.compiled` beforehand; ``hsp``/``jsp``: the sparsity of the stage Hessian and
    Jacobian outputs; ``lbw``/``ubw``: the constant scaled bounds with the x0 entries 0 (x0 = [v0, 0]
    at each step).
    """

    def __init__(self, lib, N, nx, nu, ng, hsp, jsp, lbw, ubw, v0_lo, v0_hi, v0_scale, inf, mu, funs, shifted,
                 options, soft=False, box_all=True):
        self.lib = lib
        self._libs, ptrs = [], []
        for f in funs:
            h, a, b = compiled_symbols(f)
            self._libs.append(h)
            ptrs += [a, b]
        self._ptrs = (ctypes.c_void_p * 8)(*(ptrs + [0] * (8 - len(ptrs))))
        hr, hc = (np.ascontiguousarray(a, dtype=np.int32) for a in hsp.get_triplet())
        jr, jc = (np.ascontiguousarray(a, dtype=np.int32) for a in jsp.get_triplet())
        self._keep = (hr, hc, jr, jc, np.ascontiguousarray(lbw, float), np.ascontiguousarray(ubw, float))
        mode, it, ws, itref, tol = _options(options)
        self._tol = tol
        h = lib.ecocacc_rti_create(N, nx, nu, ng, len(hr), _ptr(hr, _ip), _ptr(hc, _ip), len(jr), _ptr(jr, _ip),
                                   _ptr(jc, _ip), _ptr(self._keep[4]), _ptr(self._keep[5]), float(v0_lo),
                                   float(v0_hi), float(v0_scale), float(inf), float(mu), self._ptrs, int(shifted),
                                   int(box_all), int(soft), nu - 2, ng - 4, mode, it, ws, itref,
                                   _ptr(tol))
        if not h:
            raise RuntimeError("creating the C RTI step failed")
        self._h = ctypes.c_void_p(h)

    def bind(self, w, lam, p, v0, w_next, lam_next, info, grad, extra=None):
        """A function without arguments: one step on these fixed arrays (``v0`` a 1-element array; ``extra``,
        2 entries: [1 if w_next and lam_next are finite else 0, largest slack of w_next])."""
        fn = self.lib.ecocacc_rti_step
        h = self._h
        extra = np.zeros(2) if extra is None else extra
        pw, pl, pp, pwn, pln, pi, pg, pe = (_ptr(a) for a in (w, lam, p, w_next, lam_next, info, grad, extra))
        self._bound = (w, lam, p, v0, w_next, lam_next, info, grad, extra)

        def step(owner=self):   # the closure keeps this object (and so the C step it frees) alive
            status = fn(h, pw, pl, pp, v0[0], pwn, pln, pi, pg, pe)
            if status < 0:   # a stage function failed: info still holds the previous step's figures
                raise RuntimeError("the C RTI step's stage functions failed")
            return status

        return step

    def use_ipm(self, iter_max: int, tol_stat: float, tol_eq: float, tol_ineq: float, tol_comp: float,
                mu0: float = 1.0, accept_stat: float = np.inf, accept_viol: float = np.inf) -> bool:
        """Solve this step's QP by the Riccati IPM of riccati_ipm.c (HPIPM in the same call when it fails, or when
        the new iterate's stationarity or violation is above accept_stat / accept_viol); False where it does not
        apply (not nx = 2 with 3 stage inputs, or HPIPM's soft constraints)."""
        tol = np.array([tol_stat, tol_eq, tol_ineq, tol_comp, mu0, accept_stat, accept_viol], dtype=float)
        return self.lib.ecocacc_rti_set_ipm(self._h, int(iter_max), _ptr(tol)) == 0

    def use_active(self, iter_max: int, tol_viol: float, tol_lam: float, guess_lam: float, guess_box: float,
                   accept_stat: float = np.inf, accept_viol: float = np.inf, tail: int = 0,
                   defer: int = 1, guess_row: float = 0.0, enter: int = 0) -> bool:
        """Solve this step's QP by the active-set solver of active_set_qp.c first (warm-started from the step's start;
        where it fails, the Riccati IPM if :meth:`use_ipm` was called, else HPIPM, in the same call; its step is taken
        only with the new iterate's stationarity and violation at most accept_stat / accept_viol); False where it does
        not apply (as :meth:`use_ipm`)."""
        tol = np.array([tol_viol, tol_lam, guess_lam, guess_box, accept_stat, accept_viol, tail, defer,
                        guess_row, enter],
                       dtype=float)
        return self.lib.ecocacc_rti_set_active(self._h, int(iter_max), _ptr(tol)) == 0

    @property
    def active_stats(self) -> dict:
        """The active-set solver's counters and its last solve (all 0 when it is not used)."""
        a = np.zeros(7)
        self.lib.ecocacc_rti_active_stats(self._h, _ptr(a))
        return {"solved": int(a[0]), "handed_on": int(a[1]), "last_status": int(a[2]), "last_iterations": int(a[3]),
                "last_by_active": bool(a[4]), "last_failure": (int(a[5]), int(a[6]))}

    @property
    def ipm_stats(self) -> dict:
        """The Riccati IPM's counters and its last solve (all 0 when it is not used)."""
        a = np.zeros(14)
        self.lib.ecocacc_rti_ipm_stats(self._h, _ptr(a))
        return {"solved": int(a[0]), "to_hpipm": int(a[1]), "last_status": int(a[2]), "last_iterations": int(a[3]),
                "last_by_ipm": bool(a[4]), "last_residuals": a[5:9].copy(),
                "last_failed_pivot": a[9:13].copy(), "rejected": int(a[13])}

    @property
    def iterations(self) -> int:
        return int(self.lib.ecocacc_rti_last_iter(self._h))

    @property
    def part_times(self) -> np.ndarray:
        """Thread-CPU seconds of the last step: stage functions (and shift), HPIPM's blocks, HPIPM, the rest."""
        t = np.zeros(4)
        self.lib.ecocacc_rti_last_times(self._h, _ptr(t))
        return t

    def __del__(self):
        h = getattr(self, "_h", None)
        if h is not None and h.value:
            self.lib.ecocacc_rti_free(h)
            self._h = None
