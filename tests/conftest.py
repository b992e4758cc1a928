from __future__ import annotations

import pytest

from .paths import CONFIGS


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
