"""Contacts: exact convex overlap, detection, and the area-based force law (paper §2.3, Eqs. 5-13)."""

import math

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection

from pdem.kernels import geometry as G
from pdem.kernels.contacts import build_candidates, normal_force
from pdem.kernels.geometry import (MAXV, boundary_crossings, clip_convex, convex_separated,
                                   polygon_area_centroid)


def _buf():
    return np.zeros((MAXV, 2)), np.zeros((MAXV, 2))


def overlap(p, q):
    """(area, centroid) of p ∩ q from the kernels."""
    out, tmp = _buf()
    m = clip_convex(np.ascontiguousarray(p), len(p), np.ascontiguousarray(q), len(q), out, tmp)
    a, cx, cy = polygon_area_centroid(out, m)
    return a, np.array([cx, cy])


def _halfspaces(poly):
    """Rows (n, c) with n . x + c <= 0 inside a CCW convex polygon."""
    e = np.roll(poly, -1, axis=0) - poly
    n = np.stack([e[:, 1], -e[:, 0]], axis=1)  # outward normals
    return np.column_stack([n, -np.einsum("ij,ij->i", n, poly)])


def reference_overlap(p, q):
    """Independent p ∩ q: scipy's half-space intersection about a Chebyshev centre."""
    hs = np.vstack([_halfspaces(p), _halfspaces(q)])
    norm = np.hypot(hs[:, 0], hs[:, 1])
    res = linprog([0, 0, -1], A_ub=np.column_stack([hs[:, :2], norm]), b_ub=-hs[:, 2],
                  bounds=[(None, None), (None, None), (0, None)])
    if res.status != 0 or res.x[2] <= 1e-12:
        return 0.0, None
    pts = HalfspaceIntersection(hs, res.x[:2]).intersections
    hull = ConvexHull(pts)
    v = pts[hull.vertices]  # CCW in 2D
    x, y = v[:, 0], v[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cr = x * yn - xn * y
    a = 0.5 * cr.sum()
    return hull.volume, np.array([((x + xn) * cr).sum(), ((y + yn) * cr).sum()]) / (6 * a)


def random_convex(rng, center, radius, n):
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    r = radius * rng.uniform(0.5, 1.0, n)
    pts = np.column_stack([center[0] + r * np.cos(ang), center[1] + r * np.sin(ang)])
    return pts[ConvexHull(pts).vertices]


def rect(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


# ----------------------------------------------------------------------------- exact overlap

@pytest.mark.parametrize("a,b", [((0, 0, 2, 1), (1.5, 0.25, 4, 3)), ((0, 0, 3, 3), (1, 1, 2, 2)),
                                 ((-1, -2, 1, 0.5), (0.3, -3, 0.9, 5))])
def test_overlap_of_rectangles(a, b):
    x0, y0 = max(a[0], b[0]), max(a[1], b[1])
    x1, y1 = min(a[2], b[2]), min(a[3], b[3])
    area, c = overlap(rect(*a), rect(*b))
    assert area == pytest.approx((x1 - x0) * (y1 - y0), rel=1e-14)
    assert c == pytest.approx([(x0 + x1) / 2, (y0 + y1) / 2], rel=1e-14, abs=1e-15)


def test_overlap_of_random_convex_polygons_matches_reference():
    rng = np.random.default_rng(42)
    hits = 0
    for trial in range(60):
        p = random_convex(rng, rng.uniform(-1, 1, 2), rng.uniform(0.5, 2), rng.integers(3, 13))
        q = random_convex(rng, rng.uniform(-1, 1, 2), rng.uniform(0.5, 2), rng.integers(3, 13))
        a_pq, c_pq = overlap(p, q)
        a_qp, c_qp = overlap(q, p)
        ref_a, ref_c = reference_overlap(p, q)
        scale = min(ConvexHull(p).volume, ConvexHull(q).volume)
        assert a_pq == pytest.approx(ref_a, rel=1e-9, abs=1e-12 * scale)
        assert a_qp == pytest.approx(a_pq, rel=1e-12, abs=1e-14 * scale)
        if ref_a > 1e-6 * scale:
            hits += 1
            assert c_pq == pytest.approx(ref_c, rel=1e-8, abs=1e-9)
            assert c_qp == pytest.approx(c_pq, rel=1e-10, abs=1e-12)
            assert not convex_separated(p, len(p), q, len(q))
    assert hits > 20


def test_overlap_of_a_polygon_with_itself():
    rng = np.random.default_rng(5)
    p = random_convex(rng, (0.3, -0.2), 1.0, 9)
    area, c = overlap(p, p.copy())
    ref_area, ref_c = reference_overlap(p, p)
    assert area == pytest.approx(ConvexHull(p).volume, rel=1e-12)
    assert area == pytest.approx(ref_area, rel=1e-12)
    assert c == pytest.approx(ref_c, abs=1e-12)


@pytest.mark.parametrize("gap", [0.0, 1e-9, 0.5])
def test_separated_and_touching_squares_do_not_overlap(gap):
    p, q = rect(0, 0, 1, 1), rect(1 + gap, 0.2, 2 + gap, 1.2)
    assert convex_separated(p, 4, q, 4) and convex_separated(q, 4, p, 4)
    area, _ = overlap(p, q)
    assert area == 0.0
    # corner-to-corner touching
    r = rect(1 + gap, 1 + gap, 2, 2)
    assert convex_separated(p, 4, r, 4)
    assert overlap(p, r)[0] == 0.0


def test_separating_axis_on_rotated_squares():
    # diamond whose left corner is 0.01 away from the square's right face: separated, but the
    # axis-aligned bounding boxes overlap
    h = math.sqrt(0.5)
    d = np.array([[1.01, 0.5], [1.01 + h, 0.5 - h], [1.01 + 2 * h, 0.5], [1.01 + h, 0.5 + h]])
    assert convex_separated(rect(0, 0, 1, 1), 4, d, 4)
    d2 = d - [0.02, 0.0]
    assert not convex_separated(rect(0, 0, 1, 1), 4, d2, 4)


@pytest.mark.skipif(not hasattr(G, "convex_distance"), reason="no convex_distance kernel")
def test_convex_distance_never_overestimates_the_gap():
    rng = np.random.default_rng(9)
    assert G.convex_distance(rect(0, 0, 1, 1), 4, rect(1.3, 0.2, 2, 1), 4) == pytest.approx(0.3, rel=1e-14)
    assert G.convex_distance(rect(0, 0, 1, 1), 4, rect(1.3, 1.4, 2, 2), 4) == pytest.approx(0.5, rel=1e-14)
    assert G.convex_distance(rect(0, 0, 1, 1), 4, rect(0.5, 0.5, 2, 2), 4) == 0.0
    for _ in range(40):
        p = random_convex(rng, (0.0, 0.0), 1.0, rng.integers(3, 10))
        q = random_convex(rng, rng.uniform(-3, 3, 2), 1.0, rng.integers(3, 10))
        d = G.convex_distance(p, len(p), q, len(q))
        # dense samples of both boundaries give an upper bound on the distance
        s = np.linspace(0, 1, 400)[:, None]
        bp = np.vstack([a + s * (b - a) for a, b in zip(p, np.roll(p, -1, 0))])
        bq = np.vstack([a + s * (b - a) for a, b in zip(q, np.roll(q, -1, 0))])
        from scipy.spatial import cKDTree
        sampled = cKDTree(bq).query(bp)[0].min()
        if reference_overlap(p, q)[0] > 0:
            assert d == 0.0
        else:
            assert d <= sampled + 1e-12
            assert d >= sampled - 0.02


def test_boundary_crossings_of_a_corner_in_a_face():
    h = math.sqrt(0.5)
    dep = 0.05
    d = np.array([[1 - dep, 0.5], [1 - dep + h, 0.5 - h], [1 - dep + 2 * h, 0.5], [1 - dep + h, 0.5 + h]])
    out = np.zeros((8, 2))
    m = boundary_crossings(rect(0, 0, 1, 1), 4, d, 4, out)
    assert m == 2
    pts = out[:m][np.argsort(out[:m, 1])]
    assert pts.ravel() == pytest.approx([1.0, 0.5 - dep, 1.0, 0.5 + dep], abs=1e-14)


# ----------------------------------------------------------------------------- detection

def test_candidates_match_brute_force():
    rng = np.random.default_rng(1)
    n = 300
    pos = rng.uniform(0, 1, (n, 2))
    rad = rng.uniform(0.01, 0.04, n)
    gid = rng.permutation(n).astype(np.int64)
    skin = 0.005
    none = np.zeros(0, np.int64)
    out_a, out_b = np.empty(20 * n, np.int32), np.empty(20 * n, np.int32)
    m = build_candidates(n, n, pos, rad, gid, skin, n, none, out_a, out_b)
    assert m > 0
    got = {(int(a), int(b)) for a, b in zip(out_a[:m], out_b[:m])}
    assert len(got) == m
    want = set()
    for i in range(n):
        for j in range(n):
            if gid[j] > gid[i] and np.hypot(*(pos[j] - pos[i])) < rad[i] + rad[j] + skin:
                want.add((i, j))
    assert got == want
    # too small an output buffer: the count needed comes back negative
    small_a, small_b = np.empty(3, np.int32), np.empty(3, np.int32)
    assert build_candidates(n, n, pos, rad, gid, skin, n, none, small_a, small_b) == -m
    # blocks from n_owned on are ghosts (no pair of two), and bonded pairs are left out
    owned = 200
    pairs = sorted(want)
    bonded = np.sort(np.array([gid[i] * n + gid[j] for i, j in pairs[::3]], dtype=np.int64))
    m = build_candidates(n, owned, pos, rad, gid, skin, n, bonded, out_a, out_b)
    got = {(int(a), int(b)) for a, b in zip(out_a[:m], out_b[:m])}
    assert got == {(i, j) for i, j in pairs[1::3] + pairs[2::3] if i < owned or j < owned}


# ----------------------------------------------------------------------------- force law

T, A1, A2, L0, K = 0.5, 2.0e9, 3.0e12, 0.0254, 2.5


def loading(area, fres=0.0):
    return fres + T * (A1 * area / L0 + A2 * area ** 2 / L0 ** 3)


@pytest.mark.parametrize("fres", [0.0, 1.5e5])
def test_loading_curve(fres):
    amax = fnmax = 0.0
    for area in np.linspace(1e-6, 4e-4, 9):
        fn, amax, fnmax = normal_force(area, amax, fnmax, fres, T, A1, A2, L0, K)
        assert fn == pytest.approx(loading(area, fres), rel=1e-14)
        assert amax == area and fnmax == fn


@pytest.mark.parametrize("fres", [0.0, 1.5e5])
def test_unloading_and_reloading(fres):
    a_max = 3e-4
    fn_max, am, fm = normal_force(a_max, 0.0, 0.0, fres, T, A1, A2, L0, K)
    assert am == a_max and fm == fn_max == pytest.approx(loading(a_max, fres), rel=1e-14)
    # slope of the loading curve at A_max, by central differences
    h = 1e-9
    slope = (loading(a_max + h) - loading(a_max - h)) / (2 * h)
    a_zero = a_max - fn_max / (K * slope)
    assert 0.0 < a_zero < a_max  # with K > 1 the force vanishes before the overlap does
    for area in np.linspace(a_max, 0.0, 13)[1:-1]:
        fn, am2, fm2 = normal_force(area, am, fm, fres, T, A1, A2, L0, K)
        expect = max(0.0, fn_max - K * (a_max - area) * slope)
        assert fn == pytest.approx(expect, rel=1e-7, abs=1e-9 * fn_max)
        assert fn < loading(area, fres) or area == a_max
        assert (am2, fm2) == (am, fm)  # history unchanged while unloading
        if area < a_zero:
            assert fn == 0.0
    # reloading from below A_max retraces the unloading line...
    for area in (0.5 * (a_zero + a_max), 0.999 * a_max):
        fn, am2, fm2 = normal_force(area, am, fm, fres, T, A1, A2, L0, K)
        assert fn == pytest.approx(fn_max - K * (a_max - area) * slope, rel=1e-7)
        assert am2 == a_max
    # ...and past A_max follows the loading curve again, with a new A_max
    fn, am2, fm2 = normal_force(1.2 * a_max, am, fm, fres, T, A1, A2, L0, K)
    assert fn == pytest.approx(loading(1.2 * a_max, fres), rel=1e-14)
    assert am2 == 1.2 * a_max and fm2 == fn


def test_linear_law_with_k_one_is_elastic():
    am = fm = 0.0
    fn, am, fm = normal_force(2e-4, am, fm, 0.0, T, A1, 0.0, L0, 1.0)
    for area in (1.5e-4, 1e-4, 1e-6):
        f2, _, _ = normal_force(area, am, fm, 0.0, T, A1, 0.0, L0, 1.0)
        assert f2 == pytest.approx(T * A1 * area / L0, rel=1e-12)


# ----------------------------------------------------------------------------- contact forces

DEP = 0.05  # penetration of the diamond's corner into the square's right face


def diamond(x_left, y=0.5):
    """Unit square rotated by 45 degrees, left corner at (x_left, y)."""
    h = math.sqrt(0.5)
    return np.array([[x_left, y], [x_left + h, y - h], [x_left + 2 * h, y], [x_left + h, y + h]])


@pytest.fixture
def corner_sim(pair_sim, shapes):
    """A unit square A and a diamond B pressing a corner into A's right face (no bond)."""

    def make(*overrides, swap=False, velocity_b=(0.0, 0.0), omega_b=0.0):
        polys = [shapes.square(0.0, 0.0), diamond(1.0 - DEP)]
        if swap:
            polys = polys[::-1]
        sim = pair_sim("solver.time_step=1e-12", *overrides, bonded=False, polys=polys)
        ib = 0 if swap else 1
        vel = np.zeros((2, 2))
        vel[ib] = velocity_b
        om = np.zeros(2)
        om[ib] = omega_b
        shapes.set_state(sim, velocity=vel, angular_velocity=om)
        return sim, 1 - ib, ib

    return make


def _contact_normal_force(sim, area):
    c = sim.job.contact
    return sim.job.specimen.thickness * (c.a1 * area / c.reference_length
                                         + c.a2 * area ** 2 / c.reference_length ** 3)


def test_overlap_pushes_the_blocks_apart(corner_sim):
    sim, ia, ib = corner_sim()
    assert sim.model.ifaces.n == 0
    sim.step()
    assert sim.n_touch == 1
    fn = _contact_normal_force(sim, DEP * DEP)  # the overlap is a right triangle of area DEP^2
    f = sim.force
    assert f[ia] == pytest.approx([-fn, 0.0], rel=1e-12, abs=1e-9 * fn)
    assert f[ib] == pytest.approx([fn, 0.0], rel=1e-12, abs=1e-9 * fn)
    # the force acts through both centroids' line: no moment
    assert np.abs(sim.torque).max() < 1e-9 * fn
    # force on A points away from B
    pos = sim.model.blocks.position
    assert np.dot(f[ia], pos[ia] - pos[ib]) > 0


def test_contact_force_does_not_depend_on_block_order(corner_sim):
    sim1, ia1, ib1 = corner_sim(velocity_b=(0.3, 1.0), omega_b=0.7)
    sim2, ia2, ib2 = corner_sim(swap=True, velocity_b=(0.3, 1.0), omega_b=0.7)
    sim1.step()
    sim2.step()
    assert sim2.force[ia2] == pytest.approx(sim1.force[ia1], rel=1e-12)
    assert sim2.force[ib2] == pytest.approx(sim1.force[ib1], rel=1e-12)
    assert sim2.torque[ia2] == pytest.approx(sim1.torque[ia1], rel=1e-9, abs=1e-6)
    assert sim2.torque[ib2] == pytest.approx(sim1.torque[ib1], rel=1e-9, abs=1e-6)


@pytest.mark.parametrize("mu", [0.3, 0.6])
@pytest.mark.parametrize("v", [1.0, -2.0])
def test_friction_opposes_sliding_along_the_chord(corner_sim, mu, v):
    sim, ia, ib = corner_sim(f"contact.friction={mu}", velocity_b=(0.0, v))
    sim.step()
    fn = _contact_normal_force(sim, DEP * DEP)
    f = sim.force
    # B slides along the chord (y): friction on B opposes its motion, magnitude mu Fn
    assert f[ib] == pytest.approx([fn, -math.copysign(mu * fn, v)], rel=1e-12)
    assert f[ia] == pytest.approx(-f[ib], rel=1e-14)
    # moments of the friction force about each centroid (it acts at the overlap centroid)
    gx = 1.0 - DEP / 3.0
    pos = sim.model.blocks.position
    assert sim.torque[ia] == pytest.approx((gx - pos[ia, 0]) * f[ia, 1], rel=1e-9)
    assert sim.torque[ib] == pytest.approx((gx - pos[ib, 0]) * f[ib, 1], rel=1e-9)
    # the total moment about the origin balances
    m = sum(pos[i, 0] * f[i, 1] - pos[i, 1] * f[i, 0] + sim.torque[i] for i in range(2))
    assert abs(m) < 1e-9 * fn


def test_friction_takes_the_chord_component_of_the_sliding_direction(corner_sim):
    mu = 0.4
    sim, ia, ib = corner_sim(f"contact.friction={mu}", velocity_b=(-1.0, 1.0))
    sim.step()
    fn = _contact_normal_force(sim, DEP * DEP)
    # Fs = mu Fn (U_rel . U_s) U_s: the relative velocity is at 45 degrees to the chord
    assert sim.force[ib] == pytest.approx([fn, -mu * fn / math.sqrt(2.0)], rel=1e-12)


def test_spin_counts_in_the_sliding_velocity(corner_sim):
    mu = 0.3
    # B spinning counter-clockwise: its material at the overlap (left of its centroid) moves -y
    sim, ia, ib = corner_sim(f"contact.friction={mu}", omega_b=2.0)
    sim.step()
    fn = _contact_normal_force(sim, DEP * DEP)
    assert sim.force[ib] == pytest.approx([fn, mu * fn], rel=1e-12)


def test_no_friction_without_sliding(corner_sim):
    sim, ia, ib = corner_sim("contact.friction=0.5")
    sim.step()
    assert sim.force[ib, 1] == 0.0


def test_history_is_released_when_the_blocks_separate(corner_sim, shapes):
    sim, ia, ib = corner_sim()
    sim.step()
    fn0 = sim.force[ib, 0]
    # pull B back to half the overlap: unloading line, far below the loading curve
    pos = sim.model.blocks.position.copy()
    pos[ib, 0] += DEP / 2
    shapes.set_state(sim, position=pos, velocity=np.zeros((2, 2)), angular_velocity=np.zeros(2))
    sim.step()
    f_unload = sim.force[ib, 0]
    assert 0.0 <= f_unload < _contact_normal_force(sim, (DEP / 2) ** 2) < fn0
    # separate, then come back to half the overlap: fresh loading curve
    pos[ib, 0] += DEP
    shapes.set_state(sim, position=pos)
    sim.step()
    assert sim.n_touch == 0 and np.all(sim.force == 0.0)
    pos[ib, 0] -= DEP
    shapes.set_state(sim, position=pos)
    sim.step()
    assert sim.force[ib, 0] == pytest.approx(_contact_normal_force(sim, (DEP / 2) ** 2), rel=1e-10)


def test_aligned_squares_pushed_together_get_a_horizontal_force(pair_sim, shapes):
    """Two side-by-side squares with collinear top and bottom edges (the outline row of any
    specimen) overlapping by 0.1: the configuration is mirror-symmetric about y = 1/2, so the
    contact force must be horizontal and make no moment."""
    sim = pair_sim("solver.time_step=1e-12", bonded=False, polys=[shapes.square(0, 0), shapes.square(0.9, 0)])
    sim.step()
    f = sim.force
    assert abs(f[1, 1]) < 1e-9 * abs(f[1, 0])
    assert np.abs(sim.torque).max() < 1e-9 * abs(f[1, 0])


def _restitution_squared(k):
    """Energy returned / energy stored for a corner pressing into a face (A = delta^2) under the
    linear area law F = c A with the unloading line of slope K c (Eq. 12), by hand:
    loading stores c d^3 / 3; unloading returns c [(1 - K) d^2 (d - d0) + K (d^3 - d0^3) / 3],
    with the force vanishing at d0 = d sqrt(1 - 1/K)."""
    r = math.sqrt(1.0 - 1.0 / k)
    return 3.0 * ((1.0 - k) * (1.0 - r) + k * (1.0 - r ** 3) / 3.0)


@pytest.mark.parametrize("k", [1.0, 2.5, 4.0])
def test_bounce_loses_what_the_unloading_law_says(pair_sim, shapes, k):
    sim = pair_sim("contact.a1=1e9", "contact.a2=0", f"contact.unloading_factor={k}", bonded=False,
                   polys=[shapes.square(0.0, 0.0), diamond(1.001)])
    v0 = 1.0
    shapes.set_state(sim, velocity=np.array([[v0, 0.0], [-v0, 0.0]]))
    ke0 = sim.model.blocks.mass[0] * v0 ** 2
    touched = False
    for _ in range(5000):
        sim.step()
        touched = touched or sim.n_touch > 0
        if touched and sim.n_touch == 0:
            break
    assert touched and sim.n_touch == 0
    s = sim.sample()
    assert s["kinetic_energy"] / ke0 == pytest.approx(_restitution_squared(k), rel=2e-3, abs=1e-6)
    # what the blocks lost is booked as contact energy, to round-off
    assert s["kinetic_energy"] + s["contact_energy"] == pytest.approx(ke0, rel=1e-12)
    v = sim.model.blocks.velocity
    assert v[0, 0] < 0 < v[1, 0] and v[0, 0] == pytest.approx(-v[1, 0], rel=1e-12)
    assert np.abs(sim.model.blocks.angular_velocity).max() < 1e-12


@pytest.mark.parametrize("platens,mu", [("lubricated", 0.0), ("frictional", 0.4)])
def test_platen_contact(platens, mu):
    from pdem.config import default_job
    from pdem.run.simulation import Simulation
    from pdem.specimen.assembly import Assembly
    asm = Assembly.from_polygons([rect(0, 0, 1, 1)], np.zeros((0, 2), dtype=np.int64), np.zeros((0, 2, 2)))
    job = default_job(overrides=["solver.damping=0", f'loading.platens="{platens}"',
                                 f"loading.platen_friction={mu}", "solver.time_step=1e-12"])
    sim = Simulation(job, assembly=asm)
    dep = 0.01
    sim.model.platens.level[:] = [dep, 1.0 - 2 * dep]
    sim.model.blocks.velocity[0] = [0.5, 0.0]
    sim.step()
    c = job.contact
    t = job.specimen.thickness
    fn = lambda a: t * (c.a1 * a / c.reference_length + c.a2 * a * a / c.reference_length ** 3)  # noqa: E731
    fb, ft = fn(dep), fn(2 * dep)
    # (fx, fy) from the bottom platen, then from the top one
    assert sim.plat_force[0] == pytest.approx([-mu * fb, fb, -mu * ft, -ft], rel=1e-12)
    # moments about the centroid: the platens push at the overlaps' centroids
    # (bottom overlap centroid at y = dep / 2, top one at y = 1 - dep; centroid at y = 1/2)
    tq = -(dep / 2 - 0.5) * (-mu * fb) - (0.5 - dep) * (-mu * ft)
    assert sim.torque[0] == pytest.approx(tq, rel=1e-9)  # the block's only forces are the platens'
    s = sim.sample()
    assert s["force_bottom"] == pytest.approx(fb, rel=1e-12)
    assert s["force_top"] == pytest.approx(ft, rel=1e-12)
    assert s["stress"] == pytest.approx(0.5 * (fb + ft) / (1.0 * t), rel=1e-12)
