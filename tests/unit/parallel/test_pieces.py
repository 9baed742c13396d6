"""`pieces`, `piece_router` and `range_total`: how a file writer splits each rank's range of
ids into pieces of at most `PIECE_ROWS` rows (whole chunks of a checkpoint's digests)."""

import numpy as np
import pytest

from pdem.parallel import rows
from pdem.parallel.rows import chunk_bounds, piece_router, pieces, range_total


def split(ids, bounds, chunk=1, take=None, limit=4, monkeypatch=None):
    monkeypatch.setattr(rows, "PIECE_ROWS", limit)
    return list(pieces(ids, bounds, chunk, take))


def owned(ids, sel, lo, hi):
    got = ids[sel]
    return np.sort(got[(got >= lo) & (got < hi)])


def test_pieces_cover_each_range_in_order(monkeypatch):
    bounds = np.array([0, 10, 10, 35], dtype=np.int64)
    ids = np.random.default_rng(3).permutation(35)
    parts = split(ids, bounds, monkeypatch=monkeypatch)
    assert len(parts) == 7  # ceil(25 / 4), the same on every rank
    assert sorted(np.concatenate([ids[sel] for sel, _, _ in parts])) == list(range(35))
    for r in (0, 1, 2):
        mine = [owned(ids, sel, bounds[r], bounds[r + 1]) for sel, _, _ in parts]
        assert list(np.concatenate(mine)) == list(range(bounds[r], bounds[r + 1]))  # piece j before j + 1
        for (sel, pb, ends), m in zip(parts, mine):
            assert list(m) == list(range(pb[r], ends[r]))  # each part is where pb and ends say
            assert len(m) <= 4


def test_pieces_are_whole_chunks_and_take_rows(monkeypatch):
    n, chunk = 50, 3
    bounds = chunk_bounds(n, chunk, 3)  # every range starts at a chunk
    ids = np.random.default_rng(5).permutation(n + 20)  # 20 rows that are not taken
    take = np.flatnonzero(ids < n)
    parts = split(ids, bounds, chunk, take, limit=7, monkeypatch=monkeypatch)  # 7 rows: two chunks
    for sel, pb, ends in parts:
        assert np.all((pb[:-1] - bounds[:-1]) % chunk == 0)
        assert np.all(ends - pb[:-1] <= 6)
        got = ids[take[sel]]
        for r in range(3):
            assert list(np.sort(got[(got >= bounds[r]) & (got < bounds[r + 1])])) == list(range(pb[r], ends[r]))
    assert sorted(np.concatenate([ids[take[sel]] for sel, _, _ in parts])) == list(range(n))


def test_one_piece_when_every_range_fits(monkeypatch):
    bounds = np.array([0, 3, 6], dtype=np.int64)
    ids = np.array([5, 0, 4, 1, 3, 2])
    (sel, pb, ends), = split(ids, bounds, limit=8, monkeypatch=monkeypatch)
    assert list(sel) == list(range(6)) and list(pb) == [0, 3, 6] and list(ends) == [3, 6]


def test_piece_router_checks_that_the_part_is_complete():
    r = piece_router(None, "test: block", np.array([0, 4]), np.array([4]), np.array([2, 0, 3, 1]))
    assert list(r.ids) == [0, 1, 2, 3]
    with pytest.raises(RuntimeError, match="test: block ids of rank 0 are not 0..3"):
        piece_router(None, "test: block", np.array([0, 4]), np.array([4]), np.array([2, 0, 3]))


def test_range_total_sums_the_weights_of_the_range(monkeypatch):
    monkeypatch.setattr(rows, "PIECE_ROWS", 3)  # summed a few rows at a time
    ids = np.array([4, 1, 3, 0, 2, 6, 5])
    weights = np.array([1, 2, 3, 4, 5, 6, 7])
    assert range_total(None, np.array([0, 7]), ids, weights) == 28
