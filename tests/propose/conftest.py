"""Proposer tests run over every test embodiment (see _propose_fixtures.py)."""

from __future__ import annotations

import pytest
from _propose_fixtures import SPECS, embodiment

from jepa_shield.embodiment.spec import Embodiment


@pytest.fixture(params=sorted(SPECS))
def emb(request: pytest.FixtureRequest) -> Embodiment:
    return embodiment(request.param)
