"""Rows keyed by global id, moved to the rank that writes (or owns) them.

A file writer gives every rank a contiguous range of global ids (``bounds[r]`` to
``bounds[r + 1]``); each rank sends the rows it owns to the rank whose range holds them
(one ``Alltoallv`` of NumPy rows, `pdem.parallel.comm.alltoallv_rows`: no pickles), and
gets back its own range's rows sorted by id, ready to be written as one contiguous slab.
With ``root_bounds`` all rows go to rank 0 (the gather of the serial fallback writer);
with ``even_bounds`` every rank writes a share (the collective writer); with
``chunk_bounds`` every rank's range is a whole number of fixed chunks of rows (the
checkpoint, whose digests are per chunk). A restart turns the same functions round:
`owners_of` asks the rank that read a block's row which rank owns the block now. All
ranks call every function here, also a rank with no rows.

Several arrays with the same rows travel as one structured array (`pack`, `unpack`), so
a row is one message element whatever its fields.
"""

from __future__ import annotations

import numpy as np

from ..memory import release
from .comm import (alltoallv_rows, alltoallv_taken, exscan, received_counts, recv_rows, rounds_plan,  # noqa: F401
                   send_rows, total)  # (total re-exported)
from ..kernels.runs import take_runs


def even_bounds(n: int, size: int) -> np.ndarray:
    """(size + 1,) range limits splitting ids 0..n-1 into near-equal contiguous ranges."""
    return (np.arange(size + 1, dtype=np.int64) * n) // max(size, 1)


def root_bounds(n: int, size: int) -> np.ndarray:
    """(size + 1,) range limits giving every id to rank 0."""
    b = np.full(size + 1, n, dtype=np.int64)
    b[0] = 0
    return b


def chunk_bounds(n: int, chunk: int, size: int) -> np.ndarray:
    """(size + 1,) range limits of ids 0..n-1 that give every rank a near-equal number of
    whole chunks of ``chunk`` ids (the last chunk may be short; a rank may get none)."""
    n_chunks = -(-n // chunk)
    return np.minimum(even_bounds(n_chunks, size) * chunk, n).astype(np.int64)


def pack(arrays: dict, order: np.ndarray | None = None) -> np.ndarray:
    """One structured array of the same-length ``arrays`` (name -> array of r rows, or
    anything with ``dtype``, ``shape`` and indexing by an index array), its rows in the
    order ``order`` (index array) if given."""
    arrays = {k: v if hasattr(v, "dtype") and hasattr(v, "shape") else np.asarray(v) for k, v in arrays.items()}
    n = len(next(iter(arrays.values()))) if order is None else len(order)
    dt = np.dtype([(k, v.dtype, v.shape[1:]) for k, v in arrays.items()])
    out = np.empty(n, dtype=dt)
    for k, v in arrays.items():
        out[k] = v if order is None else v[order]
    return out


def unpack(rows: np.ndarray) -> dict:
    """The fields of a structured array as contiguous arrays (name -> array)."""
    return {k: np.ascontiguousarray(rows[k]) for k in rows.dtype.names}


def route(comm, dest: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Send row i of ``rows`` to rank ``dest[i]``; returns the rows sent here (rank 0's
    first, each rank's in its order). Collective."""
    if comm is None or comm.size == 1:
        return rows
    dest = np.asarray(dest, dtype=np.int64)
    order = np.argsort(dest, kind="stable")
    counts = np.bincount(dest, minlength=comm.size)
    return alltoallv_rows(comm, rows[order], counts)


def route_columns(comm, dest: np.ndarray, columns: dict) -> np.ndarray:
    """`route` of the rows of ``columns`` (name -> array), packed straight in the order of
    their destinations (one copy of the rows to send, one received). Returns the
    structured rows sent here. Collective."""
    if comm is None or comm.size == 1:
        return pack(columns)
    dest = np.asarray(dest, dtype=np.int64)
    order = np.argsort(dest, kind="stable")
    return alltoallv_rows(comm, pack(columns, order), np.bincount(dest, minlength=comm.size))


def route_each(comm, dest: np.ndarray, columns: dict, consume: bool = False) -> dict:
    """`route` of the rows of ``columns`` (name -> array, or anything indexed by an index
    array), a column at a time, each in rounds (`alltoallv_taken`: beside the columns
    received, one round's rows are copied), no interleaving into rows and out again.
    Returns the columns sent here (rank 0's rows first). ``consume``: take each column out
    of ``columns`` as it is sent (so that, held nowhere else, it is freed, and its memory
    given back to the system, `pdem.memory.release`, before the next one: a received
    column holds the ghosts too, so it does not fit where the column sent was). Collective."""
    if comm is None or comm.size == 1:
        return {key: np.asarray(columns.pop(key) if consume else columns[key]) for key in list(columns)}
    dest = np.asarray(dest, dtype=np.int64)
    order = np.argsort(dest, kind="stable")
    counts = np.bincount(dest, minlength=comm.size)
    got = received_counts(comm, counts)
    plan = rounds_plan(comm, counts, got)  # the same rounds for every column
    out = {}
    for key in list(columns):
        val = columns.pop(key) if consume else columns[key]
        out[key] = alltoallv_taken(comm, val, order, counts, got, plan)
        del val
        if consume:  # the column sent is free: its pages go back to the system before the next one
            release()
    return out


def slab_rank(bounds: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """The rank whose range of ``bounds`` holds each id."""
    return np.searchsorted(bounds, np.asarray(ids, dtype=np.int64), side="right") - 1


def route_rows(comm, bounds: np.ndarray, ids: np.ndarray, *arrays):
    """Send each row to the rank whose range holds its id; return (ids, *arrays) of this
    rank's range sorted by id (stable: rows with equal ids keep their order).

    Parameters
    ----------
    comm : mpi4py communicator or None (one rank)
    bounds : (size + 1,) int64, contiguous id ranges per rank
    ids : (r,) int64, the key of each local row
    arrays : arrays with r rows each
    """
    ids = np.asarray(ids, dtype=np.int64)
    if comm is not None and comm.size > 1:
        got = unpack(route_columns(comm, slab_rank(bounds, ids),
                                   {"id": ids, **{f"a{i}": a for i, a in enumerate(arrays)}}))
        ids = got["id"]
        arrays = tuple(got[f"a{i}"] for i in range(len(arrays)))
    order = np.argsort(ids, kind="stable")
    return (ids[order],) + tuple(a[order] for a in arrays)


class Router:
    """Columns of rows keyed by ``ids`` to the ranks whose range of ``bounds`` holds their
    id, sorted by id (stable), one column at a time: the ids travel once, and a column's
    send and receive buffers are the only copies alive (collective per column).

    ``take``: the rows are ``column[take]`` of the columns given (an index array, e.g. the
    canonical interfaces), taken once, straight into the send buffer. ``order`` is the index
    into the columns of the rows in the order they are sent (None: all rows as they are), so
    that a column computed for the rows can be made in that order and handed to `moved`. On
    one rank nothing travels: a column comes back as it is when its rows are in id order."""

    def __init__(self, comm, bounds, ids, take=None):
        self.comm = comm
        ids = np.asarray(ids, dtype=np.int64)
        if take is not None:
            take = np.asarray(take, dtype=np.int64)
            ids = ids[take]
        self.take = take
        self.recv = self.counts = self.per_rank = None
        if comm is None or comm.size == 1:
            self.multi = False
            perm = None if len(ids) < 2 or np.all(ids[1:] >= ids[:-1]) else np.argsort(ids, kind="stable")
            self.within = perm
            self.order = take if perm is None else perm if take is None else take[perm]
            self.ids = ids if perm is None else ids[perm]
            return
        self.multi = True
        dest = slab_rank(bounds, ids)
        send = np.argsort(dest, kind="stable")
        self.counts = np.bincount(dest, minlength=comm.size)
        self.got = received_counts(comm, self.counts)
        self.dest = dest if take is None else None  # for runs of rows behind the keyed rows
        rid = alltoallv_rows(comm, ids[send], self.counts, self.got)
        del ids
        self.order = (send if take is None else take[send]).astype(np.int32)  # a rank's rows fit in int32
        self.within = send.astype(np.int32) if take is not None else self.order
        del send
        self.recv = np.argsort(rid, kind="stable").astype(np.int32)
        self.ids = rid[self.recv]

    def __call__(self, column: np.ndarray) -> np.ndarray:
        """The rows of ``column`` (all rows; ``take`` is applied here), routed and sorted."""
        return self.moved(column if self.order is None else column[self.order])

    def taken(self, rows: np.ndarray) -> np.ndarray:
        """As a call, for ``rows`` that are ``column[take]`` already (one per keyed row)."""
        return self.moved(rows if self.within is None else rows[self.within])

    def moved(self, rows: np.ndarray) -> np.ndarray:
        """``rows`` in the order `order` sends them, routed and sorted by id."""
        if not self.multi:
            return rows
        rows = alltoallv_rows(self.comm, rows, self.counts, self.got)
        return rows[self.recv]

    def runs(self, rows: np.ndarray, counts: np.ndarray) -> np.ndarray:
        """``rows`` in runs of ``counts`` per keyed row (a block's vertices; ``take`` not
        given), routed and ordered as the keyed rows are, each run kept in its order."""
        counts = np.asarray(counts, dtype=np.int64)
        if self.order is None:
            return self.moved_runs(rows, counts)
        ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        return self.moved_runs(take_runs(rows, ptr, self.order), counts)

    def moved_runs(self, rows: np.ndarray, counts: np.ndarray) -> np.ndarray:
        """`runs` for ``rows`` already in the runs of the order `order` sends them
        (``counts`` per keyed row in the columns' order)."""
        assert self.take is None, "Router.runs: rows of all keyed rows only"
        if not self.multi:
            return rows
        counts = np.asarray(counts, dtype=np.int64)
        per_rank = np.bincount(self.dest, weights=counts, minlength=self.comm.size).astype(np.int64)
        arrived = alltoallv_rows(self.comm, rows, per_rank, received_counts(self.comm, per_rank))
        del rows
        runs = alltoallv_rows(self.comm, counts[self.order], self.counts, self.got)  # in arrival order
        aptr = np.concatenate([[0], np.cumsum(runs)]).astype(np.int64)
        del runs
        return take_runs(arrived, aptr, self.recv)


PIECE_ROWS = 1 << 14  # the most rows per rank a file writer routes at once (`pieces`)


def pieces(ids: np.ndarray, bounds: np.ndarray, chunk: int = 1, take=None):
    """The rows ``ids`` (or ``ids[take]``) of a file's ranges ``bounds`` in pieces, at most
    `PIECE_ROWS` rows per rank each and whole chunks of ``chunk`` ids (at least one; every
    rank's range starts at a chunk, as `chunk_bounds` gives), the same number of pieces on
    every rank: piece j of rank r holds the ids ``bounds[r] + j * step`` up to the next
    piece's. Yields, in order, the indices of the piece's rows (into ``take`` when given),
    the bounds to route them with (a `Router`'s: rank r's part starts at ``pb[r]``; no id
    outside the piece is given to it) and where each rank's part ends. So a writer holds
    one piece of copies at a time, never a whole range's."""
    bounds = np.asarray(bounds, dtype=np.int64)
    m = len(ids) if take is None else len(take)
    span = bounds[1:] - bounds[:-1]
    step = chunk * max(1, PIECE_ROWS // chunk)
    k = max(1, -(-int(span.max(initial=0)) // step))
    if k == 1:
        yield np.arange(m), bounds, bounds[1:]
        return
    part = np.empty(m, dtype=np.int32)  # the piece of each row, found a piece of rows at a time
    for a in range(0, m, PIECE_ROWS):
        i = np.asarray(ids[a:a + PIECE_ROWS] if take is None else ids[take[a:a + PIECE_ROWS]], dtype=np.int64)
        part[a:a + len(i)] = (i - bounds[slab_rank(bounds, i)]) // step
    for j in range(k):
        starts, ends = bounds[:-1] + np.minimum(span, j * step), bounds[:-1] + np.minimum(span, (j + 1) * step)
        yield np.flatnonzero(part == j), np.append(starts, ends[-1]), ends


def piece_router(comm, what: str, pb: np.ndarray, ends: np.ndarray, ids: np.ndarray, take=None) -> Router:
    """The `Router` of one of `pieces`, checked: this rank gets every id of its part, once
    (RuntimeError naming ``what`` otherwise). Collective."""
    router = Router(comm, pb, ids, take=take)
    rank = 0 if comm is None else comm.rank
    lo, hi = int(pb[rank]), int(ends[rank])
    if not np.array_equal(router.ids, np.arange(lo, hi)):
        raise RuntimeError(f"{what} ids of rank {rank} are not {lo}..{hi - 1}")
    return router


def range_total(comm, bounds: np.ndarray, ids: np.ndarray, weights: np.ndarray) -> int:
    """The sum of ``weights`` of the rows (keyed by ``ids``, on any rank) whose id lies in
    this rank's range of ``bounds`` (e.g. the vertices of its blocks): each rank's sums
    per destination, exchanged (collective; O(P) memory beside the rows)."""
    per_rank = np.zeros(len(bounds) - 1, dtype=np.int64)
    for a in range(0, len(ids), PIECE_ROWS):
        per_rank += np.bincount(slab_rank(bounds, ids[a:a + PIECE_ROWS]), weights=weights[a:a + PIECE_ROWS],
                                minlength=len(per_rank)).astype(np.int64)
    if comm is None or comm.size == 1:
        return int(per_rank[0])
    return int(received_counts(comm, per_rank).sum())


def owners_of(comm, bounds: np.ndarray, ids: np.ndarray, slab_owner: np.ndarray) -> np.ndarray:
    """For each of ``ids``, ``slab_owner[id - bounds[r]]`` on the rank r whose range holds
    it: a question to that rank and its answer, two ``Alltoallv`` (collective).

    ``slab_owner`` : (bounds[rank + 1] - bounds[rank],) what this rank knows of its range."""
    ids = np.asarray(ids, dtype=np.int64)
    if comm is None or comm.size == 1:
        return np.asarray(slab_owner)[ids - bounds[0]]
    dest = slab_rank(bounds, ids)
    order = np.argsort(dest, kind="stable")
    counts = np.bincount(dest, minlength=comm.size)
    asked = alltoallv_rows(comm, ids[order], counts)
    asked_counts = np.zeros(comm.size, dtype=np.int64)
    comm.Alltoall(counts.astype(np.int64), asked_counts)
    answer = np.asarray(slab_owner)[asked - bounds[comm.rank]].astype(np.int64)
    back = alltoallv_rows(comm, answer, asked_counts)
    out = np.empty(len(ids), dtype=np.int64)
    out[order] = back
    return out


def count_ids(comm, bounds: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """How often each id of this rank's range occurs in ``ids`` over all ranks (collective)."""
    ids = np.asarray(ids, dtype=np.int64)
    lo, hi = (bounds[0], bounds[-1]) if comm is None or comm.size == 1 else bounds[comm.rank:comm.rank + 2]
    mine = route(comm, slab_rank(bounds, ids), ids)
    return np.bincount(mine - lo, minlength=int(hi - lo)) if hi > lo else np.zeros(0, dtype=np.int64)


def gather_rows(comm, rows: np.ndarray, root: int = 0):
    """Every rank's ``rows`` (1-D) on ``root``, in rank order (None elsewhere), each sent in
    pieces of at most `pdem.parallel.comm.PIECE_BYTES` (collective)."""
    if comm is None or comm.size == 1:
        return rows
    if comm.rank != root:
        send_rows(comm, rows, root)
        return None
    parts = [rows if q == root else np.concatenate([p for _, p in recv_rows(comm, q, rows.dtype)] or
                                                   [np.zeros(0, dtype=rows.dtype)])
             for q in range(comm.size)]
    return np.concatenate(parts)


exclusive_prefix = exscan


def pieces_to_root(comm, rows: np.ndarray, root: int = 0):
    """Every rank's ``rows`` (1-D, the same dtype) on ``root`` in rank order, as (position,
    piece) pairs, the position counted over the rows of all ranks in rank order; pieces of
    another rank are of at most `pdem.parallel.comm.PIECE_BYTES`, so ``root`` holds one at a
    time besides its own rows. A generator to iterate to its end on every rank: off
    ``root`` it sends this rank's rows and yields nothing."""
    if comm is None or comm.size == 1:
        if len(rows):
            yield 0, rows
        return
    if comm.rank != root:
        send_rows(comm, rows, root)
        return
    at = 0
    for q in range(comm.size):
        if q == root:
            if len(rows):
                yield at, rows
            at += len(rows)
            continue
        got = 0
        for k, piece in recv_rows(comm, q, rows.dtype):
            yield at + k, piece
            got = k + len(piece)
        at += got
