"""Repairs of an imported mesh that move its geometry by less than the snap tolerance.

Called by `check.check_and_repair`, in this order: snap nearby points of neighbouring
cells together (`snap_points`), put a neighbour's corner that lies on an edge into that
edge (`split_at_hanging_nodes`), drop vertices on the straight line between their
neighbours (`drop_collinear`). Each repair warns once, through the report ``rep``, with
what it did and by how much.
"""

from __future__ import annotations

import numpy as np

from .rings import cell_of, components, keep_slots, next_slot, prev_slot, ring_members, unique_sorted, unshared


def snap_points(ptr, vid, pts, local, npt, snap, tol, h, rep):
    """Merge points of different cells (on edges that no other cell shares) closer than
    ``snap`` = tol h into their mean; ``pts`` and ``local`` are moved in place."""
    from scipy.spatial import cKDTree
    free = unshared(ptr, vid, npt)
    cand = unique_sorted(np.concatenate([vid[free], vid[next_slot(ptr)][free]]))
    if len(cand) > 1:
        near = cKDTree(local[cand]).query_pairs(snap, output_type="ndarray")
        if len(near):
            near = cand[near]
            near = near[~_share_a_ring(ptr, vid, near, npt)]
        if len(near):
            lab = components(npt, near)
            moved = np.nonzero(lab != np.arange(npt))[0]
            groups = unique_sorted(lab[moved])
            members = np.concatenate([groups, moved])
            keys = lab[members]
            mean = np.stack([np.bincount(keys, local[members, k], minlength=npt) for k in (0, 1)], axis=1)
            num = np.bincount(keys, minlength=npt)
            shift = float(np.max(np.hypot(*(local[members] - mean[keys] / num[keys][:, None]).T)))
            local[groups] = mean[groups] / num[groups][:, None]
            pts[groups] = local[groups] + rep.origin
            vid = lab[vid]
            rep.warn(f"snapped {len(members)} points of neighbouring cells, up to {shift:.3g} apart (snap "
                     f"tolerance {tol:g} of the block size {h:.3g}), into {len(groups)} shared points")
            dup = vid == vid[next_slot(ptr)]
            ptr, vid = keep_slots(ptr, vid, ~dup)
    return ptr, vid


def _share_a_ring(ptr, vid, pairs, npt):
    """For point pairs (k, 2): True where both points are vertices of one ring."""
    cell = cell_of(ptr)
    order = np.argsort(vid, kind="stable")
    sv, sc = vid[order], cell[order]
    start = np.searchsorted(sv, np.arange(npt))
    deg = np.bincount(vid, minlength=npt)
    keys = []
    for side in (0, 1):
        p = pairs[:, side]
        k = np.repeat(np.arange(len(pairs)), deg[p])
        at = np.repeat(start[p], deg[p]) + np.arange(deg[p].sum()) - np.repeat(np.cumsum(deg[p]) - deg[p], deg[p])
        keys.append(unique_sorted(k * (len(ptr) - 1) + sc[at]))
    both = np.concatenate(keys)
    u, cnt = np.unique(both, return_counts=True)
    shared = np.zeros(len(pairs), dtype=bool)
    shared[u[cnt > 1] // (len(ptr) - 1)] = True
    return shared


def split_at_hanging_nodes(ptr, vid, pts, local, npt, snap, tol, rep):
    """Insert a neighbour's corner into an edge it lies on (within snap), moving it onto it."""
    free = np.nonzero(unshared(ptr, vid, npt))[0]
    if len(free) == 0:
        return ptr, vid
    nxt = next_slot(ptr)
    a, b = vid[free], vid[nxt[free]]
    cand = unique_sorted(np.concatenate([a, b]))
    pa, pb = local[a], local[b]
    length = np.hypot(*(pb - pa).T)
    from scipy.spatial import cKDTree
    hits = cKDTree(local[cand]).query_ball_point(0.5 * (pa + pb), 0.5 * length + snap)
    nhit = np.array([len(x) for x in hits], dtype=np.int64)
    if nhit.sum() == 0:
        return ptr, vid
    e = np.repeat(np.arange(len(free)), nhit)
    v = cand[np.concatenate([np.asarray(x, dtype=np.int64) for x in hits if len(x)])]
    u = (pb - pa)[e] / length[e, None]
    w = local[v] - pa[e]
    t = np.einsum("ij,ij->i", w, u)
    d = np.abs(u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0])
    cell = cell_of(ptr)[free[e]]
    members = ring_members(ptr, vid, npt)
    key = cell * npt + v
    own = members[np.minimum(np.searchsorted(members, key), len(members) - 1)] == key
    ok = (v != a[e]) & (v != b[e]) & ~own & (d <= snap) & (t > snap) & (t < length[e] - snap)
    if not ok.any():
        return ptr, vid
    e, v, t, d = e[ok], v[ok], t[ok], d[ok]
    # move each such corner onto the (nearest) edge it lies on
    order = np.lexsort((d, v))
    first = order[np.r_[True, v[order][1:] != v[order][:-1]]]
    local[v[first]] = pa[e[first]] + t[first, None] * (pb - pa)[e[first]] / length[e[first], None]
    pts[v[first]] = local[v[first]] + rep.origin
    order = np.lexsort((t, free[e]))
    counts = np.diff(ptr) + np.bincount(cell_of(ptr)[free[e]], minlength=len(ptr) - 1)
    vid = np.insert(vid, free[e][order] + 1, v[order])
    ptr = np.zeros_like(ptr)
    np.cumsum(counts, out=ptr[1:])
    rep.warn(f"inserted {len(e)} hanging nodes (a neighbour's corner on the middle of a cell's edge, up to "
             f"{float(d.max()):.3g} off it; snap tolerance {tol:g} of the block size) so that the cells share those "
             "edges")
    return ptr, vid


def drop_collinear(ptr, vid, local, npt, snap, rep):
    """Drop vertices within snap of the straight line between their neighbours that no other
    cell uses (a vertex that another cell uses is where a shared edge ends: kept)."""
    cells_per_point = np.bincount(ring_members(ptr, vid, npt) % npt, minlength=npt)
    removed, touched = 0, set()
    for _ in range(64):
        prv, nxt = prev_slot(ptr), next_slot(ptr)
        a, b, c = local[vid[prv]], local[vid], local[vid[nxt]]
        chord = c - a
        l2 = np.einsum("ij,ij->i", chord, chord)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.einsum("ij,ij->i", b - a, chord) / l2
            dist = np.abs(chord[:, 0] * (b - a)[:, 1] - chord[:, 1] * (b - a)[:, 0]) / np.sqrt(l2)
        cell = cell_of(ptr)
        flag = ((cells_per_point[vid] == 1) & (l2 > 0) & (t > 0) & (t < 1) & (dist <= snap)
                & (np.diff(ptr)[cell] > 3))
        flag &= ~flag[prv]  # never two neighbours at once
        if not flag.any():
            break
        removed += int(flag.sum())
        touched.update(cell[flag].tolist())
        ptr, vid = keep_slots(ptr, vid, ~flag)
    if removed:
        rep.warn(f"removed {removed} collinear vertices (on the straight line between their neighbours) in "
                 f"{len(touched)} cells")
    return ptr, vid
