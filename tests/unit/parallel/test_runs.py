"""`take_runs`: a block's vertices taken in the order of their blocks, as an index array would."""

import numpy as np

from pdem.kernels.runs import take_runs
from pdem.parallel.moves import segments
from pdem.parallel.rows import Router


def test_take_runs_is_fancy_indexing_by_segments():
    rng = np.random.default_rng(3)
    counts = rng.integers(0, 7, size=50)
    ptr = np.concatenate([[0], np.cumsum(counts)])
    rows = rng.random((int(ptr[-1]), 2))
    sel = rng.permutation(50)[:30]
    assert np.array_equal(take_runs(rows, ptr, sel), rows[segments(ptr, sel)])
    assert np.array_equal(take_runs(rows[:, 0], ptr, sel), rows[segments(ptr, sel), 0])
    assert take_runs(np.zeros((0, 2)), np.zeros(1, np.int64), np.zeros(0, np.int64)).shape == (0, 2)


def test_one_rank_router_sorts_and_leaves_sorted_rows_alone():
    ids = np.array([4, 1, 3, 0, 2])
    r = Router(None, np.array([0, 5]), ids)
    assert np.array_equal(r.ids, np.arange(5))
    col = ids * 10.0
    assert np.array_equal(r(col), np.arange(5) * 10.0)
    counts = np.array([1, 2, 0, 1, 3])
    xy = np.repeat(ids, counts).astype(float)
    assert np.array_equal(r.runs(xy, counts), np.repeat(np.arange(5), counts[np.argsort(ids)]).astype(float))
    same = Router(None, np.array([0, 5]), np.arange(5))
    col = np.arange(5.0)
    assert same(col) is col  # rows in id order: no copy
    part = Router(None, np.array([0, 5]), np.array([9, 2, 7, 0]), take=np.array([1, 3]))
    assert np.array_equal(part.ids, [0, 2]) and np.array_equal(part(np.arange(4.0)), [3.0, 1.0])
    assert np.array_equal(part.taken(np.array([5.0, 6.0])), [6.0, 5.0])
