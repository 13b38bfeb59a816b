"""The particle store: its room for the first build's ghosts, and growth that keeps rows."""
import numpy as np
import pytest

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


def test_reordering_moves_every_field_whole_or_by_columns(monkeypatch):
    """``permute_locals`` gathers a small system's fields whole and a large one's a
    column at a time: both give every field's rows in the new order."""
    import dd_sph.particles as particles
    n = 500
    order = np.random.default_rng(3).permutation(n)
    for limit in (particles.WHOLE_FIELD_BYTES, 0):  # whole fields, then columns
        monkeypatch.setattr(particles, "WHOLE_FIELD_BYTES", limit)
        p = with_extra_fields(n)
        before = {name: getattr(p, name)[:n].copy() for name in p.fields}
        p.permute_locals(order)
        for name, a in before.items():
            assert np.array_equal(getattr(p, name)[:n], a[order]), name


@pytest.mark.parametrize("where", ["spread", "last", "first", "all", "none"])
def test_removed_locals_leave_every_other_row_whole_and_move_only_the_last(where):
    """``remove_locals`` (the migration's leavers) keeps every other particle with all
    its fields, and fills the leavers' places from the end: the rows below the first
    leaver and the kept rows below the new count stay where they were."""
    n = 300
    rows = {"spread": np.flatnonzero(np.random.default_rng(5).random(n) < 0.2),
            "last": np.arange(n - 40, n), "first": np.arange(25), "all": np.arange(n),
            "none": np.arange(0)}[where]
    p = with_extra_fields(n)
    p.n_ghost = 9
    before = {name: getattr(p, name)[:n].copy() for name in p.fields}
    p.remove_locals(rows)
    left = n - len(rows)
    assert p.n_local == left and p.n_ghost == 0
    kept = np.setdiff1d(np.arange(n), rows)
    # each kept particle, found by id, carries all of its fields
    at = {int(i): k for k, i in enumerate(p.id[:left])}
    assert sorted(at) == sorted(before["id"][kept].tolist())
    new = np.array([at[int(i)] for i in before["id"][kept]], dtype=np.int64)
    for name, a in before.items():
        assert np.array_equal(getattr(p, name)[new], a[kept]), name
    still = kept[kept < left]  # those that had a place below the new count keep it
    assert np.array_equal(new[:len(still)], still)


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
