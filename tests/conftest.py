import numpy as np
import pytest

from symdfl.data.load import load_case


@pytest.fixture(scope="session")
def case():
    return load_case("wang1997")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
