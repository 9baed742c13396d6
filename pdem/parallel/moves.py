"""Blocks, interfaces and contacts moved to the ranks that own them, as NumPy rows.

The one way rows move between strips: at a restart and after the tiled set-up
(`pdem.parallel.placement`), and at a Verlet rebuild when blocks have crossed a cut
(`Strips.redistribute`). Every send is an ``Alltoallv`` of NumPy rows (`rows.route_each`),
O(N/P) per rank and in pieces below MPI's 2 GiB count limit (`comm.alltoallv_rows`); no
pickles. A block goes to its owner and, as a ghost, to the neighbours within the halo; an
interface or a contact to the owners of its two blocks. The blocks that arrive are ordered
as `state.blocks_from_records` orders them: owned then ghosts, each by global id, so a
move never changes a result.
"""

from __future__ import annotations

import numpy as np

from .. import memory
from ..fields import BLOCK_ARRAYS, BLOCK_DTYPES
from ..state.arrays import Blocks
from .rows import alltoallv_rows, received_counts, route_each
from ..kernels.runs import take_runs


def ghost_targets(strips, coord: np.ndarray, owner: np.ndarray):
    """(block index, rank) pairs: the neighbours whose strip lies within the halo of each
    centroid (`Strips.ghost_targets`, for many blocks)."""
    idx, dest = [], []
    edges = np.concatenate([[-np.inf], strips.cuts, [np.inf]])  # strip q is [edges[q], edges[q + 1])
    for side in (-1, 1):
        q = owner + side
        qc = np.clip(q, 0, strips.size - 1)
        ok = (q >= 0) & (q < strips.size) & (edges[qc] - strips.halo <= coord) & (coord < edges[qc + 1] + strips.halo)
        idx.append(np.nonzero(ok)[0])
        dest.append(q[ok])
    return np.concatenate(idx), np.concatenate(dest)


class RowsView:
    """Rows ``idx`` of an array, taken only when they are sent (`rows.route_each` indexes
    what it is given by the order of the destinations): one copy, in that order."""

    def __init__(self, a: np.ndarray, idx: np.ndarray):
        self.a, self.idx = a, idx
        self.dtype, self.shape = a.dtype, (len(idx),) + a.shape[1:]

    def __len__(self):
        return len(self.idx)

    def __getitem__(self, order):
        return self.a[self.idx[order]]

    def __array__(self, dtype=None, copy=None):
        out = self.a[self.idx]
        return out if dtype is None else out.astype(dtype, copy=False)


def segments(ptr: np.ndarray, sel: np.ndarray) -> np.ndarray:
    """The indices ptr[i] .. ptr[i + 1] - 1 of every i of ``sel``, in that order."""
    counts = (ptr[1:] - ptr[:-1])[sel]
    first = np.repeat(ptr[:-1][sel], counts)
    within = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
    return (first + within).astype(np.int64)


def route_blocks(comm, dest: np.ndarray, sel: np.ndarray, ghost: np.ndarray, columns: dict, xy: np.ndarray,
                 consume: bool = False, zero: dict | None = None) -> Blocks:
    """Blocks (owned first, then ghosts, each sorted by gid) after every rank has sent the rows
    ``sel`` of its block ``columns`` (`fields.BLOCK_ARRAYS` and ``shape_count``) to the ranks
    ``dest`` (``ghost``: 1 where a row goes as a ghost), each with its run of vertices of
    ``xy`` (collective). The vertices travel as runs behind their blocks, in the order the
    blocks are sent: no per-vertex destinations or ids. ``consume``: take the columns out of
    ``columns`` as they are sent. ``zero``: {name: trailing shape} of the block columns
    ``columns`` leaves out, made here as zeros (`blocks_from_rows`)."""
    counts = np.asarray(columns["shape_count"], dtype=np.int64)
    vptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    if comm is None or comm.size == 1:
        order = None
        runs = take_runs(xy, vptr, sel)
    else:
        order = np.argsort(dest, kind="stable")  # the order route_each sends the rows in
        runs = take_runs(xy, vptr, sel[order])
        per_rank = np.bincount(dest, weights=counts[sel], minlength=comm.size).astype(np.int64)
    del xy
    got = route_each(comm, dest, {"ghost": ghost, **{key: RowsView(columns.pop(key) if consume else columns[key], sel)
                                                     for key in list(columns)}}, consume=True)
    if order is not None:
        runs = alltoallv_rows(comm, runs, per_rank, received_counts(comm, per_rank))
    return blocks_from_rows(got, runs, zero)


def blocks_from_rows(rows: dict, runs: np.ndarray, zero: dict | None = None) -> Blocks:
    """Blocks from routed rows (columns; ``ghost``: 0 owned, 1 ghost; the block columns are
    taken out of ``rows``) and their vertices ``runs``, each block's run in the rows' order:
    owned first, then ghosts, each sorted by gid. ``zero``: {name: trailing shape} of the
    block columns ``rows`` leaves out, made as `memory.zeros`."""
    order = np.lexsort((rows["block_id"], rows["ghost"]))
    arrived = rows["shape_count"]
    aptr = np.concatenate([[0], np.cumsum(arrived)]).astype(np.int64)
    counts = arrived[order]
    n_owned = int(np.count_nonzero(rows["ghost"] == 0))
    arrs = {}
    zero = zero or {}
    for k in BLOCK_ARRAYS:  # each routed column freed once it is in order (``rows`` is emptied)
        arrs[k] = (memory.zeros((len(order),) + tuple(zero[k]), BLOCK_DTYPES[k]) if k in zero
                   else np.ascontiguousarray(rows.pop(k)[order], dtype=BLOCK_DTYPES[k]))
    ptr = np.zeros(len(order) + 1, dtype=np.int64)
    np.cumsum(counts, out=ptr[1:])
    shape_xy = np.ascontiguousarray(take_runs(np.asarray(runs, dtype=np.float64), aptr, order))
    return Blocks(**arrs, shape_ptr=ptr, shape_xy=shape_xy, n_owned=n_owned, n_ghost=len(order) - n_owned)


def send_blocks(comm, strips, columns: dict, xy: np.ndarray, coord: np.ndarray, owner: np.ndarray) -> Blocks:
    """This rank's blocks (owned, then ghosts) after every rank has sent its rows ``columns``
    (`fields.BLOCK_ARRAYS` and ``shape_count``; ``xy`` their vertices in order) to the owner
    ``owner`` of each and as ghosts to the neighbours within the halo of ``coord`` (collective)."""
    n = len(owner)
    gi, gq = ghost_targets(strips, coord, owner)
    sel = np.concatenate([np.arange(n), gi])
    dest = np.concatenate([owner, gq])
    ghost = np.concatenate([np.zeros(n, np.int8), np.ones(len(gi), np.int8)])
    return route_blocks(comm, dest, sel, ghost, columns, xy)


def send_to_owners(comm, columns: dict, oa: np.ndarray, ob: np.ndarray) -> dict:
    """Each row of ``columns`` to the rank ``oa`` and, where it is another one (>= 0), ``ob``
    (collective): the rows this rank gets."""
    twice = np.nonzero((ob >= 0) & (ob != oa))[0]
    rows = np.concatenate([np.arange(len(oa)), twice])
    return route_each(comm, np.concatenate([oa, ob[twice]]), {key: RowsView(val, rows) for key, val in columns.items()})
