"""Property-based tests of the polygon geometry and contact kernels (paper §2.3).

Hypothesis draws convex polygons (convex hulls of random points, regular polygons, points
on thin ellipses, sliver triangles and rectangles), puts them in pairs (random, identical,
nested, internally touching, touching along an edge or at a vertex, separated beyond their
bounding boxes) and places each pair at a random rotation, offset and scale from 1e-6 to
1e3. On every pair the kernels must keep the invariants of an intersection and of a
contact law: the overlap area is symmetric in its arguments, non-negative, bounded by the
smaller area, equal to the inner area for nested polygons, zero for separated ones and
consistent with the separating-axis test; the contact forces are finite, equal and
opposite, balance in moment, follow the loading curve (Eq. 11) in magnitude, push each
block out of the overlap and never do positive work through friction (Eqs. 5-9, 13); for
a well-posed contact they also do not depend on which block is A, and turn with the
configuration. Three kinds of pair where the kernel's normal was once ill-defined are
regression tests at the end (concentric nested blocks, a block nested in the lower-gid
one, faces collinear up to round-off).

Every test runs with ``derandomize=True`` and no example database, so CI is
deterministic; ``max_examples`` is kept modest so the file runs in seconds once the
kernels are compiled.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull, QhullError

from pdem.kernels.contacts import compute_contact_forces, pair_contact
from pdem.kernels.geometry import (
    MAXV,
    boundary_crossings,
    clip_convex,
    convex_distance,
    convex_separated,
    polygon_area_centroid,
    separating_axis,
    world_vertices,
)

EPS = np.finfo(float).eps
# contact law: the paper's constants (docs/model.md)
T, A1, A2, L0, KFAC = 1.0, 20.7e9, 20.7e12, 0.0254, 2.5

PROPS = settings(max_examples=200, deadline=None, derandomize=True, database=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
FORCES = settings(PROPS, max_examples=100)  # contact properties: each example runs several kernels


# ----------------------------------------------------------------------------- helpers

def shoelace(p):
    """(area, centroid) of a CCW polygon, in numpy about its first vertex (independent of the kernels)."""
    q = p - p[0]
    x, y = q[:, 0], q[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cr = x * yn - xn * y
    a = 0.5 * math.fsum(cr)
    if a == 0.0:
        return 0.0, p.mean(axis=0)
    c = np.array([math.fsum((x + xn) * cr), math.fsum((y + yn) * cr)]) / (6.0 * a)
    return a, p[0] + c


def clip(p, q):
    """(area, centroid, overlap vertices) of p ∩ q from the kernels."""
    out, tmp = np.zeros((MAXV, 2)), np.zeros((MAXV, 2))
    p, q = np.ascontiguousarray(p, dtype=float), np.ascontiguousarray(q, dtype=float)
    m = clip_convex(p, len(p), q, len(q), out, tmp)
    a, cx, cy = polygon_area_centroid(out, m)
    return a, np.array([cx, cy]), out[:m].copy()


def separated(p, q):
    return convex_separated(np.ascontiguousarray(p), len(p), np.ascontiguousarray(q), len(q))


def contact(pa, pb, vel=((0.0, 0.0), (0.0, 0.0)), omega=(0.0, 0.0), mu=0.0, angles=(0.0, 0.0), at_vertex=False):
    """pair_contact of two blocks whose world polygons are pa and pb (CCW).

    The blocks' reference points are their centroids (``at_vertex``: their first vertices,
    so that the kernel's world vertices, reference + offset, are exactly pa and pb when
    their coordinates are exact differences); with ``angles`` the shapes are stored in the
    block frames and rotated back by the kernel. Returns a dict with the force on each
    block, the torques about each reference point and the rest of the kernel's outputs.
    """
    pos, shapes, radius, area = [], [], [], []
    for p, ang in zip((pa, pb), angles):
        a, c = shoelace(p)
        if at_vertex:
            c = p[0].copy()
        off = p - c
        cs, sn = math.cos(ang), math.sin(ang)
        # block frame: world offset rotated by -angle
        body = np.column_stack([cs * off[:, 0] + sn * off[:, 1], -sn * off[:, 0] + cs * off[:, 1]])
        pos.append(c)
        shapes.append(body)
        radius.append(np.hypot(off[:, 0], off[:, 1]).max() * (1.0 + 1e-12))
        area.append(a)
    position = np.array(pos)
    shape_xy = np.ascontiguousarray(np.vstack(shapes))
    shape_ptr = np.array([0, len(pa), len(pa) + len(pb)], dtype=np.int64)
    rot = np.array([[math.cos(a), math.sin(a)] for a in angles])
    work = np.zeros((4, MAXV, 2))
    cross = np.zeros((MAXV, 2))
    r = pair_contact(0, 1, 0.0, 0.0, 0.0, position, rot, np.array(vel, dtype=float),
                     np.array(omega, dtype=float), np.array(radius), np.array(area), shape_ptr, shape_xy,
                     T, A1, A2, L0, KFAC, mu, work, cross)
    touch, fx, fy, ta, tb, amax, fnmax, ratio, fres = r
    fb = np.array([fx, fy])
    # the world polygons as the kernel rebuilt them from the block frames (to round-off
    # from pa and pb; a sliver's overlap centroid can move by far more than that)
    world = []
    for i, n in enumerate((len(pa), len(pb))):
        out = np.zeros((n, 2))
        world_vertices(i, position, rot, shape_ptr, shape_xy, out)
        world.append(out)
    return {"touch": touch, "fa": -fb, "fb": fb, "ta": ta, "tb": tb, "amax": amax, "fnmax": fnmax, "ratio": ratio,
            "fres": fres, "pos": position, "area": np.array(area), "raw": r, "world": world}


def loading(a):
    return T * (A1 * a / L0 + A2 * a * a / L0 ** 3)


def cross2(r, f):
    return r[0] * f[1] - r[1] * f[0]


# ----------------------------------------------------------------------------- strategies

def _ccw(p):
    return p if shoelace(p)[0] > 0 else p[::-1].copy()


def _drop_close(p, tol=1e-9):
    """Remove vertices closer than tol (relative to the polygon's size) to the previous one."""
    size = np.ptp(p, axis=0).max()
    keep = [0]
    for i in range(1, len(p)):
        if np.hypot(*(p[i] - p[keep[-1]])) > tol * size:
            keep.append(i)
    if len(keep) > 1 and np.hypot(*(p[keep[-1]] - p[0])) <= tol * size:
        keep.pop()
    return p[keep]


coord = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)


@st.composite
def unit_polygons(draw):
    """A convex CCW polygon of size about 1 near the origin, possibly a sliver."""
    kind = draw(st.sampled_from(("hull", "regular", "ellipse", "sliver-triangle", "sliver-rectangle")))
    if kind == "hull":
        pts = np.array(draw(st.lists(st.tuples(coord, coord), min_size=3, max_size=16)))
        try:
            hull = ConvexHull(pts)
        except (QhullError, ValueError):
            assume(False)
        p = pts[hull.vertices]
    elif kind == "regular":
        n = draw(st.integers(3, 12))
        rot = draw(st.floats(0.0, 2 * math.pi))
        a = rot + 2 * math.pi * np.arange(n) / n
        p = np.column_stack([np.cos(a), np.sin(a)])
    elif kind == "ellipse":
        # points on a (possibly very thin) ellipse, in angle order: convex, with
        # near-collinear neighbours when the angles are close or the ellipse is thin
        ang = np.unique(np.array(draw(st.lists(st.floats(0.0, 2 * math.pi, exclude_max=True),
                                               min_size=3, max_size=16))))
        assume(len(ang) >= 3)
        b = 10.0 ** draw(st.floats(-6.0, 0.0))
        p = np.column_stack([np.cos(ang), b * np.sin(ang)])
    elif kind == "sliver-triangle":
        h = 10.0 ** draw(st.floats(-9.0, 0.0))
        x = draw(st.floats(-2.0, 2.0))
        p = np.array([[-1.0, 0.0], [1.0, 0.0], [x, h]])
    else:
        h = 10.0 ** draw(st.floats(-6.0, 0.0))
        p = np.array([[-1.0, -h], [1.0, -h], [1.0, h], [-1.0, h]])
    p = _drop_close(_ccw(np.asarray(p, dtype=float)))
    assume(len(p) >= 3)
    area = shoelace(p)[0]
    assume(np.ptp(p, axis=0).max() > 1e-3)  # of size about 1 (placements scale them)
    assume(area > 1e-12 * np.ptp(p, axis=0).max() ** 2)
    return np.ascontiguousarray(p)


@st.composite
def placements(draw):
    """A similarity transform (scale 1e-6 .. 1e3, rotation, offset up to 100 sizes)."""
    scale = 10.0 ** draw(st.floats(-6.0, 3.0))
    theta = draw(st.floats(0.0, 2 * math.pi))
    off = np.array([draw(st.floats(-100.0, 100.0)), draw(st.floats(-100.0, 100.0))]) * scale
    return scale, theta, off


def place(p, tr):
    scale, theta, off = tr
    c, s = math.cos(theta), math.sin(theta)
    return np.ascontiguousarray(scale * np.column_stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1]])
                                + off)


def _interior_point(draw, p):
    w = np.array(draw(st.lists(st.floats(0.01, 1.0), min_size=len(p), max_size=len(p))))
    return (w / w.sum()) @ p


@st.composite
def pairs(draw, kinds=("random", "identical", "nested", "nested-at-vertex", "separated"), reach=2.5):
    """(kind, p, q, placement) of a placed pair of convex polygons; a random pair's centres
    are at most ``reach`` sizes apart along each axis."""
    kind = draw(st.sampled_from(kinds))
    p = draw(unit_polygons())
    if kind == "random":
        q = draw(unit_polygons())
        r = 10.0 ** draw(st.floats(-1.0, 1.0))
        th = draw(st.floats(0.0, 2 * math.pi))
        d = np.array([draw(st.floats(-reach, reach)), draw(st.floats(-reach, reach))])
        q = place(q, (r, th, d))
    elif kind == "identical":
        q = p.copy()
    elif kind == "nested":
        c = _interior_point(draw, p)
        s = draw(st.floats(1e-3, 0.999))
        q = c + s * (p - c)
    elif kind == "nested-at-vertex":
        # homothety about a vertex: inside p, touching it along the two edges at that vertex
        c = p[draw(st.integers(0, len(p) - 1))]
        s = draw(st.floats(1e-3, 0.999))
        q = c + s * (p - c)
    else:
        q = draw(unit_polygons())
        axis = draw(st.sampled_from(((1, 0), (-1, 0), (0, 1), (0, -1))))
        gap = 10.0 ** draw(st.floats(-6.0, 0.3))
        ax = np.array(axis, dtype=float)
        # move q along the axis until its bounding box is `gap` beyond p's
        lead = (p @ ax).max() - (q @ ax).min()
        q = q + (lead + gap) * ax
    if draw(st.booleans()):
        p, q = q, p
    tr = draw(placements())
    return kind, place(p, tr), place(np.ascontiguousarray(q), tr), tr


def _size(p, q):
    return max(np.ptp(p, axis=0).max(), np.ptp(q, axis=0).max())


def _area_tol(p, q):
    """Round-off allowance of an overlap area: the kernels work in absolute coordinates."""
    size = _size(p, q)
    reach = np.abs(np.vstack([p, q])).max()
    return 1e3 * EPS * (len(p) + len(q)) * size * (size + reach)


# ----------------------------------------------------------------------------- overlap area

@PROPS
@given(pairs())
def test_overlap_area_is_symmetric_nonnegative_and_bounded(pair):
    _, p, q, _ = pair
    a_pq, c_pq, _ = clip(p, q)
    a_qp, c_qp, _ = clip(q, p)
    ap, aq = shoelace(p)[0], shoelace(q)[0]
    tol = _area_tol(p, q)
    assert math.isfinite(a_pq) and math.isfinite(a_qp)
    assert a_pq >= 0.0 and a_qp >= 0.0
    assert abs(a_pq - a_qp) <= tol + 1e-10 * min(ap, aq)
    assert a_pq <= min(ap, aq) * (1 + 1e-10) + tol
    if a_pq > 1e-6 * min(ap, aq) and a_qp > 1e-6 * min(ap, aq):
        # the overlap's centroid does not depend on the order either
        assert np.hypot(*(c_pq - c_qp)) <= 1e-6 * _size(p, q)


@PROPS
@given(pairs(kinds=("random", "nested", "nested-at-vertex")))
def test_overlap_polygon_lies_in_both_polygons(pair):
    _, p, q, _ = pair
    a, c, ov = clip(p, q)
    assume(a > 0.0)
    tol = 1e3 * EPS * (_size(p, q) + np.abs(np.vstack([p, q])).max())
    for poly in (p, q):
        e = np.roll(poly, -1, axis=0) - poly
        n = e / np.hypot(e[:, 0], e[:, 1])[:, None]
        for pt in np.vstack([ov, c[None]]):
            # signed distance to each edge line, positive inside (left of a CCW edge)
            d = n[:, 0] * (pt[1] - poly[:, 1]) - n[:, 1] * (pt[0] - poly[:, 0])
            assert d.min() >= -tol


@PROPS
@given(unit_polygons(), placements())
def test_overlap_of_a_polygon_with_itself_is_its_area(p0, tr):
    p = place(p0, tr)
    a, c, _ = clip(p, p.copy())
    ap, cp = shoelace(p)
    assert a == pytest.approx(ap, rel=1e-9, abs=_area_tol(p, p))
    assert np.hypot(*(c - cp)) <= 1e-6 * np.ptp(p, axis=0).max()
    assert not separated(p, p.copy())


@PROPS
@given(pairs(kinds=("nested", "nested-at-vertex")))
def test_overlap_of_nested_polygons_is_the_inner_area(pair):
    _, p, q, _ = pair
    ap, aq = shoelace(p)[0], shoelace(q)[0]
    inner = min(ap, aq)
    tol = _area_tol(p, q)
    for a, _, _ in (clip(p, q), clip(q, p)):
        assert a == pytest.approx(inner, rel=1e-9, abs=tol)
    assert not separated(p, q)


@PROPS
@given(pairs(kinds=("separated",)))
def test_polygons_apart_beyond_their_bounding_boxes_do_not_interact(pair):
    _, p, q, _ = pair
    assert clip(p, q)[0] == 0.0 and clip(q, p)[0] == 0.0
    assert separated(p, q) and separated(q, p)
    # the gap between the bounding boxes is a lower bound of the distance
    lo = np.maximum(p.min(axis=0), q.min(axis=0))
    hi = np.minimum(p.max(axis=0), q.max(axis=0))
    box_gap = max(0.0, float((lo - hi).max()))
    dist = convex_distance(p, len(p), q, len(q))
    assert dist >= box_gap * (1 - 1e-9) - 1e3 * EPS * np.abs(np.vstack([p, q])).max()
    r = contact(p, q, vel=((1.0, -2.0), (0.5, 3.0)), omega=(4.0, -1.0), mu=0.3)
    assert r["touch"] is False or r["touch"] == 0
    assert r["raw"][1:] == (0.0,) * 8


@PROPS
@given(pairs(), st.integers(-2, 40))
def test_the_separating_edge_hint_changes_nothing_but_the_order(pair, hint):
    """`separating_axis` answers as `convex_separated` whatever edge it is told to try first,
    and the edge it names does separate the two polygons."""
    _, p, q, _ = pair
    sep, edge = separating_axis(p, len(p), q, len(q), hint)
    assert sep == separated(p, q)
    if not sep:
        assert edge == hint
        return
    first, second, i = (p, q, edge) if edge < len(p) else (q, p, edge - len(p))
    j = (i + 1) % len(first)
    e = first[j] - first[i]
    assert np.all((second[:, 0] - first[i, 0]) * e[1] - (second[:, 1] - first[i, 1]) * e[0] >= 0.0)
    assert separating_axis(p, len(p), q, len(q), edge) == (True, edge)  # the hint is tried first


@PROPS
@given(pairs())
def test_clipping_leaves_its_input_alone(pair):
    _, p, q, _ = pair
    p0, q0 = p.copy(), q.copy()
    clip(p, q)
    assert np.array_equal(p, p0) and np.array_equal(q, q0)


@PROPS
@given(pairs())
def test_separating_axis_agrees_with_the_overlap_area(pair):
    _, p, q, _ = pair
    a = clip(p, q)[0]
    tol = _area_tol(p, q)
    sep = separated(p, q)
    assert sep == separated(q, p)
    if sep:
        assert a <= tol
        assert convex_distance(p, len(p), q, len(q)) >= 0.0
    else:
        assert convex_distance(p, len(p), q, len(q)) == 0.0
    if a > tol:
        assert not sep


@PROPS
@given(pairs(kinds=("random", "nested", "identical")), st.floats(0.0, 2 * math.pi),
       st.floats(-3.0, 3.0))
def test_overlap_area_is_invariant_under_rigid_motion_and_scales_as_length_squared(pair, theta, log_s):
    _, p, q, _ = pair
    a0 = clip(p, q)[0]
    s = 10.0 ** log_s
    # rotate and scale both about p's first vertex, so the pair stays where it is
    org = p[0].copy()
    moved = [place(x - org, (s, theta, org)) for x in (p, q)]
    a1 = clip(*moved)[0]
    tol = _area_tol(p, q)
    assert a1 == pytest.approx(s * s * a0, rel=1e-7, abs=s * s * tol + _area_tol(*moved))


# ----------------------------------------------------------------------------- touching, exactly

@st.composite
def lattice_polygons(draw):
    """A convex CCW polygon with integer vertices (|x|, |y| <= 2^20), so that reflections are exact."""
    pts = np.array(draw(st.lists(st.tuples(st.integers(-2 ** 20, 2 ** 20), st.integers(-2 ** 20, 2 ** 20)),
                                 min_size=3, max_size=12)), dtype=float)
    try:
        hull = ConvexHull(pts)
    except (QhullError, ValueError):
        assume(False)
    p = pts[hull.vertices]
    # drop vertices that lie exactly on the line of their neighbours (qhull may keep them)
    keep = []
    for i in range(len(p)):
        a, b, c = p[i - 1], p[i], p[(i + 1) % len(p)]
        if (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]) != 0.0:
            keep.append(i)
    p = p[keep]
    assume(len(p) >= 3)
    return np.ascontiguousarray(_ccw(p))


@PROPS
@given(lattice_polygons(), st.data(), st.integers(-40, 10), st.booleans())
def test_touching_polygons_have_no_overlap_and_no_force(p0, data, exp2, at_vertex):
    """q is p turned by 180 degrees about the midpoint of one of its edges (q shares that edge
    and lies on its other side) or about one of its vertices (q meets p only there). With
    integer coordinates and a power-of-two scale every coordinate is exact."""
    i = data.draw(st.integers(0, len(p0) - 1))
    centre2 = 2.0 * p0[i] if at_vertex else p0[i] + p0[(i + 1) % len(p0)]
    q0 = centre2 - p0  # point reflection: a rotation, still CCW
    scale = 2.0 ** exp2
    p, q = np.ascontiguousarray(p0 * scale), np.ascontiguousarray(q0 * scale)
    assert np.array_equal(q * (1.0 / scale), q0)  # the scaling is exact
    assert separated(p, q) and separated(q, p)
    # clipping computes the crossings it makes (not exact): round-off area at most
    assert clip(p, q)[0] <= _area_tol(p, q) and clip(q, p)[0] <= _area_tol(p, q)
    assert convex_distance(p, len(p), q, len(q)) == 0.0
    r = contact(p, q, vel=((1.0, 0.0), (-1.0, 0.5)), omega=(1.0, 2.0), mu=0.3, at_vertex=True)
    assert not r["touch"]
    assert np.all(np.isfinite(r["raw"][1:])) and r["raw"][1:] == (0.0,) * 8


# ----------------------------------------------------------------------------- contact forces

def _finite(r):
    return all(math.isfinite(v) for v in r["raw"][1:])


def _moment_about_origin(r):
    pa, pb = r["pos"]
    return cross2(pa, r["fa"]) + r["ta"] + cross2(pb, r["fb"]) + r["tb"]


def _distinct_centroids(p, q):
    """The kernel's fallback normal (no boundary crossings) runs along the centroid line;
    coinciding centroids are the case of test_concentric_nested_polygons_get_a_finite_force."""
    return not np.array_equal(shoelace(p)[1], shoelace(q)[1])


velocity = st.tuples(st.floats(-10.0, 10.0), st.floats(-10.0, 10.0))


@FORCES
@given(pairs(kinds=("random", "identical", "nested", "nested-at-vertex")), velocity, velocity,
       st.floats(-10.0, 10.0), st.floats(-10.0, 10.0), st.floats(0.0, 1.0))
def test_contact_forces_are_finite_equal_and_opposite_and_balance_in_moment(pair, va, vb, wa, wb, mu):
    kind, p, q, (scale, _, _) = pair
    assume(_distinct_centroids(p, q))
    r = contact(p, q, vel=(va, vb), omega=(wa, wb), mu=mu)
    assert _finite(r), (kind, r["raw"])
    a = clip(p, q)[0]
    if not r["touch"]:
        assert a <= _area_tol(p, q)
        return
    assert r["fa"] == pytest.approx(-r["fb"], rel=0, abs=0)  # exactly opposite
    f = np.hypot(*r["fa"])
    assert f > 0.0
    # moments balance about the origin (both forces act at the overlap's centroid)
    reach = np.abs(r["pos"]).max() + _size(p, q)
    assert abs(_moment_about_origin(r)) <= 1e-12 * f * reach
    # ... and about any other point, since the forces sum to zero
    x0 = np.array([3.0, -7.0]) * scale
    m0 = (cross2(r["pos"][0] - x0, r["fa"]) + r["ta"] + cross2(r["pos"][1] - x0, r["fb"]) + r["tb"])
    assert abs(m0) <= 1e-12 * f * (reach + np.hypot(*x0))
    # history of a fresh contact: A_max is this overlap, Fn_max its loading force (Eq. 11)
    tol = _area_tol(p, q)
    assert r["amax"] == pytest.approx(a, rel=1e-12, abs=tol)
    assert r["fnmax"] == pytest.approx(loading(r["amax"]), rel=1e-12)
    assert 0.0 < r["ratio"] <= 1.0 + 1e-10 + tol / r["area"].min()


@FORCES
@given(pairs(kinds=("random", "identical", "nested", "nested-at-vertex")))
def test_normal_force_follows_the_loading_curve_and_pushes_out_of_the_overlap(pair):
    _, p, q, _ = pair
    assume(_distinct_centroids(p, q))
    r = contact(p, q)  # no friction
    assume(r["touch"])
    a, g, _ = clip(*r["world"])
    fn = loading(a)
    slope = T * (A1 / L0 + 2.0 * A2 * a / L0 ** 3)
    assert np.hypot(*r["fa"]) == pytest.approx(fn, rel=1e-9, abs=slope * _area_tol(p, q))
    # the force on A forms an acute (or right) angle with the line from the overlap's
    # centroid to A's centroid (paper, before Eq. 10)
    # (a nested A has its centroid at the overlap's: no direction to keep, below 1e-9 of the size)
    da = r["pos"][0] - g
    if np.hypot(*da) > 1e-9 * _size(p, q):
        assert r["fa"] @ da >= -1e-9 * fn * np.hypot(*da) - 1e3 * EPS * fn * np.abs(g).max()
    # the torque is that of the force at the overlap's centroid
    assert r["ta"] == pytest.approx(cross2(g - r["pos"][0], r["fa"]), rel=1e-6,
                                    abs=1e-9 * fn * _size(p, q) + 1e3 * EPS * fn * np.abs(g).max())


@FORCES
@given(pairs(kinds=("random", "nested")), velocity, velocity, st.floats(-10.0, 10.0),
       st.floats(-10.0, 10.0), st.floats(0.01, 1.0))
def test_friction_is_bounded_tangential_and_dissipative(pair, va, vb, wa, wb, mu):
    """F = Fn n + Fs with Fs = -mu_k Fn (U_rel . U_s) U_s (Eqs. 5-9, 13): |Fs| <= mu_k Fn,
    Fs is perpendicular to n, and its power on the relative motion at the overlap's
    centroid is never positive."""
    _, p, q, _ = pair
    assume(_distinct_centroids(p, q))
    r0 = contact(p, q, vel=(va, vb), omega=(wa, wb), mu=0.0)
    r = contact(p, q, vel=(va, vb), omega=(wa, wb), mu=mu)
    assume(r["touch"])
    fn_vec = r0["fa"]
    fn = np.hypot(*fn_vec)
    fs = r["fa"] - fn_vec
    assert np.hypot(*fs) <= mu * fn * (1 + 1e-9)
    assert abs(fs @ fn_vec) <= 1e-9 * fn * fn
    _, g, _ = clip(*r["world"])
    pa, pb = r["pos"]
    ra, rb = g - pa, g - pb
    v_rel = (np.array(va) + wa * np.array([-ra[1], ra[0]])) - (np.array(vb) + wb * np.array([-rb[1], rb[0]]))
    # (fs is a difference of two forces of about fn: it carries their round-off)
    assert fs @ v_rel <= (1e-9 * np.hypot(*fs) + 1e2 * EPS * fn) * np.hypot(*v_rel)


def _chord(p, q):
    """Length of the chord P1P2 (farthest pair of boundary crossings), as pair_contact takes it."""
    out = np.zeros((MAXV, 2))
    m = boundary_crossings(p, len(p), q, len(q), out)
    pts = out[:m]
    if m < 2:
        return 0.0
    return max(np.hypot(*(pts[i] - pts[j])) for i in range(m) for j in range(i + 1, m))


def _generic(p, q, r, min_sin=1e-6):
    """A well-posed contact: no two edges (one of each polygon) parallel, a chord of at least
    1e-3 of the size, and the centroids clearly on either side of the shear line, so the
    rule 'push each block out of the overlap' is unambiguous (see the defects below)."""
    ep = np.roll(p, -1, axis=0) - p
    eq = np.roll(q, -1, axis=0) - q
    ep /= np.hypot(ep[:, 0], ep[:, 1])[:, None]
    eq /= np.hypot(eq[:, 0], eq[:, 1])[:, None]
    if np.abs(ep[:, None, 0] * eq[None, :, 1] - ep[:, None, 1] * eq[None, :, 0]).min() < min_sin:
        return False
    size = _size(p, q)
    if _chord(p, q) < 1e-3 * size:
        return False
    n = r["fa"] / np.hypot(*r["fa"])
    g = clip(p, q)[1]
    return (r["pos"][0] - g) @ n > 1e-3 * size and (r["pos"][1] - g) @ n < -1e-3 * size


@FORCES
@given(pairs(kinds=("random",), reach=1.2), st.floats(0.0, 1.0), velocity, st.floats(-10.0, 10.0))
def test_contact_force_does_not_depend_on_the_order_of_the_pair(pair, mu, vb, wb):
    """For a well-posed contact (see _generic), swapping A and B gives each block the same force."""
    _, p, q, _ = pair
    r0 = contact(p, q, mu=0.0)
    assume(r0["touch"] and r0["ratio"] > 1e-6 and _generic(p, q, r0))
    r = contact(p, q, vel=((0.0, 0.0), vb), omega=(0.0, wb), mu=mu)
    s = contact(q, p, vel=(vb, (0.0, 0.0)), omega=(wb, 0.0), mu=mu)
    f = np.hypot(*r["fa"])
    size = _size(p, q)
    tol = 1e-9 + 1e3 * EPS * (np.abs(np.vstack([p, q])).max() + size) / _chord(p, q)
    assert s["fb"] == pytest.approx(r["fa"], rel=0, abs=tol * f)
    assert s["fa"] == pytest.approx(r["fb"], rel=0, abs=tol * f)
    assert s["tb"] == pytest.approx(r["ta"], rel=0, abs=tol * f * size * 10)
    assert s["ta"] == pytest.approx(r["tb"], rel=0, abs=tol * f * size * 10)


@FORCES
@given(pairs(kinds=("random",), reach=1.2), st.floats(0.0, 2 * math.pi), st.floats(0.0, 2 * math.pi),
       st.floats(0.0, 2 * math.pi), velocity, st.floats(-10.0, 10.0))
def test_contact_force_is_objective(pair, theta, ang_a, ang_b, vb, wb):
    """Turning the whole configuration (positions, velocities and the blocks' own angles,
    through world_vertices) turns the forces with it and leaves the torques unchanged."""
    _, p, q, _ = pair
    r0 = contact(p, q)
    assume(r0["touch"] and r0["ratio"] > 1e-6 and _generic(p, q, r0))
    r = contact(p, q, vel=((0.0, 0.0), vb), omega=(0.0, wb), mu=0.3)
    c, s = math.cos(theta), math.sin(theta)
    rotm = np.array([[c, -s], [s, c]])
    org = p[0].copy()
    p2, q2 = [np.ascontiguousarray((x - org) @ rotm.T + org) for x in (p, q)]
    r2 = contact(p2, q2, vel=((0.0, 0.0), rotm @ np.array(vb)), omega=(0.0, wb), mu=0.3, angles=(ang_a, ang_b))
    assert r2["touch"]
    f = np.hypot(*r["fa"])
    size = _size(p, q)
    tol = 1e-9 + 1e4 * EPS * (np.abs(np.vstack([p, q])).max() + size) / _chord(p, q)
    assert r2["fb"] == pytest.approx(rotm @ r["fb"], rel=0, abs=tol * f)
    assert r2["ta"] == pytest.approx(r["ta"], rel=0, abs=tol * f * size * 10)
    assert r2["tb"] == pytest.approx(r["tb"], rel=0, abs=tol * f * size * 10)


# ----------------------------------------------------------------------------- found defects
#
# Three kinds of pair that once showed defects of pair_contact's choice of the normal:
# no crossings with coinciding centroids (NaN), a nested block flipped by a round-off
# orientation test, and faces collinear only up to round-off (a spurious crossing).

def _regular(n, radius, rot=0.0, centre=(0.0, 0.0)):
    a = rot + 2 * math.pi * np.arange(n) / n
    return np.ascontiguousarray(np.column_stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)]))


def _raw_contact(shape_a, shape_b, pos_a, pos_b):
    """pair_contact on block-frame shapes (offsets from the reference points) at given positions."""
    shapes = [np.ascontiguousarray(shape_a, dtype=float), np.ascontiguousarray(shape_b, dtype=float)]
    position = np.array([pos_a, pos_b], dtype=float)
    return pair_contact(0, 1, 0.0, 0.0, 0.0, position, np.array([[1.0, 0.0], [1.0, 0.0]]), np.zeros((2, 2)),
                        np.zeros(2), np.array([np.hypot(*s.T).max() for s in shapes]),
                        np.array([shoelace(s)[0] for s in shapes]), np.array([0, len(shapes[0]), len(shapes[0]) + len(shapes[1])], dtype=np.int64),
                        np.vstack(shapes), T, A1, A2, L0, KFAC, 0.0, np.zeros((4, MAXV, 2)), np.zeros((MAXV, 2)))


def test_concentric_nested_polygons_get_a_finite_force():
    outer, inner = _regular(6, 1.0), _regular(6, 0.5, rot=0.3)
    r = _raw_contact(outer, inner, (0.25, -0.5), (0.25, -0.5))
    assert r[0]
    assert all(math.isfinite(v) for v in r[1:])
    # a force of the loading-curve magnitude (any direction will do), in balance
    assert math.hypot(r[1], r[2]) == pytest.approx(loading(shoelace(inner)[0]), rel=1e-9)


def test_force_on_a_nested_block_does_not_depend_on_the_order_of_the_pair():
    flips = 0
    for k in range(100):
        rng = np.random.default_rng(k)
        outer = _regular(6, 1.0, rng.uniform(0.0, 6.0))
        inner = _regular(5, 0.2, rng.uniform(0.0, 6.0), rng.uniform(-0.3, 0.3, 2))
        inner_first = contact(inner, outer)
        inner_second = contact(outer, inner)
        f1, f2 = inner_first["fa"], inner_second["fb"]
        assert inner_first["touch"] and inner_second["touch"]
        # the inner block is pushed away from the outer one's centroid, whichever it is
        away = inner_first["pos"][0] - inner_first["pos"][1]
        if not (f1 @ away > 0 and f2 @ away > 0):
            flips += 1
    assert flips == 0, f"{flips} of 100 nested pairs push the inner block the wrong way in one order"


def test_side_by_side_squares_at_any_angle_are_pushed_apart_along_their_common_normal():
    """Unit squares A = [0,1]^2 and B = A shifted by 1 - delta along x, both turned by theta:
    the overlap is a delta x 1 strip whose chord joins the midpoints of the shared top and
    bottom faces, so the force on B is along e = (cos theta, sin theta). Whatever chord the
    kernel picks among the real crossings, the direction is off by at most atan(delta)."""
    unit = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    worst = 0.0
    for delta in (1e-3, 1e-5):
        for theta in np.linspace(0.0, 2 * math.pi, 101)[:-1]:
            c, s = math.cos(theta), math.sin(theta)
            turn = np.array([[c, s], [-s, c]])
            a = np.ascontiguousarray(unit @ turn)
            b = np.ascontiguousarray((unit + [1.0 - delta, 0.0]) @ turn)
            e = np.array([c, s])
            for r, fb in ((contact(a, b), "fb"), (contact(b, a), "fa")):
                f = r[fb] / np.hypot(*r[fb])
                worst = max(worst, math.degrees(math.acos(max(-1.0, min(1.0, f @ e)))) - math.degrees(delta))
    assert worst < 1e-3, f"force direction off by up to {worst:.3g} degrees"


# ----------------------------------------------------------------------------- found by the properties above

def _loop_contact(pa, pb):
    """The force on B from `compute_contact_forces`, the kernel of the candidate pairs."""
    r = contact(pa, pb)
    position = r["pos"]
    shapes = [w - c for w, c in zip(r["world"], position)]
    shape_ptr = np.array([0, len(pa), len(pa) + len(pb)], dtype=np.int64)
    radius = np.array([np.hypot(*s.T).max() * (1 + 1e-12) for s in shapes])
    force = np.zeros((1, 2))
    compute_contact_forces(0, 1, np.array([0]), np.array([1]), np.zeros(1), np.zeros(2), np.zeros(1), np.zeros(1),
                           np.zeros((1, 0)), position, np.array([[1.0, 0.0], [1.0, 0.0]]), np.zeros((2, 2)), np.zeros(2),
                           radius, r["area"], shape_ptr, np.ascontiguousarray(np.vstack(shapes)), T, A1, A2, L0, KFAC,
                           0.0, False, 0.0, 0.0, force, np.zeros(1), np.zeros(1), np.zeros((4, MAXV, 2)), np.zeros(1, dtype=np.int8))
    return force[0]


def test_every_crossing_counts_for_the_chord():
    """Two pentagons whose boundaries cross ten times: the chord is the farthest pair of all
    ten (a buffer of eight once dropped two, and which two depended on the pair's order)."""
    p = np.array([[0.54030231, 0.84147098], [-0.63332387, 0.77388686], [-0.93171798, -0.3631826],
                  [0.05749049, -0.99834605], [0.96724906, -0.25382919]])
    q = np.array([[1.125, 0.0], [0.43401699, 0.95105652], [-0.68401699, 0.58778525],
                  [-0.68401699, -0.58778525], [0.43401699, -0.95105652]])
    r, s = contact(p, q), contact(q, p)
    out = np.zeros((MAXV, 2))
    m = boundary_crossings(*(x for w in r["world"] for x in (w, len(w))), out)
    assert m == 10
    # and the loop over candidate pairs (its own crossing buffer) agrees
    fb = _loop_contact(p, q)
    assert fb == pytest.approx(r["fb"], rel=1e-12)
    i, j = max(((i, j) for i in range(m) for j in range(i + 1, m)), key=lambda ij: np.hypot(*(out[ij[0]] - out[ij[1]])))
    chord = out[i] - out[j]
    assert abs(r["fa"] @ chord) <= 1e-12 * np.hypot(*r["fa"]) * np.hypot(*chord)
    assert s["fb"] == pytest.approx(r["fa"], rel=1e-12) and s["fa"] == pytest.approx(r["fb"], rel=1e-12)


def test_a_crossing_lost_at_a_vertex_on_an_edge_is_recovered():
    """q's vertex lies on p's edge up to the round-off of the block frames: the two crossings
    there can both be lost, leaving one; the vertex stands in for them, so the normal is
    perpendicular to the chord and pushes A out of the overlap (it once fell back to the
    centroid line, 97 degrees off)."""
    p = np.array([[-31.6227766, 31.6227766], [31.6227766, 31.6227766], [0.0, 34.78505426]])
    q = np.array([[-419.14227839, 187.57068608], [131.59718446, -255.92231733], [347.2560049, -157.22442899],
                  [0.0, 31.6227766]])
    r = contact(p, q)
    out = np.zeros((MAXV, 2))
    pw, qw = r["world"]
    assert boundary_crossings(pw, 3, qw, 4, out) == 1  # the case itself: one crossing survives
    chord = np.array([0.0, 31.6227766]) - out[0]
    fa = r["fa"] / np.hypot(*r["fa"])
    assert abs(fa @ chord) <= 1e-6 * np.hypot(*chord)
    _, g, _ = clip(pw, qw)
    assert fa @ (r["pos"][0] - g) > 0.3 * np.hypot(*(r["pos"][0] - g))


def test_equally_long_chords_do_not_depend_on_the_pair_order():
    """A square and the square turned by 90 degrees about another centre cross at eight points
    with two farthest pairs equally far apart: the tie goes to the chord most nearly
    perpendicular to the centroid line, whichever block is A."""
    p = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    q = np.array([[-0.39815702, -1.1070081], [1.3570081, -0.14815702], [0.39815702, 1.6070081],
                  [-1.3570081, 0.64815702]])
    r, s = contact(p, q), contact(q, p)
    assert s["fb"] == pytest.approx(r["fa"], rel=1e-9) and s["fa"] == pytest.approx(r["fb"], rel=1e-9)
