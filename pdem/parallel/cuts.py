"""Strip cuts from blocks spread over the ranks, equal to those of the whole assembly.

`pdem.parallel.strips.balanced_cuts` places the n - 1 cuts of n strips on one rank that
has every block's centroid coordinate and weight. A restart has each rank hold a slab of
the blocks only; `distributed_cuts` finds the same cuts (bitwise) from the slabs, with a
few dozen reductions of n - 1 numbers and no gather of the coordinates:

- the blocks are ordered by (coordinate, global id), the order `balanced_cuts` sorts them
  in (a stable sort of blocks stored by global id); the cut after strip j lies between the
  first block at which the running weight reaches j / n of the total and the next block;
- that block is found by bisection: first over the coordinate (as the 64-bit integers
  that order doubles as the doubles are ordered), the running weight up to a coordinate
  being one sum over ranks, then, among blocks at that very coordinate, over the global id;
- the next block's coordinate (or, for the last block, the previous one's) is a minimum
  (maximum) over ranks.

Weights are given in half units (``weight2`` = 2 x weight, integers: `block_weights` is
1 + 0.5 per interface), so every running sum is exact, as the one-rank cumulative sum of
halves is. Collective: every rank calls it, also one with no blocks.
"""

from __future__ import annotations

import numpy as np

from .comm import allreduce_max, allreduce_min, allreduce_sum, total
from .comm import allgather
from .strips import balanced_cuts

_LOW = np.int64(0x7FFFFFFFFFFFFFFF)
_BIG, _SMALL = np.iinfo(np.int64).max, np.iinfo(np.int64).min


def order_keys(x: np.ndarray) -> np.ndarray:
    """int64 keys ordered as the doubles ``x`` are (-0.0 as +0.0; no NaN). Signed, so
    that MPI's minimum and maximum of int64 order them too."""
    u = (np.asarray(x, dtype=np.float64) + 0.0).view(np.int64)
    return np.where(u < 0, u ^ _LOW, u)


def from_keys(k: np.ndarray) -> np.ndarray:
    """The doubles of `order_keys` keys."""
    k = np.asarray(k, dtype=np.int64)
    return np.where(k < 0, k ^ _LOW, k).view(np.float64)


def _middle(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """floor((lo + hi) / 2) of int64 arrays, without overflow."""
    return (lo >> 1) + (hi >> 1) + (lo & hi & 1)


def distributed_cuts(comm, coord: np.ndarray, gid: np.ndarray, weight2: np.ndarray, n: int) -> np.ndarray:
    """The ``balanced_cuts`` of the blocks of all ranks (coordinate ``coord`` [m], global id
    ``gid``, weight ``weight2`` / 2), on every rank: (n - 1,) cut positions [m]."""
    if n == 1:
        return np.zeros(0)
    n_all = total(comm, len(coord))
    if n_all < 2:
        parts = allgather(comm, (np.asarray(coord, dtype=float), np.asarray(weight2, dtype=float)))
        return balanced_cuts(np.concatenate([p[0] for p in parts]), 0.5 * np.concatenate([p[1] for p in parts]), n)
    key = order_keys(coord)
    gid = np.asarray(gid, dtype=np.int64)
    order = np.lexsort((gid, key))
    key, gid, w2 = key[order], gid[order], np.asarray(weight2, dtype=np.int64)[order]
    cum = np.concatenate([[0], np.cumsum(w2)]).astype(np.int64)
    m = len(key)
    whole = int(allreduce_sum(comm, np.array([cum[-1]], dtype=np.int64))[0])
    targets = (whole / 2.0) * np.arange(1, n) / n

    def reached(s):  # the comparison of the one-rank cumulative sum (of halves) with the targets
        return s / 2.0 >= targets

    # the coordinate: the smallest key whose running weight (key <= it) reaches the target
    big, small = _BIG, _SMALL
    lo_key = allreduce_min(comm, np.array([key[0] if m else big], dtype=np.int64))[0] - 1
    hi_key = allreduce_max(comm, np.array([key[-1] if m else small], dtype=np.int64))[0]
    lo = np.full(n - 1, lo_key, dtype=np.int64)
    hi = np.full(n - 1, hi_key, dtype=np.int64)
    while np.any(hi > lo + 1):
        mid = _middle(lo, hi)
        ok = reached(allreduce_sum(comm, cum[np.searchsorted(key, mid, side="right")]))
        hi, lo = np.where(ok, mid, hi), np.where(ok, lo, mid)
    # among the blocks at that coordinate: the smallest global id that reaches it
    first = np.searchsorted(key, hi, side="left")
    last = np.searchsorted(key, hi, side="right")
    below = allreduce_sum(comm, cum[first])

    def up_to(g):  # running weight of the tied blocks with gid <= g, per target
        return np.array([cum[a + np.searchsorted(gid[a:b], g[j], side="right")] - cum[a]
                         for j, (a, b) in enumerate(zip(first, last))], dtype=np.int64)

    glo = np.full(n - 1, -1, dtype=np.int64)
    ghi = allreduce_max(comm, np.array([gid[a:b].max() if b > a else -1 for a, b in zip(first, last)],
                                       dtype=np.int64))
    while np.any(ghi > glo + 1):
        mid = _middle(glo, ghi)
        ok = reached(below + allreduce_sum(comm, up_to(mid)))
        ghi, glo = np.where(ok, mid, ghi), np.where(ok, glo, mid)
    # the block after it (or, after the last block, the one before it)
    after = np.array([a + np.searchsorted(gid[a:b], ghi[j], side="right") for j, (a, b) in
                      enumerate(zip(first, last))], dtype=np.int64)
    before = np.array([a + np.searchsorted(gid[a:b], ghi[j], side="left") for j, (a, b) in
                       enumerate(zip(first, last))], dtype=np.int64)
    n_after = allreduce_sum(comm, m - after)
    nxt = allreduce_min(comm, np.where(after < m, key[np.minimum(after, m - 1)] if m else big, big))
    prev = allreduce_max(comm, np.where(before > 0, key[np.maximum(before - 1, 0)] if m else small, small))
    x = from_keys(hi)
    a = np.where(n_after > 0, x, from_keys(prev))
    b = np.where(n_after > 0, from_keys(nxt), x)
    return 0.5 * (a + b)
