import os

import numpy as np
import pytest
from hypothesis import settings

from ptp_drake.config import load_scenario

# Property tests draw the same examples on every run (CI stays reproducible); set
# HYPOTHESIS_PROFILE=explore to search new ones.
settings.register_profile("repeatable", derandomize=True, database=None)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))


@pytest.fixture
def ideal():
    return load_scenario("ideal")


@pytest.fixture
def misaligned():
    return load_scenario("misaligned")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
