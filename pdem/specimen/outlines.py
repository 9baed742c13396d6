"""Non-rectangular specimen outlines: disc, notched beam, convex polygon.

The rectangle is the plain `tessellation.voronoi` of the seeds (unchanged). Every other
outline is built from the Voronoi diagram of seeds inside it, clipped first to its bounding
box (the rectangle code) and then:

- ``disc`` and ``polygon`` (convex outlines): every cell and every shared edge is clipped by
  the half-planes of the outline's sides. A convex cell clipped by a convex outline stays
  convex; a seed inside the outline keeps a cell of positive area.
- ``notched-beam``: the rectangle minus the notch N = [xc - w/2, xc + w/2] x [0, depth] at
  mid-span from the bottom. A cell that overlaps N is cut into convex pieces (the parts
  left of, right of and above the notch, merged where their union is still convex); each
  piece is a block of its own, bonded to the other pieces of its cell and to its
  neighbours along the edges they share (found geometrically). A piece below MIN_PIECE of
  the mean cell area is merged into a neighbour when their union is convex; one that still
  stays below DROP_PIECE (a sliver where a Voronoi vertex falls next to a notch corner or
  wall) is dropped, so the blocks fill the outline minus the notch up to those slivers
  (typically none or one, < 1e-3 of the area), and no block is much smaller than the others.

Seeds: ``round(n * box area / outline area)`` seeds are drawn in the bounding box (the
job's sampler, so Poisson-disk spacing is kept) and those outside the outline dropped: the
block count is the requested one only approximately (docs/jobs.md).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from .assembly import Assembly
from .polygons import clean, clip_halfplane, convex_hull, is_convex, signed_area
from .seeds import spatial_order


def block_count(spec) -> int:
    """The block count a job's [specimen] asks for: from mean_block_size over the outline's
    area when it is given, else n_blocks."""
    if spec.mean_block_size > 0:
        if getattr(spec, "outline", "rectangle") != "rectangle":
            return max(2, int(round(outline_area(spec) / spec.mean_block_size ** 2)))
        return max(2, int(round(spec.width * spec.height / spec.mean_block_size ** 2)))
    return spec.n_blocks


def disc_points(diameter: float, segments: int) -> np.ndarray:
    """A regular polygon inscribed in the circle of ``diameter``, CCW, centred at (D/2, D/2)
    of its bounding box, with a flat edge at the bottom and one at the top (so that rigid
    platens at the bounding lines meet an edge, not a vertex; ``segments`` is even)."""
    r = 0.5 * diameter
    ang = -0.5 * math.pi + math.pi / segments + 2.0 * math.pi * np.arange(segments) / segments
    pts = np.column_stack([r * np.cos(ang), r * np.sin(ang)])
    return pts - pts.min(axis=0)


def outline_polygon(spec) -> np.ndarray | None:
    """The convex outline of a ``disc`` or ``polygon`` specimen (CCW, bounding box from the origin);
    None for rectangles and notched beams."""
    if spec.outline == "disc":
        return disc_points(spec.diameter if spec.diameter > 0 else spec.width, spec.outline_segments)
    if spec.outline == "polygon":
        p = np.array(spec.outline_points, dtype=float)
        if signed_area(p) < 0:
            p = p[::-1]
        return p
    return None


def outline_area(spec) -> float:
    poly = outline_polygon(spec)
    if poly is not None:
        return signed_area(poly)
    area = spec.width * spec.height
    if spec.outline == "notched-beam":
        area -= spec.notch_width * spec.notch_depth
    return area


def inside_convex(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Mask of points strictly inside a CCW convex polygon."""
    ok = np.ones(len(points), dtype=bool)
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        d = b - a
        ok &= d[0] * (points[:, 1] - a[1]) - d[1] * (points[:, 0] - a[0]) > 0
    return ok


def _clip_convex(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Polygon p clipped by every side of the CCW convex polygon ``poly``."""
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        d = b - a
        p = clip_halfplane(p, a, np.array([d[1], -d[0]]))  # outward normal of a CCW side
        if len(p) < 3:
            break
    return p


def _clip_segment(pq: np.ndarray, poly: np.ndarray) -> np.ndarray | None:
    p, q = pq[0].copy(), pq[1].copy()
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        n = np.array([b[1] - a[1], a[0] - b[0]])
        dp, dq = np.dot(p - a, n), np.dot(q - a, n)
        if dp > 0 and dq > 0:
            return None
        if dp > 0:
            p = p + dp / (dp - dq) * (q - p)
        elif dq > 0:
            q = q + dq / (dq - dp) * (p - q)
    return np.array([p, q])


def _area(p):
    return signed_area(p) if len(p) >= 3 else 0.0


def shared_edge(a: np.ndarray, b: np.ndarray, tol: float):
    """The longest segment on which the boundaries of convex polygons a and b coincide, or None."""
    best, best_len = None, tol * 1e3
    for i in range(len(a)):
        a0, a1 = a[i], a[(i + 1) % len(a)]
        d = a1 - a0
        la = math.hypot(*d)
        if la <= 0:
            continue
        d = d / la
        for j in range(len(b)):
            b0, b1 = b[j], b[(j + 1) % len(b)]
            off0 = d[0] * (b0[1] - a0[1]) - d[1] * (b0[0] - a0[0])
            off1 = d[0] * (b1[1] - a0[1]) - d[1] * (b1[0] - a0[0])
            if abs(off0) > tol or abs(off1) > tol:
                continue
            s0, s1 = np.dot(b0 - a0, d), np.dot(b1 - a0, d)
            lo, hi = max(0.0, min(s0, s1)), min(la, max(s0, s1))
            if hi - lo > best_len:
                best, best_len = np.array([a0 + lo * d, a0 + hi * d]), hi - lo
    return best


def _notch_pieces(c: np.ndarray, xl: float, xr: float, depth: float, tol_area: float) -> list:
    """Convex pieces of cell c minus the notch [xl, xr] x (-inf, depth]."""
    def cut(p, *planes):
        for a, n in planes:
            p = clip_halfplane(p, np.array(a, float), np.array(n, float))
            if len(p) < 3:
                return p
        return p
    left, right, below, above = ((xl, 0), (1, 0)), ((xr, 0), (-1, 0)), ((0, depth), (0, 1)), ((0, depth), (0, -1))
    mid = (((xl, 0), (-1, 0)), ((xr, 0), (1, 0)))
    options = [
        [cut(c, left, below), cut(c, right, below), cut(c, above)],  # beside the notch below its tip, then the top
        [cut(c, left), cut(c, right), cut(c, *mid, above)],  # left and right of the notch lines, then the middle
    ]
    best = None
    for pieces in options:
        pieces = [p for p in pieces if _area(p) > tol_area]
        top = pieces[-1] if pieces and len(pieces) > 0 else None
        merged = []
        for p in pieces[:-1]:
            if top is not None:
                hull = convex_hull(np.vstack([p, top]))
                if abs(_area(hull) - _area(p) - _area(top)) <= 1e-9 * _area(hull):
                    top = hull
                    continue
            merged.append(p)
        if top is not None:
            merged.append(top)
        key = (len(merged), -min(_area(p) for p in merged))
        if best is None or key < best[0]:
            best = (key, merged)
    return best[1]


MIN_PIECE = 0.2  # pieces of a notch-cut cell below this fraction of the mean cell area are merged
DROP_PIECE = 0.02  # and those still below this fraction (no convex merge: a sliver at a triple point) dropped


def _merge_small_pieces(polys: list, owner: list, min_area: float, tol: float):
    """Merge every piece smaller than ``min_area`` into a neighbour it shares an edge with, when
    their union is convex (the longest shared edge first); a piece that fits no neighbour stays."""
    polys, owner = list(polys), list(owner)
    while True:
        areas = [_area(p) for p in polys]
        small = [k for k in np.argsort(areas, kind="stable") if areas[k] < min_area]
        done = False
        for k in small:
            lo, hi = polys[k].min(axis=0) - tol, polys[k].max(axis=0) + tol
            options = []
            for j, q in enumerate(polys):
                if j == k or np.any(q.min(axis=0) > hi) or np.any(q.max(axis=0) < lo):
                    continue
                e = shared_edge(polys[k], q, tol)
                if e is not None:
                    options.append((-math.hypot(*(e[1] - e[0])), j))
            for _, j in sorted(options):
                hull = convex_hull(np.vstack([polys[k], polys[j]]))
                if abs(_area(hull) - areas[k] - areas[j]) <= 1e-9 * _area(hull):
                    polys[j] = hull
                    del polys[k], owner[k]
                    done = True
                    break
            if done:
                break
        if not done:
            return polys, owner


def _shared_edges(polys: list, tol: float):
    """(pairs, edges) of every two polygons whose boundaries share a segment."""
    from scipy.spatial import cKDTree
    cent = np.array([p.mean(axis=0) for p in polys])
    rad = np.array([np.hypot(*(p - c).T).max() for p, c in zip(polys, cent)])
    cand = cKDTree(cent).query_pairs(2.0 * float(rad.max()) + tol, output_type="ndarray")
    pairs, edges = [], []
    for a, b in sorted(map(tuple, cand)):
        if math.hypot(*(cent[a] - cent[b])) > rad[a] + rad[b] + tol:
            continue
        e = shared_edge(polys[a], polys[b], tol)
        if e is not None:
            pairs.append((a, b))
            edges.append(e)
    return pairs, edges


def outline_voronoi(spec, rng, sampler, box_voronoi) -> Assembly:
    """The Voronoi assembly of a disc, polygon or notched-beam outline (see the module doc)."""
    poly = outline_polygon(spec)
    if poly is not None:
        width, height = (float(v) for v in poly.max(axis=0) - poly.min(axis=0))
        origin = poly.min(axis=0)
        poly = poly - origin
    else:
        width, height, origin = spec.width, spec.height, np.zeros(2)
    n = block_count(spec)
    area = outline_area(spec)
    n_box = max(n, int(round(n * width * height / area)))
    seeds = sampler(n_box, width, height, rng)
    xl = 0.5 * (spec.width - spec.notch_width)
    xr = 0.5 * (spec.width + spec.notch_width)
    if poly is not None:
        seeds = seeds[inside_convex(seeds, poly)]
    else:
        in_notch = (seeds[:, 0] >= xl) & (seeds[:, 0] <= xr) & (seeds[:, 1] <= spec.notch_depth)
        seeds = seeds[~in_notch]
    if len(seeds) < 2:
        raise InputError(f"specimen: only {len(seeds)} seed(s) fall inside the {spec.outline} outline; "
                         "raise n_blocks")
    seeds = seeds[spatial_order(seeds, width, height)]
    box = box_voronoi(seeds, width, height)
    spacing = math.sqrt(area / len(seeds))
    tol = 1e-9 * spacing
    cells = [box.polygon(i) for i in range(box.n_cells)]
    if poly is not None:
        polys = [clean(_clip_convex(c, poly), tol) for c in cells]
        pairs, edges = [], []
        for (i, j), pq in zip(box.pairs, box.edges):
            s = _clip_segment(pq, poly)
            if s is not None and math.hypot(*(s[1] - s[0])) > 1e-6 * spacing:
                pairs.append((i, j))
                edges.append(s)
        piece_seeds = seeds
    else:
        tol_area = 1e-9 * spacing ** 2
        polys, owner = [], []
        for i, c in enumerate(cells):
            cx = c[:, 0]
            overlaps = cx.min() < xr - tol and cx.max() > xl + tol and c[:, 1].min() < spec.notch_depth - tol
            pieces = _notch_pieces(c, xl, xr, spec.notch_depth, tol_area) if overlaps else [c]
            for p in pieces:
                polys.append(clean(p, tol))
                owner.append(i)
        polys, owner = _merge_small_pieces(polys, owner, MIN_PIECE * area / len(cells), 1e-7 * spacing)
        keep = [k for k, p in enumerate(polys) if _area(p) >= DROP_PIECE * area / len(cells)]
        polys, owner = [polys[k] for k in keep], [owner[k] for k in keep]
        pairs, edges = _shared_edges(polys, 1e-7 * spacing)
        counts = np.bincount(owner, minlength=len(cells))
        piece_seeds = np.array([seeds[o] if counts[o] == 1 else p.mean(axis=0) for o, p in zip(owner, polys)])
    for k, p in enumerate(polys):
        if len(p) < 3 or not is_convex(p, 1e-12 * spacing ** 2):
            raise InputError(f"specimen: cell {k} of the {spec.outline} outline is degenerate or not convex")
    shift = lambda a: a + origin  # noqa: E731
    return Assembly.from_polygons([shift(p) for p in polys], np.array(pairs, dtype=np.int64).reshape(-1, 2),
                                  shift(np.array(edges).reshape(-1, 2, 2)), seeds=shift(piece_seeds),
                                  bounds=(float(origin[0]), float(origin[1]), float(origin[0] + width),
                                          float(origin[1] + height)))
