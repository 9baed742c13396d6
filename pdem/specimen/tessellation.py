"""Tessellations of a rectangular outline into convex cells.

`voronoi` clips the Voronoi diagram of the seeds to the rectangle exactly by mirroring
the seeds near each side (and corner) across it; `delaunay_dual` builds the paper's cells
by joining the centroids of the Delaunay triangles around each seed (boundary seeds are
added along the outline so that the cells fill it; boundary edges are straight). Both
return an `Assembly` (cells in CSR form and the shared edge of every neighbouring pair).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import Delaunay, Voronoi

from ..errors import InputError
from .assembly import Assembly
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


def voronoi(seeds: np.ndarray, width: float, height: float) -> Assembly:
    n = len(seeds)
    spacing = math.sqrt(width * height / n)
    band = min(6.0 * spacing, max(width, height))
    pts = np.vstack([seeds, _mirrors(seeds, width, height, band)])
    vor = Voronoi(pts)
    tol = 1e-9 * spacing
    polys = []
    for i in range(n):
        region = vor.regions[vor.point_region[i]]
        if -1 in region or not region:
            raise InputError(f"specimen: Voronoi cell of seed {i} is unbounded (seed outside the outline?)")
        p = vor.vertices[region]
        p = np.clip(p, [0.0, 0.0], [width, height])
        polys.append(clean(p, tol))
    pairs, edges = [], []
    for (a, b), rv in zip(vor.ridge_points, vor.ridge_vertices):
        if a < n and b < n and -1 not in rv:
            pq = np.clip(vor.vertices[rv], [0.0, 0.0], [width, height])
            if np.hypot(*(pq[1] - pq[0])) > 1e-6 * spacing:
                i, j = (a, b) if a < b else (b, a)
                pairs.append((i, j))
                edges.append(pq)
    return Assembly.from_polygons(polys, np.array(pairs, dtype=np.int64).reshape(-1, 2),
                                  np.array(edges).reshape(-1, 2, 2), seeds=seeds,
                                  bounds=(0.0, 0.0, width, height))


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


TESSELLATIONS = {"voronoi": voronoi, "delaunay-dual": delaunay_dual}
