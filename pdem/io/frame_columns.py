"""The columns of a frame computed from a rank's state, a piece of rows at a time: the world
vertices of the owned blocks, the ends of the interfaces' spring lines, the blocks' damage,
and the rows of the interfaces this rank accounts for.
"""

from __future__ import annotations

import numpy as np

from ..kernels.runs import take_runs
from ..specimen.polygons import rotate
from ..state.arrays import failed_count


ROWS_AT_ONCE = 65536  # blocks or interfaces per piece where a frame computes coordinates


def canonical_rows(snap):
    """Indices of this rank's canonical interfaces (None: all of them, as on one rank)."""
    c = snap.canonical
    return None if np.all(c) else np.flatnonzero(c).astype(np.int32)


def no_rows(sel, n_all: int) -> int:
    """How many rows the selection ``sel`` (indices, or None for all ``n_all``) takes."""
    return n_all if sel is None else len(sel)


def world_vertices(b, order=None) -> np.ndarray:
    """(m, 2) world coordinates of the vertices of the owned blocks ``order`` (indices, or
    None for all in their order), each block's in its CSR order; computed a piece of blocks
    at a time (no per-vertex temporaries of the whole rank)."""
    order = np.arange(b.n_owned) if order is None else order
    ptr = b.shape_ptr
    counts = (ptr[1:] - ptr[:-1])[order]
    start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    out = np.empty((int(start[-1]), 2))
    for a in range(0, len(order), ROWS_AT_ONCE):
        sel = order[a:a + ROWS_AT_ONCE]
        owner = np.repeat(sel, counts[a:a + ROWS_AT_ONCE])
        out[start[a]:start[a + len(sel)]] = b.position[owner] + rotate(take_runs(b.shape_xy, ptr, sel),
                                                                       b.angle[owner])
    return out


def interface_line_ends(b, f, sel):
    """(k, 4) world coordinates of the two ends of the spring line of interfaces ``sel``
    (indices, in that order, or None for all), a piece at a time."""
    sel = np.arange(len(f.ia)) if sel is None else sel
    out = np.empty((len(sel), 4))
    for a in range(0, len(sel), ROWS_AT_ONCE):
        s = sel[a:a + ROWS_AT_ONCE]
        ia = f.ia[s]
        half = 0.5 * f.width[s][:, None] * f.tangent[s]
        ends = np.stack([f.rho_a[s] - half, f.rho_a[s] + half], axis=1)
        pts = b.position[ia][:, None, :] + rotate(ends, b.angle[ia][:, None])
        out[a:a + len(s)] = pts.reshape(-1, 4)
    return out


def block_damage(b, f, nsp):
    """Failed fraction of the springs of all interfaces around each owned block."""
    no = b.n_owned
    nfail = failed_count(f.failed)
    num, den = np.zeros(no), np.zeros(no)
    for side in (f.ia, f.ib):
        own = (side >= 0) & (side < no)
        num += np.bincount(side[own], weights=nfail[own], minlength=no)
        den += nsp * np.bincount(side[own], minlength=no)
    return np.divide(num, den, out=np.zeros(no), where=den > 0)
