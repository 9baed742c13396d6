"""Interface geometry of the connected state (paper §2.2, Fig. 4).

For neighbouring cells A and B with shared edge PQ, the aggregate cores are the cells
scaled about their centroids by s = sqrt(aggregate_fraction), so the core edges A1A2 and
B3B2 are parallel to PQ. The paste region C = P-A1-A2-Q-B2-B3 becomes a rectangle of the
same area with L = distance between the two core edges and W = area(C) / L, cut into N
springs along W. The springs' line of action runs through the midpoints of A1B3 and
A2B2; each spring sits at offset o_i = -W/2 + (i + 1/2) W / N from the rectangle's centre.

An interface to a rigid platen (bonded ends) has no second core: C = P-A1-A2-Q and
L = distance from the core edge to the platen face.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError


def _shoelace(poly: np.ndarray) -> np.ndarray:
    """Signed areas of a batch of polygons, shape (k, m, 2) -> (k,)."""
    x, y = poly[..., 0], poly[..., 1]
    return 0.5 * (np.sum(x * np.roll(y, -1, axis=-1), axis=-1) - np.sum(np.roll(x, -1, axis=-1) * y, axis=-1))


def block_pair_geometry(ca, cb, p, q, fraction, first: int = 0):
    """Geometry of block-block interfaces.

    Parameters
    ----------
    ca, cb : (k, 2) centroids of the two cells [m]
    p, q : (k, 2) ends of the shared edge [m]
    fraction : aggregate area fraction
    first : the index of the first of these interfaces (for the message of a bad one)

    Returns
    -------
    dict with center (k,2), tangent (k,2) (unit; the normal n = (-t_y, t_x) points from A to
    B), length L (k,), width W (k,), paste_area (k,)
    """
    s = np.sqrt(fraction)
    t = q - p
    elen = np.hypot(t[:, 0], t[:, 1])
    t = t / elen[:, None]
    n = np.stack([-t[:, 1], t[:, 0]], axis=1)
    flip = np.einsum("ij,ij->i", cb - ca, n) < 0
    t[flip] *= -1.0
    n[flip] *= -1.0
    da = np.einsum("ij,ij->i", p - ca, n)
    db = np.einsum("ij,ij->i", cb - p, n)
    bad = np.nonzero((da <= 0) | (db <= 0))[0]
    if len(bad):
        raise InputError(f"specimen: interface {first + bad[0]}: a cell centroid lies on the wrong side of its shared "
                         "edge (non-convex or inverted cell)")
    a1, a2 = ca + s * (p - ca), ca + s * (q - ca)
    b3, b2 = cb + s * (p - cb), cb + s * (q - cb)
    paste = np.abs(_shoelace(np.stack([p, a1, a2, q, b2, b3], axis=1)))
    length = (1.0 - s) * (da + db)
    width = paste / length
    m1, m2 = 0.5 * (a1 + b3), 0.5 * (a2 + b2)
    return dict(center=0.5 * (m1 + m2), tangent=t, length=length, width=width, paste_area=paste)


def platen_geometry(ca, p, q, fraction, outward):
    """Geometry of block-platen interfaces (core edge to the platen face).

    ``outward`` (2,) is the unit normal from the specimen towards the platen.
    """
    s = np.sqrt(fraction)
    n = np.broadcast_to(np.asarray(outward, dtype=float), ca.shape).copy()
    t = np.stack([n[:, 1], -n[:, 0]], axis=1)  # so that (-t_y, t_x) = n
    da = np.einsum("ij,ij->i", p - ca, n)
    a1, a2 = ca + s * (p - ca), ca + s * (q - ca)
    paste = np.abs(_shoelace(np.stack([p, a1, a2, q], axis=1)))
    length = (1.0 - s) * da
    width = paste / length
    m1, m2 = 0.5 * (a1 + p), 0.5 * (a2 + q)
    return dict(center=0.5 * (m1 + m2), tangent=t, length=length, width=width, paste_area=paste)


def spring_offsets(width: float, n: int) -> np.ndarray:
    """Offsets [m] of the N springs along the shear line from the rectangle's centre."""
    return -0.5 * width + (np.arange(n) + 0.5) * width / n
