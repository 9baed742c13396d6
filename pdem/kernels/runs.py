"""Runs of rows (a block's vertices) taken in the order of their blocks, without an index array."""

import numpy as np

from .jit import kernel


@kernel
def _take_runs(rows, ptr, sel, out):
    k = 0
    for j in range(sel.shape[0]):
        i = sel[j]
        for v in range(ptr[i], ptr[i + 1]):
            for c in range(rows.shape[1]):
                out[k, c] = rows[v, c]
            k += 1
    return k


def take_runs(rows: np.ndarray, ptr: np.ndarray, sel: np.ndarray) -> np.ndarray:
    """The rows ``ptr[i]`` .. ``ptr[i + 1] - 1`` of ``rows`` (m, w) of every i of ``sel``, in
    that order: ``rows[segments(ptr, sel)]`` with one array allocated (the result)."""
    ptr = np.asarray(ptr, dtype=np.int64)
    sel = np.asarray(sel, dtype=np.int64)
    total = int((ptr[1:] - ptr[:-1])[sel].sum()) if len(sel) else 0
    flat = rows.reshape(len(rows), int(np.prod(rows.shape[1:], dtype=np.int64)))
    out = np.empty((total, flat.shape[1]), dtype=rows.dtype)
    if total:
        _take_runs(flat, ptr, sel, out)
    return out.reshape((total,) + rows.shape[1:])


@kernel
def mixed_polygons(ptr, first, out):
    """XDMF ``Mixed`` connectivity of polygons: for block i, ``3, count, vertex ids`` with
    the ids ``first + ptr[i]`` .. ``first + ptr[i + 1] - 1``, into ``out`` (2 n + ptr[n])."""
    k = 0
    for i in range(ptr.shape[0] - 1):
        out[k] = 3
        out[k + 1] = ptr[i + 1] - ptr[i]
        k += 2
        for v in range(ptr[i], ptr[i + 1]):
            out[k] = first + v
            k += 1
    return k
