"""Aggregate cores and the connected-state interface geometry (paper §2.2, Eq. 1)."""

import math

import numpy as np
import pytest

from pdem.config import default_job
from pdem.specimen.generate import make_assembly
from pdem.specimen.interfaces import block_pair_geometry, spring_offsets
from pdem.specimen.polygons import properties

CA, CB = np.array([[0.5, 0.5]]), np.array([[1.5, 0.5]])
P, Q = np.array([[1.0, 0.0]]), np.array([[1.0, 1.0]])


def _hand_two_squares(f):
    """Paste region of the two unit squares, worked out by hand.

    Cores are the squares scaled by s = sqrt(f) about (0.5, 0.5) and (1.5, 0.5): A's core edge
    is x = 0.5 + s/2, B's is x = 1.5 - s/2. The region P-A1-A2-Q-B2-B3 is two trapezoids with
    parallel sides 1 (PQ) and s (core edge) and height (1 - s)/2.
    """
    s = math.sqrt(f)
    a_edge, b_edge = 0.5 + 0.5 * s, 1.5 - 0.5 * s
    length = b_edge - a_edge
    trapezoid = 0.5 * (1.0 + s) * (1.0 - a_edge)
    paste = 2.0 * trapezoid
    return dict(length=length, paste=paste, width=paste / length)


@pytest.mark.parametrize("f", [0.5, 0.75, 0.9])
def test_two_squares_by_hand(f):
    hand = _hand_two_squares(f)
    s = math.sqrt(f)
    assert hand["length"] == pytest.approx(1.0 - s, rel=1e-15)
    geo = block_pair_geometry(CA, CB, P, Q, f)
    assert geo["length"][0] == pytest.approx(hand["length"], rel=1e-13)
    assert geo["paste_area"][0] == pytest.approx(hand["paste"], rel=1e-13)
    assert geo["width"][0] == pytest.approx(hand["width"], rel=1e-13)
    assert geo["width"][0] == pytest.approx((1.0 + s) / 2.0, rel=1e-13)
    # shear line through the midpoints of A1B3 and A2B2: the line x = 1, centred at y = 1/2
    assert geo["center"][0] == pytest.approx([1.0, 0.5], abs=1e-15)
    t = geo["tangent"][0]
    assert abs(t[0]) < 1e-15 and abs(abs(t[1]) - 1.0) < 1e-15
    # the normal (-t_y, t_x) points from A to B
    assert -t[1] > 0


@pytest.mark.parametrize("f", [0.6, 0.75])
def test_pair_geometry_is_symmetric_in_a_and_b(f):
    g1 = block_pair_geometry(CA, CB, P, Q, f)
    g2 = block_pair_geometry(CB, CA, Q, P, f)
    for key in ("length", "width", "paste_area", "center"):
        assert g2[key] == pytest.approx(g1[key], rel=1e-13, abs=1e-15)
    # from B's side the normal points from B to A
    assert g2["tangent"] == pytest.approx(-g1["tangent"], abs=1e-15)


def _triangle_area(c, p, q):
    u, v = p - c, q - c
    return 0.5 * np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])


def _distance_to_line(c, p, q):
    t = q - p
    t = t / np.hypot(t[:, 0], t[:, 1])[:, None]
    r = c - p
    return np.abs(r[:, 0] * t[:, 1] - r[:, 1] * t[:, 0])


@pytest.fixture(scope="module")
def voronoi_specimen():
    return make_assembly(default_job(overrides=["specimen.n_blocks=211"]))


@pytest.mark.parametrize("f", [0.75, 0.5])
def test_pair_geometry_of_a_voronoi_specimen(voronoi_specimen, f):
    asm = voronoi_specimen
    s = math.sqrt(f)
    ca, cb = asm.centroid[asm.pairs[:, 0]], asm.centroid[asm.pairs[:, 1]]
    p, q = asm.edges[:, 0], asm.edges[:, 1]
    geo = block_pair_geometry(ca, cb, p, q, f)
    # the core edge of each cell is the shared edge scaled about the centroid: the band between
    # them is (1 - f) of the triangle (centroid, P, Q), on each side
    paste = (1.0 - f) * (_triangle_area(ca, p, q) + _triangle_area(cb, p, q))
    assert geo["paste_area"] == pytest.approx(paste, rel=1e-10)
    length = (1.0 - s) * (_distance_to_line(ca, p, q) + _distance_to_line(cb, p, q))
    assert geo["length"] == pytest.approx(length, rel=1e-10)
    assert geo["width"] * geo["length"] == pytest.approx(geo["paste_area"], rel=1e-12)
    # tangent is the shared edge's direction, and the normal points from A to B
    t = geo["tangent"]
    e = (q - p) / np.hypot(*(q - p).T)[:, None]
    assert np.abs(np.abs(t[:, 0] * e[:, 0] + t[:, 1] * e[:, 1]) - 1.0).max() < 1e-12
    n = np.stack([-t[:, 1], t[:, 0]], axis=1)
    assert np.all(np.einsum("ij,ij->i", cb - ca, n) > 0)
    # the shear line through the midpoints of A1B3 and A2B2 runs midway between the two core
    # edges, at normal coordinate (1 - s)(d_B - d_A) / 2 from the shared edge
    da, db = _distance_to_line(ca, p, q), _distance_to_line(cb, p, q)
    c_n = np.einsum("ij,ij->i", geo["center"] - p, n)
    assert c_n == pytest.approx(0.5 * (1.0 - s) * (db - da), abs=1e-12 * math.sqrt(asm.area.mean()))
    # and along the edge halfway between the ends of the two core edges
    a1, a2 = ca + s * (p - ca), ca + s * (q - ca)
    b3, b2 = cb + s * (p - cb), cb + s * (q - cb)
    mid = 0.25 * (a1 + a2 + b2 + b3)
    assert np.einsum("ij,ij->i", geo["center"] - mid, t) == pytest.approx(np.zeros(len(t)), abs=1e-15)


def test_paste_of_all_cells_adds_up(voronoi_specimen):
    """Interface paste + the paste along the outline = (1 - f) x specimen area."""
    asm, f = voronoi_specimen, 0.75
    ca, cb = asm.centroid[asm.pairs[:, 0]], asm.centroid[asm.pairs[:, 1]]
    geo = block_pair_geometry(ca, cb, asm.edges[:, 0], asm.edges[:, 1], f)
    outline = 0.0
    for i in range(asm.n_cells):
        poly = asm.polygon(i)
        nxt = np.roll(poly, -1, axis=0)
        on = (((np.abs(poly[:, 0]) < 1e-12) & (np.abs(nxt[:, 0]) < 1e-12))
              | ((np.abs(poly[:, 0] - 0.15) < 1e-12) & (np.abs(nxt[:, 0] - 0.15) < 1e-12))
              | ((np.abs(poly[:, 1]) < 1e-12) & (np.abs(nxt[:, 1]) < 1e-12))
              | ((np.abs(poly[:, 1] - 0.3) < 1e-12) & (np.abs(nxt[:, 1] - 0.3) < 1e-12)))
        c = np.repeat(asm.centroid[i][None], on.sum(), axis=0)
        outline += (1.0 - f) * _triangle_area(c, poly[on], nxt[on]).sum()
    assert geo["paste_area"].sum() + outline == pytest.approx((1.0 - f) * 0.15 * 0.30, rel=1e-10)


@pytest.mark.parametrize("f", [0.75, 0.3])
def test_core_is_the_cell_scaled_to_the_aggregate_fraction(voronoi_specimen, f):
    asm = voronoi_specimen
    s = math.sqrt(f)
    for i in range(0, asm.n_cells, 7):
        cell = asm.polygon(i)
        area, c, j = properties(cell)
        core = c + s * (cell - c)
        a_core, c_core, j_core = properties(core)
        assert a_core == pytest.approx(f * area, rel=1e-12)
        assert c_core == pytest.approx(c, abs=1e-12 * math.sqrt(area))
        assert j_core == pytest.approx(f * f * j, rel=1e-10)
        # scaling keeps every edge parallel to the cell's
        d, dc = np.roll(cell, -1, 0) - cell, np.roll(core, -1, 0) - core
        assert np.allclose(dc, s * d, rtol=0, atol=1e-14)


@pytest.mark.parametrize("n", [1, 4, 5])
def test_spring_offsets(n):
    w = 0.7
    o = spring_offsets(w, n)
    assert len(o) == n
    assert o.sum() == pytest.approx(0.0, abs=1e-15)
    assert np.diff(o) == pytest.approx(np.full(n - 1, w / n), rel=1e-13)
    assert o[0] == pytest.approx(-w / 2 + w / (2 * n), rel=1e-13)


@pytest.mark.parametrize("nsp,t,nu", [(4, 1.0, 0.25), (3, 0.05, 0.2)])
def test_spring_stiffness_eq1(pair_sim, nsp, t, nu):
    e = 30e9
    sim = pair_sim(f"material.springs_per_interface={nsp}", f"specimen.thickness={t}",
                   f"material.poisson_ratio={nu}", f"material.young_modulus={e}",
                   "specimen.aggregate_fraction=0.64")
    hand = _hand_two_squares(0.64)
    f = sim.model.ifaces
    assert f.n == 1
    assert f.length[0] == pytest.approx(hand["length"], rel=1e-13)
    assert f.width[0] == pytest.approx(hand["width"], rel=1e-13)
    kn = e * hand["width"] * t / (hand["length"] * nsp)
    g = e / (2.0 * (1.0 + nu))
    assert f.kn[0] == pytest.approx(kn, rel=1e-13)
    assert f.ks[0] == pytest.approx(g * hand["width"] * t / (hand["length"] * nsp), rel=1e-13)
    assert f.ks[0] / f.kn[0] == pytest.approx(1.0 / (2.0 * (1.0 + nu)), rel=1e-13)
    # rectangle centre relative to each centroid, and masses of the whole cells
    assert f.rho_a[0] == pytest.approx([0.5, 0.0], abs=1e-15)
    assert f.rho_b[0] == pytest.approx([-0.5, 0.0], abs=1e-15)
    b = sim.model.blocks
    rho = sim.job.material.density
    assert b.mass == pytest.approx([rho * t, rho * t], rel=1e-14)
    assert b.inertia == pytest.approx([rho * t / 6.0] * 2, rel=1e-13)
    assert np.all(f.failed == 0) and np.all(f.interface_mode == 0) and np.all(f.breakable == 1)


def test_every_specimen_interface_gets_eq1_stiffness():
    job = default_job(overrides=["specimen.n_blocks=120"])
    from pdem.state.model import build_model
    m = build_model(job)
    f, mat = m.ifaces, job.material
    n = mat.springs_per_interface
    assert f.n == len(m.asm.pairs)
    e, g = mat.young_modulus, mat.young_modulus / (2 * (1 + mat.poisson_ratio))
    assert f.kn == pytest.approx(e * f.width * job.specimen.thickness / (f.length * n), rel=1e-13)
    assert f.ks == pytest.approx(g * f.width * job.specimen.thickness / (f.length * n), rel=1e-13)
    # rectangle centre seen from A and from B is the same world point at angle 0
    ca, cb = m.blocks.position[f.ia], m.blocks.position[f.ib]
    assert np.abs((ca + f.rho_a) - (cb + f.rho_b)).max() < 1e-15
