"""Rows keyed by global id, moved to the rank that writes them.

A file writer gives every rank a contiguous range of global ids (``bounds[r]`` to
``bounds[r + 1]``); each rank sends the rows it owns to the rank whose range holds them
(one ``alltoall``), and gets back its own range's rows sorted by id, ready to be written
as one contiguous slab. With ``root_bounds`` all rows go to rank 0 (the gather of the
serial fallback writer); with ``even_bounds`` every rank writes a share (the collective
writer). All ranks call every function here, also a rank with no rows.
"""

from __future__ import annotations

import numpy as np

from .comm import alltoall, exscan, total  # noqa: F401  (total re-exported)


def even_bounds(n: int, size: int) -> np.ndarray:
    """(size + 1,) range limits splitting ids 0..n-1 into near-equal contiguous ranges."""
    return (np.arange(size + 1, dtype=np.int64) * n) // max(size, 1)


def root_bounds(n: int, size: int) -> np.ndarray:
    """(size + 1,) range limits giving every id to rank 0."""
    b = np.full(size + 1, n, dtype=np.int64)
    b[0] = 0
    return b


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
        dest = np.searchsorted(bounds, ids, side="right") - 1
        order = np.argsort(dest, kind="stable")
        cuts = np.searchsorted(dest[order], np.arange(comm.size + 1))
        sends = []
        for r in range(comm.size):
            sel = order[cuts[r]:cuts[r + 1]]
            sends.append((ids[sel],) + tuple(a[sel] for a in arrays))
        got = alltoall(comm, sends)
        ids = np.concatenate([g[0] for g in got])
        arrays = tuple(np.concatenate([g[i + 1] for g in got]) for i in range(len(arrays)))
    order = np.argsort(ids, kind="stable")
    return (ids[order],) + tuple(a[order] for a in arrays)


exclusive_prefix = exscan
