"""The thin layer over MPI that the rest of pdem calls.

Every function takes ``comm``, an mpi4py communicator or None; None and a communicator of
one rank are the same case (`normalise`), in which each collective returns what one rank
would get without calling MPI. Every rank must call every collective here, also a rank
with nothing to contribute (docs/parallel.md). mpi4py is imported only when a
communicator of several ranks is used, so ``import pdem`` does no MPI work.

The object collectives (`allgather`, `gather`, `bcast`) pickle; they are meant for small
messages (a line of text, a few numbers per rank). Arrays of O(N/P) rows go through the
buffer-based functions: `alltoallv_rows` (rows of a NumPy structured array to their
ranks, counted in rows, so no byte count overflows 32 bits before 2^31 rows) and
`send_rows` / `recv_rows` (one rank's rows to another in pieces of at most `PIECE_BYTES`),
and through the packages `reduce`, `rows` and `strips` built on them.
"""

from __future__ import annotations

import numpy as np
from ..errors import InputError

TAG_ROWS = 21  # `send_rows` / `recv_rows`: a row count, then pieces of rows
PIECE_BYTES = 64 << 20  # the largest message `send_rows` sends


def normalise(comm):
    """The communicator, or None for one rank."""
    return comm if (comm is not None and comm.size > 1) else None


def rank(comm) -> int:
    return 0 if comm is None else comm.rank


def size(comm) -> int:
    return 1 if comm is None else comm.size


def world():
    """MPI_COMM_WORLD, or None when mpi4py is not installed."""
    try:
        from mpi4py import MPI
    except ImportError:  # pragma: no cover - mpi4py is a dependency, but stay usable without it
        return None
    return MPI.COMM_WORLD


def allgather(comm, obj) -> list:
    """[obj of rank 0, obj of rank 1, ...] on every rank."""
    return [obj] if size(comm) == 1 else comm.allgather(obj)


def gather(comm, obj, root: int = 0):
    """The list of every rank's obj on ``root``, None elsewhere."""
    return [obj] if size(comm) == 1 else comm.gather(obj, root=root)


def bcast(comm, obj, root: int = 0):
    """``root``'s obj on every rank."""
    return obj if size(comm) == 1 else comm.bcast(obj, root=root)


def barrier(comm):
    if size(comm) > 1:
        comm.Barrier()


def first_message(comm, msg: str) -> str:
    """The first non-empty line among the ranks' ``msg`` (rank order), or "" (collective)."""
    return next((m for m in allgather(comm, msg) if m), "")


def agreed(comm, fn, unreadable: tuple = (), reason=None):
    """``fn()`` on every rank; an `InputError` on any rank, or one of the exception types
    ``unreadable`` (as the line ``reason(exc)``), is raised on all as the first rank's line
    (collective)."""
    msg, out = "", None
    try:
        out = fn()
    except InputError as exc:
        msg = str(exc)
    except unreadable as exc:
        msg = reason(exc)
    msg = first_message(comm, msg)
    if msg:
        raise InputError(msg)
    return out


def allreduce_max(comm, values: np.ndarray) -> np.ndarray:
    """Element-wise maximum over ranks of a small float array (one collective)."""
    if size(comm) == 1:
        return values
    from mpi4py import MPI
    out = np.empty_like(values)
    comm.Allreduce(values, out, op=MPI.MAX)
    return out


def allreduce_sum(comm, values: np.ndarray) -> np.ndarray:
    """Element-wise sum over ranks of an integer array (exact; one collective)."""
    if size(comm) == 1:
        return values
    from mpi4py import MPI
    out = np.empty_like(values)
    comm.Allreduce(values, out, op=MPI.SUM)
    return out


def allreduce_min(comm, values: np.ndarray) -> np.ndarray:
    """Element-wise minimum over ranks of a small array (one collective)."""
    if size(comm) == 1:
        return values
    from mpi4py import MPI
    out = np.empty_like(values)
    comm.Allreduce(values, out, op=MPI.MIN)
    return out


def _row_type(itemsize: int):
    from mpi4py import MPI
    return MPI.BYTE.Create_contiguous(itemsize).Commit()


def _bytes(rows: np.ndarray) -> np.ndarray:
    """The bytes of a contiguous array of rows (never a zero-length view: MPI wants a buffer)."""
    return rows.reshape(-1).view(np.uint8) if rows.size else np.zeros(1, dtype=np.uint8)


def received_counts(comm, counts: np.ndarray) -> np.ndarray:
    """How many rows each rank sends here, when this rank sends ``counts[q]`` to rank q."""
    counts = np.asarray(counts, dtype=np.int64)
    if size(comm) == 1:
        return counts
    got = np.empty(comm.size, dtype=np.int64)
    comm.Alltoall(counts, got)
    return got


def alltoallv_rows(comm, rows: np.ndarray, counts: np.ndarray, got: np.ndarray | None = None) -> np.ndarray:
    """Rows to their ranks: ``rows`` (any dtype, structured for several fields; a row is
    ``rows[i]``, of any trailing shape) are sorted by destination, ``counts[q]`` of them go
    to rank q. Returns the rows sent here, those of rank 0 first, each rank's in the order
    it sent them (collective). ``got``: `received_counts`, if known."""
    rows = np.ascontiguousarray(rows)
    if size(comm) == 1:
        return rows
    counts = np.asarray(counts, dtype=np.int64)
    got = received_counts(comm, counts) if got is None else np.asarray(got, dtype=np.int64)
    if max(int(counts.sum()), int(got.sum())) >= 1 << 31:
        raise OverflowError(f"alltoallv_rows: {max(int(counts.sum()), int(got.sum()))} rows on rank {comm.rank} "
                            "(at most 2^31 - 1)")
    out = np.empty((int(got.sum()),) + rows.shape[1:], dtype=rows.dtype)
    width = rows.dtype.itemsize * int(np.prod(rows.shape[1:], dtype=np.int64))
    if width == 0:
        return out
    sdispl = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int32)
    rdispl = np.concatenate([[0], np.cumsum(got)[:-1]]).astype(np.int32)
    row = _row_type(width)
    try:
        comm.Alltoallv([_bytes(rows), (counts.astype(np.int32), sdispl), row],
                       [_bytes(out), (got.astype(np.int32), rdispl), row])
    finally:
        row.Free()
    return out


ROUTE_PIECE_ROWS = 1 << 14  # the most rows a rank sends per round of `alltoallv_taken`


def rounds_plan(comm, counts: np.ndarray, got: np.ndarray) -> list:
    """The rounds in which `alltoallv_taken` sends rows sorted by destination (``counts[q]``
    for rank q; ``got``: `received_counts`), at most `ROUTE_PIECE_ROWS` rows per rank each,
    as many on every rank as the rank that sends the most: per round, the rows ``a:b`` of
    the sorted rows, their counts and offsets per destination, and the counts and offsets
    per source where they land among the rows received. The same for every column with
    these destinations, so made once (collective)."""
    from mpi4py import MPI
    counts = np.asarray(counts, dtype=np.int64)
    got = np.asarray(got, dtype=np.int64)
    n_send, n_got = int(counts.sum()), int(got.sum())
    if max(n_send, n_got) >= 1 << 31:
        raise OverflowError(f"alltoallv_taken: {max(n_send, n_got)} rows on rank {comm.rank} (at most 2^31 - 1)")
    step = ROUTE_PIECE_ROWS
    first = np.concatenate([[0], np.cumsum(counts)])  # where each destination's rows start
    at = np.concatenate([[0], np.cumsum(got)[:-1]])  # where each source's rows go in the result
    plan = []
    for j in range(int(comm.allreduce(-(-n_send // step), op=MPI.MAX))):
        a, b = min(j * step, n_send), min((j + 1) * step, n_send)
        lo = np.clip(first[:-1], a, b)
        sent = np.clip(first[1:], a, b) - lo
        recv = received_counts(comm, sent)
        plan.append((a, b, sent.astype(np.int32), (lo - a).astype(np.int32), recv.astype(np.int32),
                     at.astype(np.int32)))
        at = at + recv
    return plan


def alltoallv_taken(comm, column, order: np.ndarray, counts: np.ndarray, got: np.ndarray,
                    plan: list | None = None) -> np.ndarray:
    """`alltoallv_rows` of ``column[order]`` (``order``: the rows in the order of their
    destinations, ``counts[q]`` of them for rank q; ``got``: `received_counts`), sent in
    the rounds of ``plan`` (`rounds_plan`, made here if not given), at most
    `ROUTE_PIECE_ROWS` rows per rank each: only a round's rows are copied out of
    ``column``, and each round lands straight in its place of the result, so routing a
    column holds the result and one round's rows, not a second copy of every row sent. The
    same rows in the same order as one ``Alltoallv`` (collective)."""
    plan = rounds_plan(comm, counts, got) if plan is None else plan
    shape = (int(np.asarray(got).sum()),) + tuple(column.shape[1:])
    out = np.empty(shape, dtype=column.dtype)
    width = out.dtype.itemsize * int(np.prod(shape[1:], dtype=np.int64))
    if width == 0 or not plan:
        return out
    row = _row_type(width)
    try:
        for a, b, sent, sdispl, recv, rdispl in plan:
            piece = np.ascontiguousarray(column[order[a:b]])
            comm.Alltoallv([_bytes(piece), (sent, sdispl), row], [_bytes(out), (recv, rdispl), row])
            del piece
    finally:
        row.Free()
    return out


def _piece_rows(itemsize: int, piece_bytes: int) -> int:
    return max(1, piece_bytes // max(itemsize, 1))


def send_rows(comm, rows: np.ndarray, dest: int = 0, piece_bytes: int = PIECE_BYTES):
    """Send ``rows`` (1-D) to rank ``dest``, which calls `recv_rows`: their count, then
    pieces of at most ``piece_bytes`` (point to point, blocking)."""
    rows = np.ascontiguousarray(rows)
    comm.Send(np.array([len(rows)], dtype=np.int64), dest=dest, tag=TAG_ROWS)
    step = _piece_rows(rows.dtype.itemsize, piece_bytes)
    for k in range(0, len(rows) if rows.dtype.itemsize else 0, step):
        comm.Send(_bytes(rows[k:k + step]), dest=dest, tag=TAG_ROWS)


def recv_rows(comm, source: int, dtype, piece_bytes: int = PIECE_BYTES):
    """The rows rank ``source`` sends with `send_rows`, as (first row, piece) pairs of
    at most ``piece_bytes`` each (a generator: one piece in memory at a time)."""
    dtype = np.dtype(dtype)
    head = np.empty(1, dtype=np.int64)
    comm.Recv(head, source=source, tag=TAG_ROWS)
    n = int(head[0])
    step = _piece_rows(dtype.itemsize, piece_bytes)
    if dtype.itemsize == 0:
        yield 0, np.empty(n, dtype=dtype)
        return
    for k in range(0, n, step):
        piece = np.empty(min(step, n - k), dtype=dtype)
        comm.Recv(_bytes(piece), source=source, tag=TAG_ROWS)
        yield k, piece


def alltoall(comm, sends: list) -> list:
    """Object all-to-all: ``sends[r]`` goes to rank r; returns what each rank sent here."""
    return list(sends) if size(comm) == 1 else comm.alltoall(sends)


def exscan(comm, value: int) -> int:
    """Sum of an integer over the ranks before this one (0 on rank 0)."""
    if size(comm) == 1:
        return 0
    got = comm.exscan(int(value))
    return 0 if got is None else int(got)


def total(comm, value: int) -> int:
    """Sum of an integer over all ranks."""
    return int(value) if size(comm) == 1 else int(comm.allreduce(int(value)))


def abort(comm, status: int):
    """End every rank of ``comm`` with ``status`` (no-op on one rank: the caller exits)."""
    if size(comm) > 1:
        comm.Abort(status)
