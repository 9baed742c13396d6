"""Flat (CSR) vertex rings of a polygon mesh, and the vectorised helpers over them.

A mesh of n cells is ``ptr`` (n + 1,) and ``vid`` (ptr[-1],): the vertex ids of cell i
are ``vid[ptr[i]:ptr[i + 1]]``, in order around it; a "slot" is one entry of ``vid``. Used
by the mesh checks and repairs (`check.py`, `repair.py`); everything is numpy over the
flat arrays, no per-cell Python loop.
"""

from __future__ import annotations

import numpy as np


def unique_sorted(a):
    """Sorted unique values (by sorting: numpy's hash-based np.unique is slow on 10^6 ints)."""
    s = np.sort(a)
    return s[np.r_[True, s[1:] != s[:-1]]] if len(s) else s


def unique_rows(xy):
    """Unique rows of a (m, 2) array and, for every row, the index of its unique row."""
    order = np.lexsort((xy[:, 1], xy[:, 0]))
    s = xy[order]
    new = np.r_[True, np.any(s[1:] != s[:-1], axis=1)] if len(s) else np.zeros(0, dtype=bool)
    inv = np.empty(len(xy), dtype=np.int64)
    inv[order] = np.cumsum(new) - 1
    return s[new], inv


def cell_of(ptr):
    return np.repeat(np.arange(len(ptr) - 1), np.diff(ptr))


def next_slot(ptr):
    nxt = np.arange(1, ptr[-1] + 1)
    nz = np.diff(ptr) > 0
    nxt[ptr[1:][nz] - 1] = ptr[:-1][nz]
    return nxt


def prev_slot(ptr):
    prv = np.arange(-1, ptr[-1] - 1)
    nz = np.diff(ptr) > 0
    prv[ptr[:-1][nz]] = ptr[1:][nz] - 1
    return prv


def keep_slots(ptr, vid, keep):
    """The rings without the slots where ``keep`` is False."""
    counts = np.bincount(cell_of(ptr)[keep], minlength=len(ptr) - 1)
    new = np.zeros_like(ptr)
    np.cumsum(counts, out=new[1:])
    return new, vid[keep]


def keep_cells(ptr, vid, keep):
    """The rings where ``keep`` (per ring) is True."""
    new = np.zeros(int(keep.sum()) + 1, dtype=ptr.dtype)
    np.cumsum(np.diff(ptr)[keep], out=new[1:])
    return new, vid[keep[cell_of(ptr)]]


def ring_areas(ptr, vid, pts):
    """Signed areas of the rings (shoelace about each ring's first vertex)."""
    cell = cell_of(ptr)
    if len(cell) == 0:
        return np.zeros(len(ptr) - 1)
    first = np.minimum(ptr[:-1], len(vid) - 1)
    q = pts[vid] - pts[vid[first]][cell]
    qn = q[next_slot(ptr)]
    cross = q[:, 0] * qn[:, 1] - qn[:, 0] * q[:, 1]
    return 0.5 * np.bincount(cell, cross, minlength=len(ptr) - 1)


def edge_keys(ptr, vid, n_points):
    a, b = vid, vid[next_slot(ptr)]
    return np.minimum(a, b) * n_points + np.maximum(a, b)


def unshared(ptr, vid, n_points):
    """Slots whose edge (slot -> next slot) belongs to one ring only."""
    key = edge_keys(ptr, vid, n_points)
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    return cnt[inv.reshape(-1)] == 1


def ring_members(ptr, vid, n_points):
    """Sorted unique keys cell * n_points + point of every (ring, vertex)."""
    return unique_sorted(cell_of(ptr) * n_points + vid)


def components(n, pairs):
    """Label of every node: the smallest node of its connected component."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    _, first = np.unique(lab, return_index=True)
    return first[lab]


def box_pairs(lo, hi):
    """Pairs (i < j) of boxes that overlap (open intervals), found on a uniform grid."""
    n = len(lo)
    empty = np.zeros((0, 2), dtype=np.int64)
    if n < 2:
        return empty
    size = float(np.median((hi - lo).max(axis=1)))
    span = float((hi.max(axis=0) - lo.min(axis=0)).max())
    cs = size if size > 0 else (span or 1.0)
    g0 = np.floor((lo - lo.min(axis=0)) / cs).astype(np.int64)
    g1 = np.maximum(np.floor((hi - lo.min(axis=0)) / cs).astype(np.int64), g0)
    nx, ny = g1[:, 0] - g0[:, 0] + 1, g1[:, 1] - g0[:, 1] + 1
    cnt = nx * ny
    box = np.repeat(np.arange(n), cnt)
    local = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    gx = g0[box, 0] + local // ny[box]
    gy = g0[box, 1] + local % ny[box]
    key = gx * (int(gy.max()) + 1) + gy
    order = np.lexsort((box, key))
    key, box = key[order], box[order]
    found = []
    for s in range(1, len(key)):
        same = key[s:] == key[:-s]
        if not same.any():
            break
        found.append(np.stack([box[:-s][same], box[s:][same]], axis=1))
    if not found:
        return empty
    p = np.concatenate(found)
    key = unique_sorted(np.minimum(p[:, 0], p[:, 1]) * n + np.maximum(p[:, 0], p[:, 1]))
    p = np.stack([key // n, key % n], axis=1)
    p = p[p[:, 0] != p[:, 1]]
    i, j = p[:, 0], p[:, 1]
    hit = np.all((lo[i] < hi[j]) & (lo[j] < hi[i]), axis=1)
    return p[hit]


def chunks(items, size, cost, budget=2_000_000):
    """``items`` in groups of similar ``size``, each costing at most about ``budget``."""
    order = np.argsort(size, kind="stable")
    ranked = size[order]
    start = 0
    while start < len(order):
        m = int(ranked[start])
        top = np.searchsorted(ranked, 2 * m, side="right")  # padding at most doubles a ring
        end = max(start + 1, min(top, start + budget // max(1, cost(2 * m))))
        yield items[order[start:end]]
        start = end


def padded(ptr, cells, m):
    """Slot indices (k, m) of the rings ``cells``, the last slot repeated as padding."""
    cnt = np.diff(ptr)[cells]
    return ptr[cells][:, None] + np.minimum(np.arange(m), cnt[:, None] - 1)
