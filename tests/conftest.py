"""Shared fixtures: the Table II robot and a seeded random generator."""

from __future__ import annotations

import numpy as np
import pytest

from qm_pin.params import TABLE_II
from qm_pin.robot import load_robot


@pytest.fixture(scope="session")
def robot():
    return load_robot(TABLE_II)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
