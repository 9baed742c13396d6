"""Per-cell geometry over cells in CSR form (``ptr``, ``xy``), used while building a specimen.

- `cell_properties` (numba): area, centroid and polar moment of every cell with 1 to
  `PAIRWISE_MAX` vertices, as `polygons.properties`; longer cells are left to the caller
  (`pdem.specimen.assembly` computes them with the numpy helper).
- `clip_clean_regions` (numba): the Voronoi regions of the cells clipped to
  [0, xmax] x [0, ymax] and cleaned (`polygons.clean`: counter-clockwise, no repeated or
  collinear vertices), written as a new CSR; it reports the first empty or unbounded region.
- `cells_convex` (vectorised numpy): `polygons.is_convex` of every cell.

Each does, bit for bit, what the numpy helper of `polygons.py` it stands for does to one
polygon (the same float operations in the same order, numpy's pairwise summation
included, `_pairwise_sum`), so that a specimen does not depend on which of the two built
it; they replace per-cell Python loops. The numba kernels are compiled with the options
of `pdem.kernels.jit`, whose cache is keyed on this file's source too.
"""

from __future__ import annotations

import math

import numpy as np

from ..kernels.jit import kernel

PAIRWISE_MAX = 128  # numpy sums longer arrays recursively; cells with more vertices go to the numpy helpers


@kernel
def _pairwise_sum(a, n):
    """``a[:n].sum()`` as numpy computes it for n <= 128: in order below 8 terms, else 8 accumulators."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return 0.0 + res
    r0, r1, r2, r3, r4, r5, r6, r7 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]
    i = 8
    while i < n - n % 8:
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[i]
        i += 1
    return 0.0 + res


@kernel
def cell_properties(ptr, xy, area, centroid, polar):
    """Area [m^2], centroid [m] and polar moment about the centroid [m^4] of every cell with
    1 to PAIRWISE_MAX vertices (`polygons.properties`); other cells are left untouched."""
    mmax = 1
    for i in range(len(ptr) - 1):
        mmax = max(mmax, ptr[i + 1] - ptr[i])
    cr = np.empty(mmax)
    sx = np.empty(mmax)
    sy = np.empty(mmax)
    sj = np.empty(mmax)
    for i in range(len(ptr) - 1):
        lo = ptr[i]
        m = ptr[i + 1] - lo
        if m < 1 or m > PAIRWISE_MAX:
            continue
        ox = xy[lo, 0]
        oy = xy[lo, 1]
        for k in range(m):
            k1 = k + 1 if k + 1 < m else 0
            x0 = xy[lo + k, 0] - ox
            y0 = xy[lo + k, 1] - oy
            x1 = xy[lo + k1, 0] - ox
            y1 = xy[lo + k1, 1] - oy
            c = x0 * y1 - x1 * y0
            cr[k] = c
            sx[k] = (x0 + x1) * c
            sy[k] = (y0 + y1) * c
            sj[k] = (x0 * x0 + x0 * x1 + x1 * x1 + y0 * y0 + y0 * y1 + y1 * y1) * c
        a = 0.5 * _pairwise_sum(cr, m)
        cx = _pairwise_sum(sx, m) / (6.0 * a)
        cy = _pairwise_sum(sy, m) / (6.0 * a)
        jo = _pairwise_sum(sj, m) / 12.0
        area[i] = a
        centroid[i, 0] = cx + ox
        centroid[i, 1] = cy + oy
        polar[i] = jo - a * (cx * cx + cy * cy)


@kernel
def _clean_one(p, m, tol):
    """`polygons.clean` of p[:m] in place; returns the new vertex count."""
    # counter-clockwise (only the sign of the area matters)
    s = 0.0
    for k in range(m):
        k1 = k + 1 if k + 1 < m else 0
        s += p[k, 0] * p[k1, 1] - p[k1, 0] * p[k, 1]
    if s < 0.0:
        for k in range(m // 2):
            for d in range(2):
                t = p[k, d]
                p[k, d] = p[m - 1 - k, d]
                p[m - 1 - k, d] = t
    # duplicates: each vertex against its original predecessor
    keep = np.empty(m, dtype=np.bool_)
    for k in range(m):
        km = k - 1 if k > 0 else m - 1
        keep[k] = math.hypot(p[k, 0] - p[km, 0], p[k, 1] - p[km, 1]) > tol
    n = 0
    for k in range(m):
        if keep[k]:
            p[n, 0] = p[k, 0]
            p[n, 1] = p[k, 1]
            n += 1
    # collinear vertices, one at a time, always restarting from the first
    changed = True
    while changed and n > 3:
        changed = False
        for k in range(n):
            km = k - 1 if k > 0 else n - 1
            kp = k + 1 if k + 1 < n else 0
            abx = p[k, 0] - p[km, 0]
            aby = p[k, 1] - p[km, 1]
            bcx = p[kp, 0] - p[k, 0]
            bcy = p[kp, 1] - p[k, 1]
            cr = abx * bcy - aby * bcx
            if abs(cr) <= tol * (math.hypot(abx, aby) + math.hypot(bcx, bcy)):
                for j in range(k, n - 1):
                    p[j, 0] = p[j + 1, 0]
                    p[j, 1] = p[j + 1, 1]
                n -= 1
                changed = True
                break
    return n


@kernel
def clip_clean_regions(vertices, region_ptr, region_idx, cell_region, xmax, ymax, tol, out_ptr, out_xy):
    """Voronoi regions of the cells, clipped to [0, xmax] x [0, ymax] (``np.clip``) and cleaned.

    Cell i is region ``cell_region[i]`` of the CSR ``region_ptr``/``region_idx`` into
    ``vertices``. Writes ``out_ptr`` (n+1,) and ``out_xy`` (at least as many rows as the
    regions' vertices); returns -1, or the first cell whose region is empty or unbounded.
    """
    mmax = 1
    for i in range(len(cell_region)):
        r = cell_region[i]
        mmax = max(mmax, region_ptr[r + 1] - region_ptr[r])
    p = np.empty((mmax, 2))
    out_ptr[0] = 0
    pos = 0
    for i in range(len(cell_region)):
        r = cell_region[i]
        lo = region_ptr[r]
        m = region_ptr[r + 1] - lo
        if m == 0:
            return i
        for k in range(m):
            v = region_idx[lo + k]
            if v < 0:
                return i
            x = vertices[v, 0]
            y = vertices[v, 1]
            x = x if x > 0.0 else 0.0
            y = y if y > 0.0 else 0.0
            p[k, 0] = x if x < xmax else xmax
            p[k, 1] = y if y < ymax else ymax
        m = _clean_one(p, m, tol)
        for k in range(m):
            out_xy[pos + k, 0] = p[k, 0]
            out_xy[pos + k, 1] = p[k, 1]
        pos += m
        out_ptr[i + 1] = pos
    return -1


def cells_convex(ptr: np.ndarray, xy: np.ndarray, tol: float = 0.0) -> np.ndarray:
    """`polygons.is_convex` of every cell, shape (n,) bool (vectorised numpy, same arithmetic)."""
    n = len(ptr) - 1
    counts = np.diff(ptr)
    owner = np.repeat(np.arange(n), counts)
    nxt = np.arange(len(xy)) + 1
    ends = ptr[1:][counts > 0] - 1
    nxt[ends] = ptr[:-1][counts > 0]
    d = xy[nxt] - xy
    e = d[nxt]
    cross = d[:, 0] * e[:, 1] - d[:, 1] * e[:, 0]
    convex = np.ones(n, dtype=bool)
    convex[owner[cross < -tol]] = False
    return convex
