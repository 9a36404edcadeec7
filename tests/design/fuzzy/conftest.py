"""Fixtures of the fuzzy-engine tests: the default system and its variants."""

from __future__ import annotations

import numpy as np
import pytest

from fuzzimp.design.fuzzy import FuzzySystem, default_fis, parse_fis, with_smooth_operators
from tests.design.fuzzy.support import TIPPER_FIS


@pytest.fixture(scope="session")
def fis() -> FuzzySystem:
    """The seed's damping controller with MATLAB default operators."""
    return default_fis()


@pytest.fixture(scope="session")
def smooth_fis(fis: FuzzySystem) -> FuzzySystem:
    """The default system with the differentiable operator set."""
    return with_smooth_operators(fis)


@pytest.fixture(scope="session")
def tipper() -> FuzzySystem:
    """MATLAB's tipper example, parsed from text."""
    return parse_fis(TIPPER_FIS)


@pytest.fixture(scope="session")
def points() -> np.ndarray:
    """300 random (E, EC) pairs, slightly beyond the universe on every side."""
    return np.random.default_rng(20240613).uniform(-1.2, 1.2, size=(300, 2))
