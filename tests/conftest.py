import numpy as np
import pytest

from ptp_drake.scenarios import load_scenario


@pytest.fixture
def ideal():
    return load_scenario("ideal")


@pytest.fixture
def misaligned():
    return load_scenario("misaligned")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
