"""The crack-event buffer (`state.EventBuffer`): rows kept in order through amortised
growth, views of the rows held, and the one-rank cases of the sort and the stream to rank 0
that the writers use."""

import numpy as np

from pdem.fields import EVENT_ORDER, EVENT_RECORD
from pdem.parallel.rows import pieces_to_root
from pdem.parallel.sort import sort_rows
from pdem.state.arrays import EVENT_KEYS
from pdem.state.events import EventBuffer


def rows(n, seed=0):
    rng = np.random.default_rng(seed)
    out = np.zeros(n, dtype=EVENT_RECORD)
    out["step"] = rng.integers(1, 50, size=n)
    out["interface"] = rng.integers(0, 30, size=n)
    out["spring"] = rng.integers(-1, 4, size=n)
    out["kind"] = out["spring"] < 0
    out["time"] = 1e-7 * out["step"]
    out["x"], out["y"] = rng.random(n), rng.random(n)
    out["mode"] = rng.integers(0, 2, size=n)
    return out


def test_rows_keep_their_order_through_growth():
    buf = EventBuffer()
    assert len(buf) == 0 and buf.capacity == 0 and len(buf["step"]) == 0 and len(buf.rows()) == 0
    want = rows(5000)
    capacities = set()
    at = 0
    for size in (1, 0, 3, 250, 2, 1000, 744, 3000):
        buf.append(want[at:at + size])
        at += size
        capacities.add(buf.capacity)
        assert len(buf) == at and buf.capacity >= at
    assert at == len(want)
    assert np.array_equal(buf.rows(), want) and buf.rows().dtype == EVENT_RECORD
    for key in EVENT_KEYS:
        assert np.array_equal(buf[key], want[key])
    assert np.array_equal(buf.rows(4000), want[4000:]) and np.array_equal(buf.rows(10, 20), want[10:20])
    assert len(buf.rows(4990, buf.capacity)) == 10  # never the unfilled capacity
    # doubling: few reallocations, and never more than twice the rows (or the minimum)
    assert len(capacities) <= 6 and buf.capacity <= max(2 * len(buf), EventBuffer.MIN_CAPACITY)
    assert buf.nbytes == buf.capacity * EVENT_RECORD.itemsize == buf.capacity * 50


def test_add_returns_the_new_rows_to_fill():
    buf = EventBuffer(rows(3))
    view = buf.add(2)
    view["step"] = [7, 8]
    view["interface"] = 4
    assert len(buf) == 5 and buf["step"][-2:].tolist() == [7, 8] and buf["interface"][-1] == 4
    assert len(buf.add(0)) == 0 and len(buf) == 5


def test_one_rank_sort_is_the_stable_lexsort_and_streams_as_one_piece():
    r = rows(800, seed=3)
    mine, off, n = sort_rows(None, r, EVENT_ORDER)
    order = np.lexsort((r["spring"], r["kind"], r["interface"], r["step"]))
    assert off == 0 and n == 800 and np.array_equal(mine, r[order])
    assert [(at, len(p)) for at, p in pieces_to_root(None, mine)] == [(0, 800)]
    assert list(pieces_to_root(None, mine[:0])) == []
    empty, off, n = sort_rows(None, r[:0], EVENT_ORDER)
    assert len(empty) == 0 and off == 0 and n == 0
