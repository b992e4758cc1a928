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
