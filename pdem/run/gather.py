"""Gathers of the owned blocks and of the events, in canonical (global-id) order, and the
state digest that compares runs on different rank counts (collective).

`state_sha256` is O(N/P) per rank: the SHA-256 of the rows (x, y, angle, vx, vy, omega as
little-endian doubles) of every block in global-id order when there are at most
`DIGEST_CHUNK` blocks; above, the SHA-256 of the concatenated SHA-256 digests of the rows
of each chunk of `DIGEST_CHUNK` consecutive ids. Each rank gets whole chunks of rows, a
chunk at a time (`rows.pieces`: one piece, one ``Alltoallv``, a chunk's rows per rank in
memory), and hashes them; only the 32-byte chunk digests travel further. The value
depends on the state alone, never on the rank count."""

from __future__ import annotations

import hashlib

import numpy as np

from ..parallel import comm as mpi
from ..parallel.rows import chunk_bounds, gather_rows, piece_router, pieces
from ..parallel.sort import sort_rows
from ..state.arrays import EVENT_KEYS, EVENT_ORDER, EVENT_TYPES

DIGEST_CHUNK = 1 << 16  # blocks per chunk of the state digest


def gather_arrays(comm, parts: tuple, root_only: bool):
    """The arrays ``parts`` of every rank, concatenated in rank order (None off rank 0 with ``root_only``)."""
    if comm is None:
        return parts
    allp = mpi.gather(comm, parts) if root_only else mpi.allgather(comm, parts)
    if allp is None:
        return None
    return tuple(np.concatenate([p[i] for p in allp]) for i in range(len(parts)))


def gathered_state(comm, blocks, root_only=False):
    """(gid, position, angle, velocity, angular_velocity) of all blocks, sorted by gid.

    Collective; with ``root_only`` only rank 0 gets the arrays (others get None)."""
    b = blocks
    no = b.n_owned
    parts = gather_arrays(comm, (b.block_id[:no], b.position[:no], b.angle[:no], b.velocity[:no],
                                 b.angular_velocity[:no]), root_only)
    if parts is None:
        return None
    order = np.argsort(parts[0], kind="stable")
    return tuple(p[order] for p in parts)


def gathered_events(comm, events, start: int, root_only=True):
    """Events held since row ``start`` of every rank's buffer (`state.events.EventBuffer`), in
    canonical order (`fields.EVENT_ORDER`), on rank 0 (None elsewhere) or with
    ``root_only`` False on every rank: O(events) on the receiving ranks, a check for tests
    and small runs (the writers never gather them). Returns (dict of columns, new start)."""
    n = len(events)
    mine, _, _ = sort_rows(comm, np.ascontiguousarray(events.rows(start, n)), EVENT_ORDER)
    rows = gather_rows(comm, mine)
    if not root_only:
        rows = mpi.bcast(comm, rows)
    if rows is None:
        return None, n
    return {k: np.asarray(rows[k], dtype=EVENT_TYPES[k]) for k in EVENT_KEYS}, n


def state_sha256(comm, blocks) -> str:
    """SHA-256 of every block's position, angle and velocities in gid order (collective; see
    the module's docstring)."""
    b = blocks
    no = b.n_owned
    ids = b.block_id[:no]
    n = mpi.total(comm, no)
    bounds = chunk_bounds(n, DIGEST_CHUNK, mpi.size(comm))
    digests, rows = [], np.zeros((0, 6))
    for sel, pb, ends in pieces(ids, bounds, DIGEST_CHUNK):  # a chunk per rank at a time
        rows = piece_router(comm, "state digest: block", pb, ends, ids[sel])(_digest_rows(b, sel))
        digests += [hashlib.sha256(rows[k:k + DIGEST_CHUNK].tobytes()).digest()
                    for k in range(0, len(rows), DIGEST_CHUNK)]
    if n <= DIGEST_CHUNK:  # one chunk, on one rank: the digest of the rows themselves
        mine = hashlib.sha256(rows.tobytes()).hexdigest() if len(rows) else ""
        return max(mpi.allgather(comm, mine)) or hashlib.sha256(b"").hexdigest()
    return hashlib.sha256(b"".join(mpi.allgather(comm, b"".join(digests)))).hexdigest()


def _digest_rows(b, sel: np.ndarray) -> np.ndarray:
    """The rows ``sel`` of the owned blocks as the digest hashes them: (x, y, angle, vx, vy,
    omega), little-endian doubles."""
    return np.ascontiguousarray(np.column_stack([b.position[sel, 0], b.position[sel, 1], b.angle[sel],
                                                 b.velocity[sel, 0], b.velocity[sel, 1],
                                                 b.angular_velocity[sel]]).astype("<f8"))
