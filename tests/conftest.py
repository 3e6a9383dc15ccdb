"""Fixtures shared by the tests (helpers they import live in ``tests/helpers.py``)."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import SEED


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(SEED)
