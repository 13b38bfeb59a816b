import numpy as np
import pytest

from dd_sph import config


def make_config(**sections):
    """A validated Config from keyword tables, e.g. make_config(system={...}, run={...})."""
    return config.from_dict(sections)


def random_positions(n, edges, seed):
    return np.random.default_rng(seed).random((n, 3)) * np.asarray(edges)


@pytest.fixture
def cfg_factory():
    return make_config


NO_FILES = ["output.dir=\"\"", "output.every=0", "checkpoint.every=0"]
