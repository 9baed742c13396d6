"""Tessellations of a rectangular outline into convex cells.

`voronoi` clips the Voronoi diagram of the seeds to the rectangle exactly by mirroring
the seeds near each side (and corner) across it; `delaunay_dual` builds the paper's cells
by joining the centroids of the Delaunay triangles around each seed (boundary seeds are
added along the outline so that the cells fill it; boundary edges are straight). Both
return an `Assembly` (cells in CSR form and the shared edge of every neighbouring pair).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from scipy.spatial import Delaunay, Voronoi

from ..errors import InputError
from .assembly import Assembly
from .cells import cells_convex, clip_clean_regions
from .polygons import clean, convex_hull, is_convex, signed_area


def _mirrors(seeds: np.ndarray, width: float, height: float, band: float):
    """Seeds mirrored across the four sides and the four corners (only those within band)."""
    x, y = seeds[:, 0], seeds[:, 1]
    out = []
    near_l, near_r = x < band, x > width - band
    near_b, near_t = y < band, y > height - band
    for mask, fx, fy in ((near_l, lambda v: -v, None), (near_r, lambda v: 2 * width - v, None),
                         (near_b, None, lambda v: -v), (near_t, None, lambda v: 2 * height - v)):
        p = seeds[mask].copy()
        if fx:
            p[:, 0] = fx(p[:, 0])
        if fy:
            p[:, 1] = fy(p[:, 1])
        out.append(p)
    for mx, my, fx, fy in ((near_l, near_b, -1, -1), (near_l, near_t, -1, 1), (near_r, near_b, 1, -1),
                           (near_r, near_t, 1, 1)):
        p = seeds[mx & my].copy()
        p[:, 0] = -p[:, 0] if fx < 0 else 2 * width - p[:, 0]
        p[:, 1] = -p[:, 1] if fy < 0 else 2 * height - p[:, 1]
        out.append(p)
    return np.vstack(out)


def voronoi_cells(seeds: np.ndarray, width: float, height: float):
    """The Voronoi cells of the seeds clipped to [0, width] x [0, height], in CSR form.

    Returns (vert_ptr (n+1,), verts (m, 2), pairs (k, 2) i < j, edges (k, 2, 2)), pairs in
    Qhull's ridge order.
    """
    n = len(seeds)
    spacing = math.sqrt(width * height / n)
    band = min(6.0 * spacing, max(width, height))
    pts = np.vstack([seeds, _mirrors(seeds, width, height, band)])
    vor = Voronoi(pts)
    tol = 1e-9 * spacing
    regions = vor.regions
    region_ptr = np.zeros(len(regions) + 1, dtype=np.int64)
    np.cumsum(np.fromiter(map(len, regions), dtype=np.int64, count=len(regions)), out=region_ptr[1:])
    region_idx = np.fromiter(itertools.chain.from_iterable(regions), dtype=np.int64, count=int(region_ptr[-1]))
    cell_region = np.ascontiguousarray(vor.point_region[:n], dtype=np.int64)
    ptr = np.empty(n + 1, dtype=np.int64)
    verts = np.empty((int(np.diff(region_ptr)[cell_region].sum()), 2))
    bad = clip_clean_regions(vor.vertices, region_ptr, region_idx, cell_region, float(width), float(height), tol,
                             ptr, verts)
    if bad >= 0:
        raise InputError(f"specimen: Voronoi cell of seed {bad} is unbounded (seed outside the outline?)")
    verts = verts[:ptr[-1]].copy()
    # shared edges: ridges between two seeds with both ends finite, clipped, not vanishing
    ab = vor.ridge_points.astype(np.int64)
    rv = np.array(vor.ridge_vertices, dtype=np.int64).reshape(-1, 2)
    ok = (ab[:, 0] < n) & (ab[:, 1] < n) & (rv[:, 0] != -1) & (rv[:, 1] != -1)
    pq = np.clip(vor.vertices[rv[ok]], [0.0, 0.0], [width, height])
    keep = np.hypot(pq[:, 1, 0] - pq[:, 0, 0], pq[:, 1, 1] - pq[:, 0, 1]) > 1e-6 * spacing
    pairs = np.sort(ab[ok][keep], axis=1)
    return ptr, verts, pairs, pq[keep].reshape(-1, 2, 2)


def voronoi(seeds: np.ndarray, width: float, height: float) -> Assembly:
    ptr, verts, pairs, edges = voronoi_cells(seeds, width, height)
    return Assembly.from_csr(ptr, verts, pairs, edges, seeds=seeds, bounds=(0.0, 0.0, width, height))


def _boundary_points(width: float, height: float, spacing: float) -> np.ndarray:
    pts = []
    nx = max(1, int(round(width / spacing)))
    ny = max(1, int(round(height / spacing)))
    for k in range(nx):
        pts.append((k * width / nx, 0.0))
        pts.append(((k + 1) * width / nx, height))
    for k in range(ny):
        pts.append((width, k * height / ny))
        pts.append((0.0, (k + 1) * height / ny))
    return np.array(pts)


def delaunay_dual(seeds: np.ndarray, width: float, height: float, spacing: float | None = None) -> Assembly:
    """Cells joining the centroids of the Delaunay triangles around each point.

    Points are spaced along the outline at ``spacing`` (default: the mean seed spacing) and
    get cells of their own, so the cells fill the rectangle.
    """
    if spacing is None:
        spacing = math.sqrt(width * height / len(seeds))
    boundary = _boundary_points(width, height, spacing)
    pts = np.vstack([seeds, boundary])
    n = len(pts)
    tri = Delaunay(pts)
    simp = tri.simplices
    cent = pts[simp].mean(axis=1)
    tol = 1e-9 * spacing
    on_boundary = ((np.abs(pts[:, 0]) < tol) | (np.abs(pts[:, 0] - width) < tol)
                   | (np.abs(pts[:, 1]) < tol) | (np.abs(pts[:, 1] - height) < tol))
    # triangles around every point, and the (one or two) triangles of every edge
    around = [[] for _ in range(n)]
    edge_tris: dict[tuple[int, int], list[int]] = {}
    for t, (a, b, c) in enumerate(simp):
        for v in (a, b, c):
            around[v].append(t)
        for u, v in ((a, b), (b, c), (c, a)):
            edge_tris.setdefault((min(u, v), max(u, v)), []).append(t)
    hull_mids = [[] for _ in range(n)]
    for (u, w), ts in edge_tris.items():
        if len(ts) == 1:
            hull_mids[u].append(0.5 * (pts[u] + pts[w]))
            hull_mids[w].append(0.5 * (pts[u] + pts[w]))
    polys = []
    for v in range(n):
        ring = [cent[t] for t in around[v]]
        if on_boundary[v]:
            ring += hull_mids[v]
            ring.append(pts[v])
        ring = np.array(ring)
        ang = np.arctan2(ring[:, 1] - pts[v, 1], ring[:, 0] - pts[v, 0])
        if on_boundary[v]:
            # the point itself sits on the outline: order the others around it and close at v
            others = ring[:-1]
            mid = others.mean(axis=0) - pts[v]
            ref = math.atan2(mid[1], mid[0])
            a = np.mod(np.arctan2(others[:, 1] - pts[v, 1], others[:, 0] - pts[v, 0]) - ref + math.pi,
                       2 * math.pi)
            poly = np.vstack([others[np.argsort(a)], pts[v][None, :]])
        else:
            poly = ring[np.argsort(ang)]
        poly = clean(poly, tol)
        if signed_area(poly) <= 0:
            raise InputError(f"specimen: delaunay-dual cell {v} is degenerate")
        polys.append(poly)
    pairs, edges = [], []
    for (u, w), ts in edge_tris.items():
        if len(ts) == 2:
            pq = np.array([cent[ts[0]], cent[ts[1]]])
        else:
            pq = np.array([cent[ts[0]], 0.5 * (pts[u] + pts[w])])
        pairs.append((u, w))
        edges.append(pq)
    asm = Assembly.from_polygons(polys, np.array(pairs, dtype=np.int64), np.array(edges), seeds=pts,
                                 bounds=(0.0, 0.0, width, height))
    return asm


def contact_shape(poly: np.ndarray) -> np.ndarray:
    """The convex polygon used for contact: the cell itself, or its hull when not convex."""
    return poly if is_convex(poly, 1e-12) else convex_hull(poly)



def contact_shapes(vert_ptr: np.ndarray, verts: np.ndarray, centroid: np.ndarray):
    """`contact_shape` of every cell less its centroid, in CSR form: (shape_ptr (n+1,), shape_xy (m, 2)) [m]."""
    counts = np.diff(vert_ptr)
    rel = verts - np.repeat(centroid, counts, axis=0)
    convex = cells_convex(vert_ptr, verts, 1e-12)
    if convex.all():
        return vert_ptr.copy(), rel
    pieces, start = [], 0
    counts = counts.copy()
    for i in np.nonzero(~convex)[0]:  # rare: a cell made non-convex by round-off
        pieces.append(rel[vert_ptr[start]:vert_ptr[i]])
        hull = (convex_hull(verts[vert_ptr[i]:vert_ptr[i + 1]]) - centroid[i]).reshape(-1, 2)
        pieces.append(hull)
        counts[i] = len(hull)
        start = i + 1
    pieces.append(rel[vert_ptr[start]:])
    ptr = np.zeros(len(counts) + 1, dtype=np.int64)
    np.cumsum(counts, out=ptr[1:])
    return ptr, np.vstack(pieces)

TESSELLATIONS = {"voronoi": voronoi, "delaunay-dual": delaunay_dual}
