"""Convex-polygon geometry for contacts: world vertices, separating axes, exact overlap.

All functions work on preallocated scratch buffers (shape (MAXV, 2)) so that the contact
loop allocates nothing.
"""

import math

import numpy as np

from .jit import kernel

MAXV = 64  # largest vertex count of a block, and of an overlap polygon


@kernel
def world_vertices(i, position, rot, shape_ptr, shape_xy, out):
    """Vertices of block i in world coordinates; rot[i] = (cos, sin) of its angle."""
    c = rot[i, 0]
    s = rot[i, 1]
    x = position[i, 0]
    y = position[i, 1]
    m = 0
    for v in range(shape_ptr[i], shape_ptr[i + 1]):
        lx = shape_xy[v, 0]
        ly = shape_xy[v, 1]
        out[m, 0] = x + c * lx - s * ly
        out[m, 1] = y + s * lx + c * ly
        m += 1
    return m


@kernel
def _edge_separates(p, np_, i, q, nq):
    """True when the line of edge i of polygon p has no vertex of q inside (both CCW)."""
    j = i + 1 if i + 1 < np_ else 0
    ex = p[j, 0] - p[i, 0]
    ey = p[j, 1] - p[i, 1]
    # outward normal of a CCW edge: (ey, -ex)
    for v in range(nq):
        if (q[v, 0] - p[i, 0]) * ey - (q[v, 1] - p[i, 1]) * ex < 0.0:
            return False
    return True


@kernel
def _separating_edge_of(p, np_, q, nq):
    """The first edge of p whose line separates p and q, or -1."""
    for i in range(np_):
        if _edge_separates(p, np_, i, q, nq):
            return i
    return -1


@kernel
def convex_separated(p, np_, q, nq):
    """Separating-axis test for two convex CCW polygons (touching counts as separated)."""
    return _separating_edge_of(p, np_, q, nq) >= 0 or _separating_edge_of(q, nq, p, np_) >= 0


@kernel
def separating_axis(p, np_, q, nq, hint):
    """`convex_separated` that tries edge ``hint`` first (an edge of p for hint < np_, else edge
    hint - np_ of q): the edge that separated a pair last time mostly separates it again, and
    one edge costs what the whole test costs otherwise. Returns (separated, the separating
    edge in the same numbering, or ``hint`` when none). The answer does not depend on the hint."""
    if 0 <= hint < np_:
        if _edge_separates(p, np_, hint, q, nq):
            return True, hint
    elif np_ <= hint < np_ + nq:
        if _edge_separates(q, nq, hint - np_, p, np_):
            return True, hint
    i = _separating_edge_of(p, np_, q, nq)
    if i >= 0:
        return True, i
    j = _separating_edge_of(q, nq, p, np_)
    if j >= 0:
        return True, np_ + j
    return False, hint


@kernel
def clip_convex(p, np_, q, nq, out, tmp):
    """Intersection of convex CCW polygons p and q (Sutherland-Hodgman); returns its vertex count.

    The result is written to ``out``; ``tmp`` is scratch of the same size. Each clipping edge
    reads the polygon from one buffer and writes the clipped one to the other (p itself is the
    first source and is left as it is), and each vertex's side is evaluated once per edge.
    """
    m = np_
    src = p
    dst = out
    src_is_out = False  # dst is out while src is p or tmp, and tmp while src is out
    cap = out.shape[0]
    for e in range(nq):
        if m == 0:
            break
        f = e + 1 if e + 1 < nq else 0
        ax = q[e, 0]
        ay = q[e, 1]
        ex = q[f, 0] - ax
        ey = q[f, 1] - ay
        # inside: left of the CCW edge, ex * (y - ay) - ey * (x - ax) >= 0
        d0 = ex * (src[0, 1] - ay) - ey * (src[0, 0] - ax)
        dv = d0
        cnt = 0
        for v in range(m):
            w = v + 1 if v + 1 < m else 0
            dw = d0 if w == 0 else ex * (src[w, 1] - ay) - ey * (src[w, 0] - ax)
            if dv >= 0.0:
                if cnt < cap:
                    dst[cnt, 0] = src[v, 0]
                    dst[cnt, 1] = src[v, 1]
                    cnt += 1
            if (dv >= 0.0) != (dw >= 0.0):
                t = dv / (dv - dw)
                if cnt < cap:
                    dst[cnt, 0] = src[v, 0] + t * (src[w, 0] - src[v, 0])
                    dst[cnt, 1] = src[v, 1] + t * (src[w, 1] - src[v, 1])
                    cnt += 1
            dv = dw
        m = cnt
        src = dst
        src_is_out = not src_is_out
        dst = tmp if src_is_out else out
    if not src_is_out:
        for v in range(m):
            out[v, 0] = src[v, 0]
            out[v, 1] = src[v, 1]
    return m


@kernel
def polygon_area_centroid(p, m):
    """Area [m^2] and centroid of polygon p (first m vertices); area 0 for m < 3."""
    if m < 3:
        return 0.0, 0.0, 0.0
    ox = p[0, 0]
    oy = p[0, 1]
    a = 0.0
    cx = 0.0
    cy = 0.0
    for v in range(m):
        w = v + 1 if v + 1 < m else 0
        x0 = p[v, 0] - ox
        y0 = p[v, 1] - oy
        x1 = p[w, 0] - ox
        y1 = p[w, 1] - oy
        cr = x0 * y1 - x1 * y0
        a += cr
        cx += (x0 + x1) * cr
        cy += (y0 + y1) * cr
    if a <= 0.0:
        return 0.0, 0.0, 0.0
    return 0.5 * a, ox + cx / (3.0 * a), oy + cy / (3.0 * a)


@kernel
def _point_segment_d2(px, py, ax, ay, bx, by):
    ex = bx - ax
    ey = by - ay
    l2 = ex * ex + ey * ey
    t = 0.0
    if l2 > 0.0:
        t = ((px - ax) * ex + (py - ay) * ey) / l2
        t = min(1.0, max(0.0, t))
    dx = ax + t * ex - px
    dy = ay + t * ey - py
    return dx * dx + dy * dy


@kernel
def boundary_crossings(p, np_, q, nq, out):
    """Points where the boundaries of p and q cross; returns their count (at most out.shape[0]).

    Where an edge of p and an edge of q lie on one line and overlap (aligned faces, e.g. two
    blocks on the same outline), the overlap counts as one crossing at its midpoint, and the
    ordinary crossings on that segment are dropped: the chord P1P2 then joins the midpoints
    of the shared faces instead of a diagonal.
    """
    m = 0
    segs = np.empty((4, 4))
    ns = 0
    for i in range(np_):
        i2 = i + 1 if i + 1 < np_ else 0
        ax = p[i, 0]
        ay = p[i, 1]
        rx = p[i2, 0] - ax
        ry = p[i2, 1] - ay
        for j in range(nq):
            j2 = j + 1 if j + 1 < nq else 0
            bx = q[j, 0]
            by = q[j, 1]
            sx = q[j2, 0] - bx
            sy = q[j2, 1] - by
            den = rx * sy - ry * sx
            qpx = bx - ax
            qpy = by - ay
            r2 = rx * rx + ry * ry
            rs2 = r2 * (sx * sx + sy * sy)
            # parallel, and on one line, up to round-off (faces turned by any angle); the
            # squared pre-test only spares the square root of the edges that are clearly not
            if den * den <= 1.01e-24 * rs2 and abs(den) <= 1e-12 * math.sqrt(rs2):
                if abs(qpx * ry - qpy * rx) <= 1e-12 * r2 and ns < segs.shape[0]:
                    t0 = (qpx * rx + qpy * ry) / r2
                    t1 = ((qpx + sx) * rx + (qpy + sy) * ry) / r2
                    lo = max(0.0, min(t0, t1))
                    hi = min(1.0, max(t0, t1))
                    if lo < hi:
                        segs[ns, 0] = ax + lo * rx
                        segs[ns, 1] = ay + lo * ry
                        segs[ns, 2] = ax + hi * rx
                        segs[ns, 3] = ay + hi * ry
                        ns += 1
                continue
            tn = qpx * sy - qpy * sx
            un = qpx * ry - qpy * rx
            # t = tn / den and u = un / den outside [0, 1] without dividing
            if den > 0.0:
                if tn < 0.0 or tn > den or un < 0.0 or un > den:
                    continue
            elif tn > 0.0 or tn < den or un > 0.0 or un < den:
                continue
            t = tn / den
            u = un / den
            if 0.0 <= t < 1.0 and 0.0 <= u < 1.0 and m < out.shape[0]:
                out[m, 0] = ax + t * rx
                out[m, 1] = ay + t * ry
                m += 1
    if ns == 0:
        return m
    k = 0
    for c in range(m):
        on = False
        for g in range(ns):
            ex = segs[g, 2] - segs[g, 0]
            ey = segs[g, 3] - segs[g, 1]
            scale = ex * ex + ey * ey
            if _point_segment_d2(out[c, 0], out[c, 1], segs[g, 0], segs[g, 1], segs[g, 2], segs[g, 3]) <= 1e-20 * scale:
                on = True
                break
        if not on:
            out[k, 0] = out[c, 0]
            out[k, 1] = out[c, 1]
            k += 1
    for g in range(ns):
        if k < out.shape[0]:
            out[k, 0] = 0.5 * (segs[g, 0] + segs[g, 2])
            out[k, 1] = 0.5 * (segs[g, 1] + segs[g, 3])
            k += 1
    return k


@kernel
def vertices_on_boundary(p, np_, q, nq, out, m):
    """Append to out[:m] the vertices of p that lie on an edge of q, and those of q on an
    edge of p, within round-off (1e-24 of the squared edge length); returns the new count.

    Where a vertex of one polygon lies on the other's edge, its two edges cross that edge
    at (almost) the vertex itself, and round-off can drop both crossings, leaving an odd
    number; the vertex is the crossing that was missed."""
    for side in range(2):
        a, na, b, nb = (p, np_, q, nq) if side == 0 else (q, nq, p, np_)
        for i in range(na):
            for j in range(nb):
                j2 = j + 1 if j + 1 < nb else 0
                ex = b[j2, 0] - b[j, 0]
                ey = b[j2, 1] - b[j, 1]
                l2 = ex * ex + ey * ey
                if (_point_segment_d2(a[i, 0], a[i, 1], b[j, 0], b[j, 1], b[j2, 0], b[j2, 1]) <= 1e-24 * l2
                        and m < out.shape[0]):
                    out[m, 0] = a[i, 0]
                    out[m, 1] = a[i, 1]
                    m += 1
                    break
    return m


@kernel
def _vertex_edge_d2(p, np_, q, nq):
    """Smallest squared distance from a vertex of p to an edge of q."""
    best = math.inf
    for i in range(np_):
        for j in range(nq):
            j2 = j + 1 if j + 1 < nq else 0
            d = _point_segment_d2(p[i, 0], p[i, 1], q[j, 0], q[j, 1], q[j2, 0], q[j2, 1])
            if d < best:
                best = d
    return best


@kernel
def convex_distance(p, np_, q, nq):
    """Distance [m] between two convex polygons; 0 when they touch or overlap."""
    if not convex_separated(p, np_, q, nq):
        return 0.0
    return math.sqrt(min(_vertex_edge_d2(p, np_, q, nq), _vertex_edge_d2(q, nq, p, np_)))
