import warnings

import numpy as np
import pytest

from robofish.assembly import load_layout
from robofish.simulator import Simulator

warnings.filterwarnings("ignore", category=Warning, module="numba")


@pytest.fixture(scope="session")
def layout():
    """The paper's prototype, compiled once per test process."""
    return load_layout("robofish")


@pytest.fixture
def sim_factory(layout):
    def make(batch=1, **kw):
        return Simulator(layout, batch=batch, **kw)
    return make


def steady_mean(x, t, t_from):
    return float(np.mean(x[t >= t_from]))
