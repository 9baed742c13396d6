"""The defects a mesh check looks for between the cells it has snapped: overlaps, gaps between
facing edges, and cells too small for the time step (`pdem.specimen.check`).
"""

from __future__ import annotations

import math

import numpy as np

from .rings import box_pairs, cell_of, chunks, next_slot, padded, ring_areas, unique_sorted, unshared


MAX_DT_SHRINK = 1e3  # refuse a cell that would shrink the time step more than this


def opposite_neighbours(ptr, vid, npt):
    """Keys i * n + j (i < j, sorted) of the rings that share an edge run in opposite
    directions: two convex cells on the two sides of their common edge cannot overlap."""
    n = len(ptr) - 1
    nxt = vid[next_slot(ptr)]
    fwd = vid * npt + nxt
    order = np.argsort(fwd, kind="stable")
    sf = fwd[order]
    rev = nxt * npt + vid
    at = np.minimum(np.searchsorted(sf, rev), len(sf) - 1)
    hit = sf[at] == rev
    cell = cell_of(ptr)
    i, j = cell[hit], cell[order[at[hit]]]
    return unique_sorted(np.minimum(i, j) * n + np.maximum(i, j))


def overlaps(ptr, vid, local, cid, npt, snap, h, rep):
    """Refuse pairs of (convex) cells that overlap by more than snap: separating-axis depth,
    over the pairs whose bounding boxes overlap and that are not plain neighbours."""
    n = len(ptr) - 1
    if n < 2:
        return
    p = local[vid]
    lo = np.stack([np.minimum.reduceat(p[:, k], ptr[:-1]) for k in (0, 1)], axis=1) + snap
    hi = np.stack([np.maximum.reduceat(p[:, k], ptr[:-1]) for k in (0, 1)], axis=1) - snap
    pairs = box_pairs(lo, hi)
    if len(pairs):
        plain = opposite_neighbours(ptr, vid, npt)
        key = pairs[:, 0] * n + pairs[:, 1]
        at = np.minimum(np.searchsorted(plain, key), max(len(plain) - 1, 0))
        pairs = pairs[~((plain[at] == key) if len(plain) else np.zeros(len(key), dtype=bool))]
    if len(pairs) == 0:
        return
    e = p[next_slot(ptr)] - p
    nrm = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.hypot(*e.T)[:, None]  # outward (CCW)
    off = np.einsum("ij,ij->i", nrm, p)
    counts = np.diff(ptr)
    size = np.maximum(counts[pairs[:, 0]], counts[pairs[:, 1]])
    depth = np.empty(len(pairs))
    for chunk in chunks(np.arange(len(pairs)), size, lambda m: 2 * m * m):
        m = int(size[chunk].max())
        seps = []
        for a, b in ((0, 1), (1, 0)):
            ia, ib = padded(ptr, pairs[chunk, a], m), padded(ptr, pairs[chunk, b], m)
            s = np.einsum("pkd,pld->pkl", nrm[ia], p[ib]) - off[ia][:, :, None]
            seps.append(s.min(axis=2).max(axis=1))
        depth[chunk] = -np.maximum(seps[0], seps[1])
    for k in np.nonzero(depth > snap)[0]:
        i, j = sorted((int(cid[pairs[k, 0]]), int(cid[pairs[k, 1]])), key=lambda c: rep.ids[c])
        rep.refuse("overlapping pairs", i, f"cells {rep.ids[i]} and {rep.ids[j]} overlap (by {depth[k]:.3g}, "
                   f"{depth[k] / h:.2g} of the block size)")


def gaps(ptr, vid, local, cid, npt, snap, tol, gap, rep):
    """Refuse facing edges of two cells that nearly coincide (gap between snap and gap * h)
    but share no points: a mesh whose neighbours were meant to touch."""
    free = np.nonzero(unshared(ptr, vid, npt))[0]
    if len(free) < 2:
        return
    cell = cell_of(ptr)[free]
    size = np.sqrt(np.maximum(ring_areas(ptr, vid, local), 0.0))[cell]
    pa, pb = local[vid[free]], local[vid[next_slot(ptr)[free]]]
    reach = (gap * size)[:, None]
    pairs = box_pairs(np.minimum(pa, pb) - reach, np.maximum(pa, pb) + reach)
    pairs = pairs[cell[pairs[:, 0]] != cell[pairs[:, 1]]]
    if len(pairs) == 0:
        return
    e, f = pairs[:, 0], pairs[:, 1]
    le, lf = np.hypot(*(pb - pa)[e].T), np.hypot(*(pb - pa)[f].T)
    u = (pb - pa)[e] / le[:, None]
    uf = (pb - pa)[f] / lf[:, None]
    facing = np.einsum("ij,ij->i", u, uf) < -0.98  # anti-parallel: both rings are CCW
    nrm = np.stack([u[:, 1], -u[:, 0]], axis=1)  # outward normal of edge e
    t0, t1 = [np.einsum("ij,ij->i", q - pa[e], u) for q in (pa[f], pb[f])]
    s0, s1 = [np.einsum("ij,ij->i", q - pa[e], nrm) for q in (pa[f], pb[f])]
    lo_t, hi_t = np.maximum(np.minimum(t0, t1), 0.0), np.minimum(np.maximum(t0, t1), le)
    overlap = hi_t - lo_t
    with np.errstate(invalid="ignore", divide="ignore"):
        slope = (s1 - s0) / (t1 - t0)
        d_lo, d_hi = s0 + slope * (lo_t - t0), s0 + slope * (hi_t - t0)
    far, near = np.maximum(d_lo, d_hi), np.minimum(d_lo, d_hi)
    limit = gap * np.minimum(size[e], size[f])
    bad = (facing & (overlap > np.maximum(snap, 0.1 * np.minimum(le, lf))) & (near > -snap) & (far > snap)
           & (far <= limit))
    if not bad.any():
        return
    ci, cj = cid[cell[e[bad]]], cid[cell[f[bad]]]
    width, block = far[bad], np.minimum(size[e], size[f])[bad]
    a = np.minimum(rep.ids[ci], rep.ids[cj])
    b = np.maximum(rep.ids[ci], rep.ids[cj])
    order = np.lexsort((-width, b, a))
    first = order[np.r_[True, (a[order][1:] != a[order][:-1]) | (b[order][1:] != b[order][:-1])]]
    for k in first:
        c = ci[k] if rep.ids[ci[k]] == a[k] else cj[k]
        rep.refuse("gaps", c, f"cells {a[k]} and {b[k]} nearly share an edge but leave a gap of {width[k]:.3g} "
                   f"({width[k] / block[k]:.2g} of the block size; snapped only below {tol:g}, and a free surface from "
                   f"{gap:g}): close it in the mesh, or open it wider if the cells are meant to be apart")


def small_cells(ptr, vid, local, cid, small, rep):
    """Warn about (or refuse) cells small or thin enough to shorten the stable time step.

    The step of a block scales with its mass over its spring stiffness, m / k ~ A / (P / r)
    ~ r^2 with r = 2 A / P (the in-radius of a regular cell), so a cell shortens it by about
    median(r) / r.
    """
    if len(cid) == 0:
        return
    area = ring_areas(ptr, vid, local)
    e = local[vid[next_slot(ptr)]] - local[vid]
    perim = np.bincount(cell_of(ptr), np.hypot(*e.T), minlength=len(area))
    r = 2.0 * area / perim
    shrink = np.median(r) / r
    ratio = area / np.median(area)
    refused = shrink > MAX_DT_SHRINK
    for i in np.nonzero(refused)[0]:
        rep.refuse("cells too small for the time step", cid[i],
                   f"{rep.cell(cid[i])} is too small for the time step (area {ratio[i]:.2g} of the median; the "
                   f"stable time step would shrink about {shrink[i]:.3g}x): merge it into a neighbour")
    warn = np.nonzero(~refused & ((ratio < small) | (shrink > 1.0 / math.sqrt(small))))[0]
    if len(warn):
        worst = warn[np.argsort(-shrink[warn], kind="stable")][:5]
        listed = ", ".join(f"{rep.cell(cid[i])} (area {ratio[i]:.2g} of the median, about {shrink[i]:.3g}x)"
                           for i in worst)
        more = f" and {len(warn) - len(worst)} more" if len(warn) > len(worst) else ""
        rep.warn(f"{len(warn)} cells are small or thin and shorten the stable time step by the factor shown: "
                 f"{listed}{more}")
