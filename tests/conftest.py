from __future__ import annotations

import pytest

from .paths import CONFIGS


@pytest.fixture(autouse=True, scope="session")
def _no_compiled_code_cache():
    """Tests never depend on (or write) the user's compiled-code cache: CasADi functions run uncompiled.

    ``tests/test_rti.py`` exercises the cache itself in a temporary folder.
    """
    mp = pytest.MonkeyPatch()
    mp.setenv("ECOCACC_CACHE_DIR", "off")
    yield
    mp.undo()


@pytest.fixture(scope="module")
def c_cache(tmp_path_factory):
    """One compiled-code cache per test module (the stage functions and the C step's shim compile once)."""
    return tmp_path_factory.mktemp("ecocacc-cache")


@pytest.fixture
def direct(c_cache, monkeypatch):
    """The C RTI step (hpipm_shim.c with riccati_ipm.c) built and loaded in ``c_cache``; skipped without a C
    compiler or the HPIPM headers."""
    from ecocacc.mpc import hpipm_direct

    monkeypatch.setenv("ECOCACC_CACHE_DIR", str(c_cache))
    monkeypatch.setattr(hpipm_direct, "_LIB", None)
    if hpipm_direct.load() is None:
        pytest.skip("no C compiler or HPIPM headers: the C RTI step is not available here")
    return c_cache


@pytest.fixture
def thesis():
    from ecocacc.params import preset

    return preset("thesis")


@pytest.fixture(scope="session")
def bundled_runs():
    """``get(name)``: the full run (every controller, evaluated) of configs/NAME.yaml, computed once per session.

    The slow acceptance tests of the MPC, the evaluator and the offline optimum
    all look at the same whole-cycle runs; this keeps each to one simulation.
    """
    from ecocacc.runner import run_scenario
    from ecocacc.scenario import load_scenario

    cache = {}

    def get(name: str):
        name = name.removesuffix(".yaml")
        if name not in cache:
            cache[name] = run_scenario(load_scenario(CONFIGS / f"{name}.yaml"))
        return cache[name]

    return get


def _scenario_of(item) -> str | None:
    """The bundled scenario a parametrised test looks at (``udds``, ``hwfet.yaml`` ...), or None."""
    callspec = getattr(item, "callspec", None)
    if callspec is None:
        return None
    for value in callspec.params.values():
        if isinstance(value, str) and (CONFIGS / f"{value.removesuffix('.yaml')}.yaml").is_file():
            return value.removesuffix(".yaml")
    return None


def pytest_collection_modifyitems(config, items):
    """Slow tests of one bundled scenario share one xdist group.

    ``.ci/run`` runs the slow suite on two processes (``-n 2 --dist loadgroup``);
    every test of, say, udds then runs in the process that simulated udds once
    (the ``bundled_runs`` cache is per process), instead of both simulating it.
    Without xdist the mark does nothing.
    """
    for item in items:
        if item.get_closest_marker("slow") is not None:
            name = _scenario_of(item)
            if name is not None:
                item.add_marker(pytest.mark.xdist_group(name))
