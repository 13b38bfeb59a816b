"""The particle store: its room for the first build's ghosts, and growth that keeps rows."""
import numpy as np

from dd_sph.particles import Particles


def make(n):
    rng = np.random.default_rng(1)
    return Particles.from_arrays(np.arange(n), np.zeros(n, np.int32), rng.random((n, 3)),
                                 rng.random((n, 3)), np.ones(n))


def test_first_ghosts_fit_without_a_copy():
    """The locals come with the room of one growth, so the ghosts of a first build (a
    sixth of the locals on one periodic rank of in.lj) are written into the same arrays."""
    p = make(10_000)
    arrays = {name: getattr(p, name) for name in p.fields}
    p.reserve(p.n_local + p.n_local // 5)
    assert all(getattr(p, name) is a for name, a in arrays.items())


def test_growth_keeps_every_row():
    p = make(1000)
    p.n_ghost = 7
    before = {name: getattr(p, name)[:p.n_total].copy() for name in p.fields}
    cap = p.capacity
    p.reserve(3 * cap)
    assert p.capacity >= 3 * cap
    for name, a in before.items():
        assert np.array_equal(getattr(p, name)[:p.n_total], a)
        assert len(getattr(p, name)) == p.capacity
