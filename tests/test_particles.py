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


def with_extra_fields(n):
    """``make(n)`` with a field of each kind a model adds (a vector, a scalar, an int)."""
    rng = np.random.default_rng(2)
    extra = {"vt": (np.float64, (3,)), "radius": (np.float64, ()), "fixed": (np.int32, ())}
    return Particles.from_arrays(np.arange(n) * 7 + 3, rng.integers(0, 4, n).astype(np.int32),
                                 rng.random((n, 3)), rng.random((n, 3)), rng.random(n),
                                 extra_fields=extra, vt=rng.random((n, 3)), radius=rng.random(n),
                                 fixed=rng.integers(0, 2, n).astype(np.int32))


def test_reordering_and_compaction_move_every_field_whole_or_by_columns(monkeypatch):
    """``permute_locals`` and ``keep_locals`` gather a small system's fields whole and a
    large one's a column at a time: both give every field's rows in the new order."""
    import dd_sph.particles as particles
    n = 500
    order = np.random.default_rng(3).permutation(n)
    keep = np.random.default_rng(4).random(n) < 0.6
    for limit in (particles.WHOLE_FIELD_BYTES, 0):  # whole fields, then columns
        monkeypatch.setattr(particles, "WHOLE_FIELD_BYTES", limit)
        p = with_extra_fields(n)
        before = {name: getattr(p, name)[:n].copy() for name in p.fields}
        p.permute_locals(order)
        for name, a in before.items():
            assert np.array_equal(getattr(p, name)[:n], a[order]), name
        p.keep_locals(keep)
        assert p.n_local == np.count_nonzero(keep)
        for name, a in before.items():
            assert np.array_equal(getattr(p, name)[:p.n_local], a[order][keep]), name


def test_packed_rows_carry_every_named_field_to_their_place():
    """``pack`` puts the named fields of some rows in one structured array (one message);
    ``put_rows`` and ``append_locals`` write them back field by field."""
    p = with_extra_fields(50)
    rows = np.array([4, 0, 31, 31, 49])
    packed = p.pack(rows, p.ghosted)
    assert packed.dtype.names == p.ghosted == tuple(k for k in p.fields
                                                    if k not in ("f", "image"))
    p.reserve(p.n_local + 2 * len(rows))
    p.put_rows(p.n_local, packed)
    for name in p.ghosted:
        assert np.array_equal(getattr(p, name)[50:55], getattr(p, name)[rows]), name
    every = p.pack(rows[:2])
    assert every.dtype.names == tuple(p.fields) and len(p.pack(rows[:0])) == 0
    p.append_locals(every)
    assert p.n_local == 52
    for name in p.fields:
        assert np.array_equal(getattr(p, name)[50:52], getattr(p, name)[rows[:2]]), name
