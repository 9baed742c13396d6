"""Rows of every rank sorted together by key fields, each rank keeping a contiguous part
of the sorted sequence (a sample sort; collective).

`sort_rows` is how the crack events of a flush are put in their canonical order without
gathering them: every rank sorts its rows, draws a few regularly spaced samples (each
standing for the run of rows up to the next), and all ranks get every rank's samples
(O(P^2) small rows, independent of the row count). From them every rank picks the same
P - 1 splitters, the keys at which the samples' cumulative row count passes r/P of all
rows; each row goes to the rank between the splitters around its key (one NumPy
``Alltoallv``), which merges what it got. Rank r then holds the rows of positions
``offset`` to ``offset + len`` of the sorted sequence (``offset``: the exclusive prefix of
the counts), a contiguous slab it can write itself. Each splitter is off its target by at
most one run per rank, so with `OVERSAMPLE` samples per rank and rank a rank receives at
most (1 + 2 / OVERSAMPLE) N / P + 2 P of the N rows.

The order is that of one stable sort of every rank's rows concatenated in rank order
(``np.lexsort`` of the keys, last key least significant): rows with equal keys all go to
one rank and keep their rank order, each rank's in the order it held them.
"""

from __future__ import annotations

from bisect import bisect_left

import numpy as np

from . import comm as mpi
from .rows import alltoallv_rows, pack

OVERSAMPLE = 4  # samples each rank draws per rank of the communicator


def lex_order(rows: np.ndarray, keys: tuple) -> np.ndarray:
    """The stable order of ``rows`` (structured) by the fields ``keys``, major key first."""
    return np.lexsort(tuple(rows[k] for k in reversed(keys)))


def _splitters(comm, rows: np.ndarray, keys: tuple, n: int) -> list:
    """The P - 1 key tuples that split the sorted rows of all ranks (``n`` in all) into P
    near-equal parts (the same on every rank; None for a part past the last sample)."""
    size, n_local = comm.size, len(rows)
    s = min(n_local, OVERSAMPLE * size)
    at = (np.arange(s, dtype=np.int64) * n_local) // s  # strictly increasing: s <= n_local
    weight = np.diff(np.append(at, n_local))
    sample = pack({**{k: rows[k][at] for k in keys}, "weight": weight})
    every = np.concatenate(mpi.allgather(comm, sample))
    every = every[lex_order(every, keys)]
    before = np.cumsum(every["weight"]) - every["weight"]  # rows of all ranks before each sample's run
    pick = np.searchsorted(before, (np.arange(1, size, dtype=np.int64) * n) // size, side="left")
    return [tuple(every[k][p].item() for k in keys) if p < len(every) else None for p in pick]


def sort_rows(comm, rows: np.ndarray, keys: tuple):
    """Sort the rows of all ranks together by the fields ``keys`` (collective).

    Parameters
    ----------
    comm : mpi4py communicator or None (one rank)
    rows : (r,) structured array, this rank's rows (any order)
    keys : field names of ``rows``, major key first

    Returns
    -------
    mine : (m,) this rank's part of the sorted rows
    offset : int, the position of ``mine[0]`` in the sorted rows of all ranks
    n : int, the rows of all ranks
    """
    rows = rows[lex_order(rows, keys)]
    if mpi.size(comm) == 1:
        return rows, 0, len(rows)
    n = mpi.total(comm, len(rows))
    if n == 0:
        return rows, 0, 0
    split = _splitters(comm, rows, keys, n)
    cols = [rows[k] for k in keys]
    cut = [len(rows) if s is None else bisect_left(range(len(rows)), s, key=lambda i: tuple(c[i].item() for c in cols))
           for s in split]
    counts = np.diff(np.array([0] + cut + [len(rows)], dtype=np.int64))
    got = alltoallv_rows(comm, rows, counts)
    mine = got[lex_order(got, keys)]
    return mine, mpi.exscan(comm, len(mine)), n
