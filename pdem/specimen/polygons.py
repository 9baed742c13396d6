"""Plain-numpy polygon helpers used while building a specimen (not in the time loop).

Polygons are (m, 2) float64 arrays of vertices in counter-clockwise order.
"""

from __future__ import annotations

import numpy as np


def signed_area(p: np.ndarray) -> float:
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def properties(p: np.ndarray) -> tuple[float, np.ndarray, float]:
    """Area [m^2], centroid (2,) [m] and polar second moment of area about the centroid [m^4].

    Exact for any simple polygon (triangle fan about the first vertex, shifted origin for
    round-off).
    """
    o = p[0]
    q = p - o
    x0, y0 = q[:, 0], q[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    cross = x0 * y1 - x1 * y0
    area = 0.5 * cross.sum()
    cx = ((x0 + x1) * cross).sum() / (6.0 * area)
    cy = ((y0 + y1) * cross).sum() / (6.0 * area)
    jo = ((x0 * x0 + x0 * x1 + x1 * x1 + y0 * y0 + y0 * y1 + y1 * y1) * cross).sum() / 12.0
    j = jo - area * (cx * cx + cy * cy)
    return float(area), np.array([cx + o[0], cy + o[1]]), float(j)


def clean(p: np.ndarray, tol: float) -> np.ndarray:
    """Make CCW, drop duplicate vertices (closer than tol) and collinear vertices."""
    if signed_area(p) < 0:
        p = p[::-1]
    keep = []
    for i in range(len(p)):
        if np.hypot(*(p[i] - p[i - 1])) > tol:
            keep.append(i)
    p = p[keep]
    changed = True
    while changed and len(p) > 3:
        changed = False
        n = len(p)
        for i in range(n):
            a, b, c = p[i - 1], p[i], p[(i + 1) % n]
            ab, bc = b - a, c - b
            cr = ab[0] * bc[1] - ab[1] * bc[0]
            if abs(cr) <= tol * (np.hypot(*ab) + np.hypot(*bc)):
                p = np.delete(p, i, axis=0)
                changed = True
                break
    return p


def is_convex(p: np.ndarray, tol: float = 0.0) -> bool:
    d = np.roll(p, -1, axis=0) - p
    e = np.roll(d, -1, axis=0)
    cross = d[:, 0] * e[:, 1] - d[:, 1] * e[:, 0]
    return bool(np.all(cross >= -tol))


def convex_hull(p: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain, CCW, no collinear points."""
    pts = sorted(map(tuple, p))
    if len(pts) <= 2:
        return np.array(pts)

    def half(points):
        h = []
        for q in points:
            while len(h) >= 2 and ((h[-1][0] - h[-2][0]) * (q[1] - h[-2][1])
                                   - (h[-1][1] - h[-2][1]) * (q[0] - h[-2][0])) <= 0:
                h.pop()
            h.append(q)
        return h

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def clip_halfplane(p: np.ndarray, a: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Keep the part of polygon p with (x - a) . n <= 0."""
    out = []
    m = len(p)
    for i in range(m):
        u, v = p[i], p[(i + 1) % m]
        du, dv = np.dot(u - a, n), np.dot(v - a, n)
        if du <= 0:
            out.append(u)
        if (du < 0 < dv) or (dv < 0 < du):
            t = du / (du - dv)
            out.append(u + t * (v - u))
    return np.array(out).reshape(-1, 2)


def rotate(xy: np.ndarray, angle) -> np.ndarray:
    """Points ``xy`` (..., 2) turned by ``angle`` [rad] (broadcast) about the origin."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * xy[..., 0] - s * xy[..., 1], s * xy[..., 0] + c * xy[..., 1]], axis=-1)
