"""Checks and repairs of imported polygon assemblies (meshes made by other tools).

`check_and_repair` takes the cells of a mesh as vertex rings and returns them fit to be
blocks: counter-clockwise, convex, with neighbours sharing their common points exactly.
What can be repaired without moving the geometry by more than a tolerance is repaired
with a warning; everything else is refused at once, one line per problem naming the file,
the cell and what is wrong (see docs/meshes.md for the full list). All lengths are
relative to the block size h = sqrt(median cell area); everything is vectorised over the
flat (CSR) vertex arrays, so a mesh of 10^5 cells is checked in about a second.

Repaired (warning): clockwise cells (reversed); repeated consecutive vertices (dropped);
points of different cells closer than ``tol`` h (merged); a cell's corner lying within
``tol`` h of another cell's edge (the edge is split there: a hanging node); vertices on a
straight line between their neighbours that no other cell uses (dropped); small cells
(warned with the factor by which they shorten the stable time step).

Refused: non-finite coordinates; fewer than 3 distinct vertices or zero area; a cell that
crosses, touches or folds back on itself; a non-convex cell; more than MAX_VERTICES
vertices; overlapping cells; facing edges of two cells with a gap wider than ``tol`` h
but narrower than ``gap`` h; a cell so small that the time step would shrink more than
MAX_DT_SHRINK times.

The repairs are in `repair.py`, the helpers over the flat rings in `rings.py`; this module
owns the order of the steps, the refusals and the report.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from ..errors import InputError
from .defects import gaps, overlaps, small_cells
from .repair import drop_collinear, snap_points, split_at_hanging_nodes
from .rings import (cell_of, chunks, components, keep_cells, keep_slots, next_slot, padded,
                    prev_slot, ring_areas, ring_members, unique_rows, unique_sorted)

SNAP_TOL = 1e-4  # points / edges closer than this (x h) are made to coincide
GAP_TOL = 1e-2  # facing edges closer than this (x h) but not touching are a mesh error
SMALL_AREA = 1e-3  # cells below this fraction of the median area are warned about
MAX_VERTICES = 32  # an overlap polygon of two blocks must fit kernels.geometry.MAXV = 64
MAX_LINES = 20  # lines printed per kind of problem; the rest are counted


class MeshWarning(UserWarning):
    """An imported mesh was repaired, or has cells that make the run slow."""

# ----------------------------------------------------------------------------- report

class _Report:
    def __init__(self, source, ids):
        self.source, self.ids = source, ids
        self.origin = np.zeros(2)  # world coordinates of the local origin, for printing
        self.errors: dict[str, list] = {}
        self.warnings: list[str] = []

    def cell(self, c):
        return f"cell {self.ids[c]}"

    def refuse(self, kind, c, text):
        """One problem of ``kind``; ``c`` orders the lines (the cell, or the first cell)."""
        self.errors.setdefault(kind, []).append((int(self.ids[c]), f"{self.source}: {text}"))

    def warn(self, text):
        self.warnings.append(f"{self.source}: {text}")

    def lines(self):
        """The problems in cell order, at most MAX_LINES of each kind (the rest counted)."""
        kept, more = [], []
        for kind, items in self.errors.items():
            items.sort(key=lambda t: t[0])
            kept += items[:MAX_LINES]
            if len(items) > MAX_LINES:
                more.append(f"{self.source}: ... and {len(items) - MAX_LINES} more {kind}")
        return [t[1] for t in sorted(kept, key=lambda t: t[0])] + more


def _xy(p):
    return f"({p[0]:.6g}, {p[1]:.6g})"


# ----------------------------------------------------------------------------- the checks

def check_and_repair(polygons, source="<mesh>", tol=SNAP_TOL, gap=GAP_TOL, small=SMALL_AREA, ids=None):
    """Check the cells of an imported assembly; repair what is safe, refuse the rest.

    Parameters
    ----------
    polygons : sequence of (m_i, 2) arrays, the vertex rings of the cells [m], any orientation
    source : name of the file, for the messages
    tol : snap tolerance, relative to the block size h = sqrt(median cell area)
    gap : facing edges closer than gap * h (and farther than tol * h) are refused
    small : cells below this fraction of the median area are warned about
    ids : (n,) the cell ids to print (default 0 .. n-1)

    Returns
    -------
    rings : list of (m_i, 2) arrays, counter-clockwise and convex; points shared by
        neighbours are bitwise equal. A vertex where a neighbour's corner meets the middle of
        an edge is kept (a straight angle): it is where the shared edge ends.
    warnings : list of one-line messages, one per kind of repair

    Raises
    ------
    InputError with one line per problem when any cell is refused.
    """
    n = len(polygons)
    rep = _Report(source, np.arange(n) if ids is None else np.asarray(ids))
    counts = np.array([len(p) for p in polygons], dtype=np.int64)
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts, out=ptr[1:])
    xy = np.concatenate(polygons).astype(float).reshape(-1, 2) if ptr[-1] else np.zeros((0, 2))
    cid = np.arange(n)  # original index of each ring still in play

    # coordinates: finite, and at least three vertices
    bad = np.bincount(cell_of(ptr), ~np.all(np.isfinite(xy), axis=1), minlength=n) > 0
    for c in np.nonzero(bad)[0]:
        rep.refuse("cells with non-finite coordinates", c, f"{rep.cell(c)} has a non-finite vertex coordinate")
    few = (counts < 3) & ~bad
    for c in np.nonzero(few)[0]:
        rep.refuse("degenerate cells", c, f"{rep.cell(c)} is degenerate (fewer than 3 vertices)")
    ptr, vid = keep_cells(ptr, np.arange(len(xy)), ~(bad | few))
    cid = cid[~(bad | few)]
    xy = xy[vid]
    vid = np.arange(len(xy))
    if len(cid) == 0:
        raise InputError(rep.lines() or [f"{source}: the mesh has no cells"])

    # scales: the block size h, the snap tolerance, the level of round-off
    lo_all = xy.min(axis=0)
    rep.origin = lo_all
    extent = float((xy.max(axis=0) - lo_all).max())
    med = float(np.median(np.abs(ring_areas(ptr, vid, xy - lo_all))))
    h = math.sqrt(med) if med > 0 else (extent / math.sqrt(len(cid)) or 1.0)
    snap = tol * h
    noise = min(1e-9 * (extent or h), 0.1 * snap)

    # points: exact duplicates and round-off twins become one point (silently, as a
    # polygon soup written cell by cell has every shared point once per cell)
    pts, vid = unique_rows(xy)
    from scipy.spatial import cKDTree
    twins = cKDTree(pts - lo_all).query_pairs(noise, output_type="ndarray")
    if len(twins):
        vid = components(len(pts), twins)[vid]
    npt = len(pts)
    local = pts - lo_all  # the geometric tests work near the origin

    # repeated consecutive vertices
    dup = vid == vid[next_slot(ptr)]
    if dup.any():
        ncell = len(unique_sorted(cell_of(ptr)[dup]))
        rep.warn(f"removed {int(dup.sum())} repeated consecutive vertices in {ncell} cells")
        ptr, vid = keep_slots(ptr, vid, ~dup)
    ptr, vid = snap_points(ptr, vid, pts, local, npt, snap, tol, h, rep)

    few = np.diff(ptr) < 3
    for c in np.nonzero(few)[0]:
        rep.refuse("degenerate cells", cid[c], f"{rep.cell(cid[c])} is degenerate (fewer than 3 distinct vertices)")
    ptr, vid = keep_cells(ptr, vid, ~few)
    cid = cid[~few]

    # orientation
    area = ring_areas(ptr, vid, local)
    cw = area < 0
    if cw.any():
        cell = cell_of(ptr)
        slot = np.arange(len(vid))
        flip = cw[cell]
        slot[flip] = (ptr[:-1] + ptr[1:] - 1)[cell[flip]] - slot[flip]
        vid = vid[slot]
        rep.warn(f"{int(cw.sum())} of {n} cells were clockwise; their vertices were reordered "
                 "counter-clockwise")

    ptr, vid = split_at_hanging_nodes(ptr, vid, pts, local, npt, snap, tol, rep)
    ptr, vid = drop_collinear(ptr, vid, local, npt, snap, rep)

    keep = _classify(ptr, vid, local, cid, snap, h, rep)
    ptr, vid = keep_cells(ptr, vid, keep)
    cid = cid[keep]

    overlaps(ptr, vid, local, cid, npt, snap, h, rep)
    gaps(ptr, vid, local, cid, npt, snap, tol, gap, rep)
    small_cells(ptr, vid, local, cid, small, rep)

    if rep.errors:
        raise InputError(rep.lines())
    xy = pts[vid]
    return [xy[a:b] for a, b in itertools.pairwise(ptr)], rep.warnings

def _crossings(ptr, vid, local, cells, snap):
    """For rings ``cells``: {cell: (edge k, edge l, point, strict)} of the first pair of
    non-adjacent edges that cross (strict: each passes the other by more than snap) or touch."""
    out = {}
    m = int(np.diff(ptr)[cells].max())
    idx = padded(ptr, cells, m)
    nxt = next_slot(ptr)
    p, q = local[vid[idx]], local[vid[nxt[idx]]]  # (k, m, 2) edge ends
    cnt = np.diff(ptr)[cells]
    k, l = np.triu_indices(m, 2)
    valid = (l[None, :] < cnt[:, None]) & ~((k[None, :] == 0) & (l[None, :] == cnt[:, None] - 1))

    def orient(a, b, c):
        return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])

    a, b, c, d = p[:, k], q[:, k], p[:, l], q[:, l]
    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    lab, lcd = np.hypot(*np.moveaxis(b - a, -1, 0)), np.hypot(*np.moveaxis(d - c, -1, 0))
    touch = valid & (o1 * o2 <= 0) & (o3 * o4 <= 0)
    boxes_meet = (np.minimum(np.maximum(a, b), np.maximum(c, d))
                  >= np.maximum(np.minimum(a, b), np.minimum(c, d))).all(axis=-1)
    touch &= boxes_meet | ~((o1 == 0) & (o2 == 0))  # collinear edges touch only where they overlap
    strict = (touch & (np.minimum(np.abs(o1), np.abs(o2)) > snap * lab)
              & (np.minimum(np.abs(o3), np.abs(o4)) > snap * lcd))
    for r in np.nonzero(touch.any(axis=1))[0]:
        j = int(np.argmax(strict[r])) if strict[r].any() else int(np.argmax(touch[r]))
        den = o1[r, j] - o2[r, j]
        s = o1[r, j] / den if den != 0 else 0.0
        out[int(cells[r])] = (int(k[j]), int(l[j]), c[r, j] + s * (d[r, j] - c[r, j]), bool(strict[r, j]))
    return out


def _classify(ptr, vid, local, cid, snap, h, rep):
    """Refuse degenerate, self-intersecting, non-convex and too-many-vertex cells."""
    prv, nxt = prev_slot(ptr), next_slot(ptr)
    a, b, c = local[vid[prv]], local[vid], local[vid[nxt]]
    e1, e2 = b - a, c - b
    cross = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    dot = np.einsum("ij,ij->i", e1, e2)
    l1, l2 = np.hypot(*e1.T), np.hypot(*e2.T)
    chord = np.hypot(*(c - a).T)
    # a spike thinner than snap (a merely short edge, below snap, is no spike)
    fold = (dot < 0) & (np.abs(cross) <= snap * np.maximum(l1, l2)) & (np.minimum(l1, l2) > snap)
    depth = np.where(fold, 0.0, -cross / np.maximum(chord, 1e-300))
    reflex = ~fold & (depth > snap)
    cell = cell_of(ptr)
    n = len(ptr) - 1
    turning = np.bincount(cell, np.arctan2(cross, dot), minlength=n)
    area = ring_areas(ptr, vid, local)
    counts = np.diff(ptr)
    repeated = np.bincount(ring_members(ptr, vid, len(local)) // len(local), minlength=n) < counts
    has_fold = np.bincount(cell, fold, minlength=n) > 0
    has_reflex = np.bincount(cell, reflex, minlength=n) > 0
    winding = np.abs(turning - 2 * np.pi) > 1e-6
    perim = np.bincount(cell, l2, minlength=n)
    tiny = 2.0 * area <= snap * perim  # no area, or thinner than snap
    suspect = np.nonzero(tiny | has_fold | has_reflex | winding | repeated)[0]
    crossing = {}
    for chunk in chunks(suspect, counts[suspect], lambda m: m * m):
        crossing.update(_crossings(ptr, vid, local, chunk, snap))
    keep = np.ones(n, dtype=bool)
    keep[suspect] = False
    for i in suspect:
        name, ring = rep.cell(cid[i]), slice(ptr[i], ptr[i + 1])
        k, l, x, strict = crossing.get(i, (0, 0, None, False))
        if strict:
            rep.refuse("self-intersecting cells", cid[i],
                       f"{name} intersects itself (its edges {k} and {l} cross at {_xy(x + rep.origin)})")
        elif tiny[i]:
            rep.refuse("degenerate cells", cid[i], f"{name} is degenerate (area {area[i]:.3g}: its vertices lie "
                       "on one line, within the snap tolerance)")
        elif repeated[i]:
            u, cnt = np.unique(vid[ring], return_counts=True)
            rep.refuse("self-intersecting cells", cid[i],
                       f"{name} touches itself at {_xy(local[u[cnt > 1][0]] + rep.origin)} (a vertex used twice)")
        elif has_fold[i]:
            j = ptr[i] + int(np.argmax(fold[ring]))
            rep.refuse("self-intersecting cells", cid[i],
                       f"{name} folds back on itself at {_xy(local[vid[j]] + rep.origin)}")
        elif x is not None:
            rep.refuse("self-intersecting cells", cid[i],
                       f"{name} touches itself (its edges {k} and {l} meet at {_xy(x + rep.origin)})")
        elif has_reflex[i]:
            j = ptr[i] + int(np.argmax(np.where(reflex[ring], depth[ring], -np.inf)))
            rep.refuse("non-convex cells", cid[i],
                       f"{name} is not convex (reflex vertex at {_xy(local[vid[j]] + rep.origin)}, "
                       f"{depth[j] / h:.2g} of the block size inside the line of its neighbours): pdem's blocks "
                       "are convex; split it into convex cells in the mesh")
        else:  # only the winding is wrong
            rep.refuse("self-intersecting cells", cid[i], f"{name} is not a simple polygon (its boundary "
                       f"winds {turning[i] / (2 * np.pi):.3g} times around it)")
    many = keep & (counts > MAX_VERTICES)
    for i in np.nonzero(many)[0]:
        rep.refuse("cells with too many vertices", cid[i], f"{rep.cell(cid[i])} has {counts[i]} vertices; a block "
                   f"may have at most {MAX_VERTICES} (simplify its outline or split it)")
    return keep & ~many


