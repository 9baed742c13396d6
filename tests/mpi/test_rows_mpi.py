"""The buffer-based row collectives under MPI (``mpirun -n P python -m pytest tests/mpi``):
rows routed by ``Alltoallv`` arrive sorted by id whatever rank held them, the owner query
answers for every id, pieces to rank 0 stay under their bound, and the strip cuts found
from blocks spread over the ranks are bitwise those of the one-rank planner, ties included."""

import numpy as np
import pytest

mpi4py = pytest.importorskip("mpi4py")
from mpi4py import MPI  # noqa: E402

from pdem.parallel.cuts import distributed_cuts  # noqa: E402
from pdem.parallel.rows import Router, chunk_bounds, count_ids, gather_rows, owners_of, pack, route_rows  # noqa: E402
from pdem.parallel.comm import recv_rows, send_rows  # noqa: E402
from pdem.parallel.strips import balanced_cuts  # noqa: E402

COMM = MPI.COMM_WORLD


def spread(n, seed=5):
    """The rows 0..n-1 of a random split over the ranks (the same split on every rank)."""
    part = np.random.default_rng(seed).integers(0, COMM.size, size=n)
    return np.nonzero(part == COMM.rank)[0]


def test_route_rows_sorts_by_id_on_the_rank_of_the_range():
    n = 1000
    mine = spread(n)[::-1]
    bounds = chunk_bounds(n, 64, COMM.size)
    ids, xy, flag = route_rows(COMM, bounds, mine, np.column_stack([mine, -mine]).astype(float),
                               (mine % 3).astype(np.int8))
    lo, hi = bounds[COMM.rank], bounds[COMM.rank + 1]
    assert np.array_equal(ids, np.arange(lo, hi))
    assert np.array_equal(xy[:, 1], -ids.astype(float)) and np.array_equal(flag, (ids % 3).astype(np.int8))
    assert np.all((bounds[1:-1] % 64 == 0) | (bounds[1:-1] == n))


def test_router_moves_columns_taken_rows_and_runs_as_route_rows():
    n = 700
    held = spread(n, seed=9)[::-1]  # this rank's rows, out of order, and a few it does not send
    extra = np.arange(len(held) // 3) + n
    ids_all = np.concatenate([held, extra])
    take = np.nonzero(ids_all < n)[0][::-1]  # the rows sent, in any order
    bounds = chunk_bounds(n, 32, COMM.size)
    lo, hi = bounds[COMM.rank], bounds[COMM.rank + 1]
    r = Router(COMM, bounds, ids_all, take=take)
    assert np.array_equal(r.ids, np.arange(lo, hi))
    col = np.column_stack([ids_all, 2 * ids_all]).astype(float)
    assert np.array_equal(r(col)[:, 1], 2.0 * r.ids)
    assert np.array_equal(r.taken(col[take])[:, 0], r.ids.astype(float))
    # runs of vertices behind each keyed row: row i has i % 4 vertices valued i + j / 10
    rb = Router(COMM, bounds, held)
    counts = held % 4
    xy = np.concatenate([i + np.arange(c)[:, None] / 10.0 * np.ones((1, 2)) for i, c in zip(held, counts)]
                        or [np.zeros((0, 2))])
    got = rb.runs(xy, counts)
    mine = np.arange(lo, hi)
    want = np.concatenate([i + np.arange(i % 4)[:, None] / 10.0 * np.ones((1, 2)) for i in mine] or [np.zeros((0, 2))])
    assert np.array_equal(got, want)


def test_owners_and_counts_come_from_the_rank_that_holds_the_range():
    n = 500
    bounds = chunk_bounds(n, 16, COMM.size)
    lo, hi = bounds[COMM.rank], bounds[COMM.rank + 1]
    answer = 7 * np.arange(lo, hi) % 11  # what the range's rank knows of each id
    asked = np.random.default_rng(COMM.rank).integers(0, n, size=300)
    assert np.array_equal(owners_of(COMM, bounds, asked, answer), 7 * asked % 11)
    counts = count_ids(COMM, bounds, spread(n) % 50)
    every = np.bincount(np.arange(n) % 50, minlength=n)  # each id 0..49 once per row that has it
    assert np.array_equal(counts, every[lo:hi])


def test_pieces_to_rank_0_are_bounded():
    rows = pack({"a": np.arange(1000 * (COMM.rank + 1)), "b": np.ones((1000 * (COMM.rank + 1), 3))})
    got = gather_rows(COMM, rows)
    if COMM.rank == 0:
        assert len(got) == 1000 * COMM.size * (COMM.size + 1) // 2
    if COMM.size > 1:  # pieces of at most 1 kB: many messages, each under the bound
        if COMM.rank == 1:
            send_rows(COMM, rows, 0, piece_bytes=1024)
        elif COMM.rank == 0:
            sizes = [p.nbytes for _, p in recv_rows(COMM, 1, rows.dtype, piece_bytes=1024)]
            assert max(sizes) <= 1024 and sum(sizes) == 2000 * rows.dtype.itemsize


@pytest.mark.parametrize("ties", [False, True])
def test_distributed_cuts_are_the_planners(ties):
    rng = np.random.default_rng(11)
    for trial in range(20):
        n = int(rng.integers(2, 300))
        coord = rng.normal(size=n)
        if ties:
            coord = np.round(coord, 1)
            coord[: n // 4] = 0.3  # a column of blocks at one coordinate
        degree = rng.integers(0, 7, size=n)
        mine = spread(n, seed=trial)
        for strips in (2, 3, 7):
            want = balanced_cuts(coord, 1.0 + 0.5 * degree, strips)
            got = distributed_cuts(COMM, coord[mine], mine, 2 + degree[mine], strips)
            assert np.array_equal(want, got), (trial, strips)


def test_route_each_moves_columns_of_any_shape():
    from pdem.parallel.rows import route_each
    mine = spread(300, seed=9)
    dest = mine % COMM.size
    got = route_each(COMM, dest, {"id": mine, "xy": np.column_stack([mine, 2 * mine]).astype(float),
                                  "none": np.zeros((len(mine), 0))})
    assert np.all(got["id"] % COMM.size == COMM.rank) and got["none"].shape == (len(got["id"]), 0)
    assert np.array_equal(got["xy"][:, 1], 2.0 * got["id"])
    assert np.array_equal(np.sort(got["id"]), np.arange(COMM.rank, 300, COMM.size))


@pytest.mark.parametrize("step", [1, 7, 1 << 16])
def test_routing_in_rounds_is_one_alltoallv(step, monkeypatch):
    """`alltoallv_taken` (rounds of at most ``step`` rows per rank) gives what one
    ``Alltoallv`` of all the rows gives, for a rank with nothing to send too."""
    from pdem.parallel import comm as mpi
    from pdem.parallel.moves import RowsView
    from pdem.parallel.rows import alltoallv_rows, received_counts
    monkeypatch.setattr(mpi, "ROUTE_PIECE_ROWS", step)
    rng = np.random.default_rng(17 + COMM.rank)
    n = 0 if COMM.rank == 1 else 40 + 13 * COMM.rank
    dest = rng.integers(0, COMM.size, n)
    order = np.argsort(dest, kind="stable")
    counts = np.bincount(dest, minlength=COMM.size)
    got = received_counts(COMM, counts)
    base = rng.random((n + 5, 3, 2))
    idx = rng.permutation(n + 5)[:n]
    for column in (base[:n], RowsView(base, idx), np.arange(n, dtype=np.int32), np.zeros((n, 0))):
        want = alltoallv_rows(COMM, np.asarray(column)[order], counts, got)
        have = mpi.alltoallv_taken(COMM, column, order, counts, got)
        assert have.dtype == want.dtype and have.shape == want.shape and np.array_equal(have, want)


@pytest.mark.parametrize("chunk", [64, 1 << 16])
def test_state_digest_of_blocks_spread_over_the_ranks_is_the_one_rank_digest(chunk, monkeypatch):
    """`gather.state_sha256` a chunk per rank at a time (`rows.pieces`): the same value as one
    rank's of all the blocks, with several chunks per rank (64) and with one chunk in all."""
    from types import SimpleNamespace

    from pdem.run import gather
    monkeypatch.setattr(gather, "DIGEST_CHUNK", chunk)
    monkeypatch.setattr("pdem.parallel.rows.PIECE_ROWS", 100)  # pieces of one chunk, or of one 64-id chunk
    n = 1000
    rng = np.random.default_rng(11)
    cols = {"position": rng.random((n, 2)), "angle": rng.random(n), "velocity": rng.random((n, 2)),
            "angular_velocity": rng.random(n)}
    # the rows out of order, and none on rank 0 when there are other ranks
    part = np.random.default_rng(13).integers(1 if COMM.size > 1 else 0, COMM.size, size=n)
    mine = np.nonzero(part == COMM.rank)[0][::-1]

    def blocks(ids):
        return SimpleNamespace(n_owned=len(ids), block_id=ids.astype(np.int64),
                               **{k: np.ascontiguousarray(v[ids]) for k, v in cols.items()})

    one = gather.state_sha256(None, blocks(np.arange(n)))
    assert gather.state_sha256(COMM, blocks(mine)) == one
    cols["velocity"][n - 1, 0] = np.nextafter(cols["velocity"][n - 1, 0], 2.0)  # the last block of the last chunk counts
    assert gather.state_sha256(COMM, blocks(mine)) != one
