"""The Voronoi cells of some seeds of a rectangle, computed from the seeds around them only,
bit for bit the same on every rank that computes them (the tiled set-up, `pdem.run.setup`).

`voronoi_cells` (pdem/specimen/tessellation.py) clips the Voronoi diagram of all seeds, as
Qhull computes it. Here each rank holds the seeds of its tiles and a margin, and computes
the cells of some of them (``want``). Qhull's Delaunay triangulation gives the topology
only; each Voronoi vertex is the circumcentre of its Delaunay triangle, computed from the
triangle's three points taken in the order of their global keys, so a vertex, and every
cell built from it, has the same bits on every rank and rank count. A cell's vertices are
ordered counter-clockwise by their angle around the seed, from the smallest angle, then
clipped and cleaned as `voronoi_cells` does (`cells.clip_clean_regions`). The outline is
made exact, as there, by mirroring the seeds near each side and corner across it.

A cell is right only if all its Delaunay triangles are: `local_cells` checks that the
circumcircle of every triangle around a wanted seed lies where the caller knows all the
seeds (``known``), and raises otherwise. Exactly cocircular seeds (a probability-zero event
for random seeds) are triangulated as Qhull chooses; the cell is then the same up to the
round-off of the cleaning.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay

from .cells import clip_clean_regions

CODE_BITS = 4  # a point's key: gid << 4 | code, code a bit set of the sides it is mirrored across
LEFT, RIGHT, BOTTOM, TOP = 1, 2, 4, 8
_SIDES = (LEFT, RIGHT, BOTTOM, TOP)
_CODES = (LEFT, RIGHT, BOTTOM, TOP, LEFT | BOTTOM, LEFT | TOP, RIGHT | BOTTOM, RIGHT | TOP)


def copy_of(pts: np.ndarray, code: np.ndarray, width: float, height: float) -> np.ndarray:
    """The points ``pts`` mirrored across the sides of ``code`` (per point), as `mirrored` does."""
    x, y = pts[:, 0].copy(), pts[:, 1].copy()
    x = np.where(code & LEFT, -pts[:, 0], np.where(code & RIGHT, 2 * width - pts[:, 0], x))
    y = np.where(code & BOTTOM, -pts[:, 1], np.where(code & TOP, 2 * height - pts[:, 1], y))
    return np.column_stack([x, y])


def mirrored(pts: np.ndarray, gid: np.ndarray, width: float, height: float, band: float):
    """The seeds and their mirrors across the four sides and corners (those within ``band``
    of a side): (points (m, 2), keys (m,) int64)."""
    x, y = pts[:, 0], pts[:, 1]
    near = {LEFT: x < band, RIGHT: x > width - band, BOTTOM: y < band, TOP: y > height - band}
    out, keys = [pts], [gid << CODE_BITS]
    for code in _CODES:
        mask = np.ones(len(pts), dtype=bool)
        for side in _SIDES:
            if code & side:
                mask &= near[side]
        out.append(copy_of(pts[mask], np.full(int(mask.sum()), code), width, height))
        keys.append((gid[mask] << CODE_BITS) | code)
    return np.vstack(out), np.concatenate(keys).astype(np.int64)


def circumcentres(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Circumcentres (T, 2) and radii (T,) of triangles p (T, 3, 2), from their first point."""
    a = p[:, 0]
    bx, by = p[:, 1, 0] - a[:, 0], p[:, 1, 1] - a[:, 1]
    cx, cy = p[:, 2, 0] - a[:, 0], p[:, 2, 1] - a[:, 1]
    d = 2.0 * (bx * cy - by * cx)
    b2, c2 = bx * bx + by * by, cx * cx + cy * cy
    ux = (cy * b2 - by * c2) / d
    uy = (bx * c2 - cx * b2) / d
    return np.column_stack([a[:, 0] + ux, a[:, 1] + uy]), np.hypot(ux, uy)


def _on_sides(cc, tri, key, real_xy, real_gid, width, height):
    """Circumcentres of the triangles that hold a seed and its mirror, made canonical in place.

    Such a triangle's centre lies on the side the two are mirrored across (or, two sides
    apart, at the corner), and the seeds of a side make exactly cocircular quadruples (a
    seed, a neighbour and their mirrors), which Qhull may cut along either diagonal. The
    centre is computed from what both cuts share: the point of the side equidistant from
    the two seeds, each taken without its mirroring across that side, the lower gid first."""
    rows = np.nonzero((key[tri] & ((1 << CODE_BITS) - 1)).any(axis=1))[0]  # triangles with a mirror
    if len(rows) == 0:
        return
    sub = cc[rows]
    _on_sides_of(sub, key[tri[rows]], real_xy, real_gid, width, height)
    cc[rows] = sub


def _on_sides_of(cc, keys, real_xy, real_gid, width, height):
    """`_on_sides` of triangles whose points have the keys ``keys`` (T, 3)."""
    gid, code = keys >> CODE_BITS, keys & ((1 << CODE_BITS) - 1)
    done = np.zeros(len(keys), dtype=bool)
    for i, j, k in ((0, 1, 2), (0, 2, 1), (1, 2, 0)):
        same = gid[:, i] == gid[:, j]
        diff = code[:, i] ^ code[:, j]
        corner = same & ~done & np.isin(diff, (LEFT | BOTTOM, LEFT | TOP, RIGHT | BOTTOM, RIGHT | TOP))
        if corner.any():
            cc[corner, 0] = np.where(diff[corner] & LEFT, 0.0, width)
            cc[corner, 1] = np.where(diff[corner] & BOTTOM, 0.0, height)
            done |= corner
    for i, j, k in ((0, 1, 2), (0, 2, 1), (1, 2, 0)):
        same = gid[:, i] == gid[:, j]
        diff = code[:, i] ^ code[:, j]
        side = same & ~done & np.isin(diff, _SIDES)
        if not side.any():
            continue
        t = np.nonzero(side)[0]
        s = diff[t]
        ck = code[t, k]
        # of the pair, the copy on the same side of the line as the third point
        xi = np.where((code[t, i] & s) == (ck & s), i, j)
        cx = code[t, xi] & ~s
        cz = ck & ~s
        gx, gz = gid[t, i], gid[t, k]
        px = copy_of(real_xy[np.searchsorted(real_gid, gx)], cx, width, height)
        pz = copy_of(real_xy[np.searchsorted(real_gid, gz)], cz, width, height)
        low = gx < gz
        p1, p2 = np.where(low[:, None], px, pz), np.where(low[:, None], pz, px)
        vertical = (s == LEFT) | (s == RIGHT)  # the side x = level; else y = level
        level = np.where(s == LEFT, 0.0, np.where(s == RIGHT, width, np.where(s == BOTTOM, 0.0, height)))
        a1 = np.where(vertical, p1[:, 1], p1[:, 0])  # along the side
        n1 = np.where(vertical, p1[:, 0], p1[:, 1]) - level  # across it
        a2 = np.where(vertical, p2[:, 1], p2[:, 0])
        n2 = np.where(vertical, p2[:, 0], p2[:, 1]) - level
        along = ((a2 * a2 + n2 * n2) - (a1 * a1 + n1 * n1)) / (2.0 * (a2 - a1))
        cc[t, 0] = np.where(vertical, level, along)
        cc[t, 1] = np.where(vertical, along, level)
        done[t] = True


def local_cells(pts: np.ndarray, gid: np.ndarray, mine: np.ndarray, width: float, height: float, band: float,
                spacing: float, known):
    """The cells of seeds ``mine`` and of their neighbours, and the edges ``mine`` share.

    ``pts`` (m, 2), ``gid`` (m,): the seeds a rank holds, sorted by gid; ``mine``: indices
    into them; ``known(x, y)``: bool array, True where the caller holds every seed around
    (x, y) (the tiles it loaded, and the mirrors beyond the sides); ``band``: how far
    beyond a side the seeds are mirrored [m]; ``spacing``: the mean seed spacing [m].

    Returns (want, ptr, verts, pairs, edges): ``want`` the indices (into ``pts``, sorted)
    of the cells, the cells in CSR form (ptr (w+1,), verts), the shared edges with a seed
    of ``mine`` as pairs (k, 2) of indices into ``want``, i < j, and edges (k, 2, 2) (P, Q).
    """
    allp, key = mirrored(pts, gid, width, height, band)
    n_real = len(pts)
    tri = Delaunay(allp).simplices.astype(np.int32, copy=False)
    tri = np.take_along_axis(tri, np.argsort(key[tri], axis=1), axis=1)  # canonical order of the points
    cc, rad = circumcentres(allp[tri])
    _on_sides(cc, tri, key, pts, gid, float(width), float(height))
    is_mine = np.zeros(len(allp), dtype=bool)
    is_mine[mine] = True
    near = tri[is_mine[tri].any(axis=1)].ravel()
    want = np.unique(near[near < n_real])
    is_want = np.zeros(len(allp), dtype=bool)
    is_want[want] = True
    slot = -np.ones(len(allp), dtype=np.int32)
    slot[want] = np.arange(len(want), dtype=np.int32)

    # the triangles around every wanted seed, counter-clockwise by angle from the smallest
    flat = tri.ravel()
    sel = np.nonzero(is_want[flat])[0]
    v, t = flat[sel], (sel // 3).astype(np.int32)
    del sel
    used = np.unique(t)
    lo, hi = cc[used] - rad[used, None], cc[used] + rad[used, None]
    ok = known(lo[:, 0], lo[:, 1]) & known(lo[:, 0], hi[:, 1]) & known(hi[:, 0], lo[:, 1]) & known(hi[:, 0], hi[:, 1])
    if not ok.all():
        bad = used[np.nonzero(~ok)[0][0]]
        raise RuntimeError(f"tiled set-up: the circumcircle of a Delaunay triangle at ({cc[bad, 0]:.4g}, "
                           f"{cc[bad, 1]:.4g}) m reaches beyond the seeds this rank holds")
    ang = np.arctan2(cc[t, 1] - allp[v, 1], cc[t, 0] - allp[v, 0])
    order = np.lexsort((ang, slot[v]))
    region_idx = t[order].astype(np.int64)
    del ang, order
    region_ptr = np.zeros(len(want) + 1, dtype=np.int64)
    np.add.at(region_ptr, slot[v] + 1, 1)
    np.cumsum(region_ptr, out=region_ptr)
    ptr = np.empty(len(want) + 1, dtype=np.int64)
    verts = np.empty((len(region_idx), 2))
    bad = clip_clean_regions(cc, region_ptr, region_idx, np.arange(len(want), dtype=np.int64), float(width),
                             float(height), 1e-9 * spacing, ptr, verts)
    if bad >= 0:  # pragma: no cover - every wanted seed is surrounded by seeds or mirrors
        raise RuntimeError(f"tiled set-up: the Voronoi cell of block {int(gid[want[bad]])} is empty or unbounded")
    verts = verts[:ptr[-1]].copy()
    del region_idx, region_ptr, v, t, lo, hi, ok, used

    # shared edges: Delaunay edges between two seeds, one of them mine
    is_end = is_mine
    e = np.concatenate([tri[:, [0, 1, 2]], tri[:, [1, 2, 0]], tri[:, [0, 2, 1]]])  # (a, b, third), a < b by key
    keep = np.nonzero((e[:, 0] < n_real) & (e[:, 1] < n_real) & is_want[e[:, 0]] & is_want[e[:, 1]]
                      & (is_end[e[:, 0]] | is_end[e[:, 1]]))[0]
    a, b, c, et = e[keep, 0], e[keep, 1], e[keep, 2], (keep % len(tri)).astype(np.int32)
    del e, keep
    # a before b by key: the first two columns of a canonical triangle are in key order, the
    # third pair (0, 2) too; (1, 2) as well
    order = np.lexsort((b, a))
    a, b, c, et = a[order], b[order], c[order], et[order]
    first = np.nonzero((a[1:] == a[:-1]) & (b[1:] == b[:-1]))[0]
    if len(first) * 2 != len(a):  # pragma: no cover - both triangles of a wanted edge are there
        raise RuntimeError("tiled set-up: an edge between two held cells has not two triangles")
    i, j = first, first + 1
    pa, pb = allp[a[i]], allp[b[i]]
    side = ((pb[:, 0] - pa[:, 0]) * (allp[c[i], 1] - pa[:, 1])
            - (pb[:, 1] - pa[:, 1]) * (allp[c[i], 0] - pa[:, 0]))
    left = np.where(side > 0, et[i], et[j])  # the triangle on the left of a -> b first
    right = np.where(side > 0, et[j], et[i])
    pq = np.clip(np.stack([cc[left], cc[right]], axis=1), [0.0, 0.0], [width, height])
    long = np.hypot(pq[:, 1, 0] - pq[:, 0, 0], pq[:, 1, 1] - pq[:, 0, 1]) > 1e-6 * spacing
    pairs = np.stack([slot[a[i]], slot[b[i]]], axis=1)[long]
    return want, ptr, verts, pairs, pq[long]
