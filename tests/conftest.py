from __future__ import annotations

import pytest


@pytest.fixture
def thesis():
    from ecocacc.params import preset

    return preset("thesis")
