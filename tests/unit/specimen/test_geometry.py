"""Specimen geometry: seeds, Voronoi and Delaunay-dual tessellations, mesh import/export."""

import math

import meshio
import numpy as np
import pytest
from scipy.spatial import cKDTree

from pdem.config import default_job
from pdem.errors import InputError
from pdem.specimen.generate import make_assembly
from pdem.specimen.mesh import write_assembly
from pdem.specimen.meshfile import read_assembly
from pdem.specimen.polygons import properties, signed_area
from pdem.specimen.seeds import COVERAGE, poisson_disk

TESSELLATIONS = ("voronoi", "delaunay-dual")


def _job(tess, n=626, seed=1, **extra):
    over = [f'specimen.tessellation="{tess}"', f"specimen.n_blocks={n}", f"specimen.seed={seed}"]
    over += [f"specimen.{k}={v}" for k, v in extra.items()]
    return default_job(overrides=over)


_CACHE = {}


def _assembly(tess, n=626, seed=1):
    key = (tess, n, seed)
    if key not in _CACHE:
        _CACHE[key] = make_assembly(_job(tess, n, seed))
    return _CACHE[key]


def _edge_vectors(poly):
    return np.roll(poly, -1, axis=0) - poly


# ----------------------------------------------------------------------------- tessellations

@pytest.mark.parametrize("tess", TESSELLATIONS)
@pytest.mark.parametrize("n", [626, 211])
def test_cells_fill_the_outline(tess, n):
    asm = _assembly(tess, n)
    w, h = 0.15, 0.30
    assert asm.n_cells == n
    assert asm.area.sum() == pytest.approx(w * h, rel=1e-12)
    # exact polygon areas, independent of the stored ones
    assert math.fsum(signed_area(asm.polygon(i)) for i in range(asm.n_cells)) == pytest.approx(w * h, rel=1e-12)
    assert asm.bounds == (0.0, 0.0, w, h)
    assert np.all(asm.verts >= -1e-12) and np.all(asm.verts[:, 0] <= w + 1e-12)
    assert np.all(asm.verts[:, 1] <= h + 1e-12)


@pytest.mark.parametrize("tess", TESSELLATIONS)
@pytest.mark.parametrize("n", [626, 211])
def test_cells_are_convex_ccw_with_few_vertices(tess, n):
    asm = _assembly(tess, n)
    counts = asm.vertex_counts
    assert counts.min() >= 3 and counts.max() <= 12
    size = math.sqrt(asm.area.mean())
    for i in range(asm.n_cells):
        p = asm.polygon(i)
        assert signed_area(p) > 0.0, f"cell {i} is not counter-clockwise"
        d = _edge_vectors(p)
        e = np.roll(d, -1, axis=0)
        turn = d[:, 0] * e[:, 1] - d[:, 1] * e[:, 0]
        assert np.all(turn > -1e-12 * size * size), f"cell {i} is not convex"
        assert np.all(np.hypot(d[:, 0], d[:, 1]) > 0.0), f"cell {i} has a repeated vertex"


@pytest.mark.parametrize("tess", TESSELLATIONS)
def test_pairs_share_their_edge_and_cover_every_interior_edge(tess):
    asm = _assembly(tess)
    assert asm.pairs.dtype == np.int64
    assert np.all(asm.pairs[:, 0] < asm.pairs[:, 1])
    assert len(np.unique(asm.pairs, axis=0)) == len(asm.pairs)
    size = math.sqrt(asm.area.mean())
    # both ends of the shared edge lie on the boundary of both cells
    for (i, j), (p, q) in zip(asm.pairs, asm.edges):
        for c in (i, j):
            poly = asm.polygon(c)
            a, b = poly, np.roll(poly, -1, axis=0)
            for x in (p, q):
                ab, ax = b - a, x - a
                cross = ab[:, 0] * ax[:, 1] - ab[:, 1] * ax[:, 0]
                t = np.einsum("ij,ij->i", ax, ab) / np.einsum("ij,ij->i", ab, ab)
                on = (np.abs(cross) < 1e-9 * size * size) & (t > -1e-9) & (t < 1 + 1e-9)
                assert on.any(), f"shared edge point {x} is not on cell {c}"
    # every cell edge is either on the outline or half of a shared edge:
    # sum of perimeters = 2 * (shared edge lengths) + outline perimeter
    perim = math.fsum(np.hypot(*_edge_vectors(asm.polygon(i)).T).sum() for i in range(asm.n_cells))
    shared = math.fsum(np.hypot(*(asm.edges[:, 1] - asm.edges[:, 0]).T))
    assert perim == pytest.approx(2.0 * shared + 2.0 * (0.15 + 0.30), rel=1e-10)


def test_voronoi_cells_are_the_seeds_voronoi_regions():
    asm = _assembly("voronoi")
    seeds = asm.seeds
    assert seeds.shape == (asm.n_cells, 2)
    # every vertex of cell i is at least as close to seed i as to any other seed (within round-off)
    tree = cKDTree(seeds)
    size = math.sqrt(asm.area.mean())
    owner = np.repeat(np.arange(asm.n_cells), asm.vertex_counts)
    d_own = np.hypot(*(asm.verts - seeds[owner]).T)
    d_near, _ = tree.query(asm.verts)
    assert np.all(d_own <= d_near + 1e-9 * size)
    # the shared edge of a pair lies on the perpendicular bisector of its two seeds
    i, j = asm.pairs[:, 0], asm.pairs[:, 1]
    for end in (0, 1):
        x = asm.edges[:, end]
        di = np.hypot(*(x - seeds[i]).T)
        dj = np.hypot(*(x - seeds[j]).T)
        assert np.abs(di - dj).max() < 1e-9 * size


def test_delaunay_dual_vertices_are_triangle_centroids_or_outline_points():
    asm = _assembly("delaunay-dual")
    from scipy.spatial import Delaunay
    tri = Delaunay(asm.seeds)
    cent = asm.seeds[tri.simplices].mean(axis=1)
    size = math.sqrt(asm.area.mean())
    d, _ = cKDTree(cent).query(asm.verts)
    on_outline = ((np.abs(asm.verts[:, 0]) < 1e-12) | (np.abs(asm.verts[:, 0] - 0.15) < 1e-12)
                  | (np.abs(asm.verts[:, 1]) < 1e-12) | (np.abs(asm.verts[:, 1] - 0.30) < 1e-12))
    assert np.all((d < 1e-9 * size) | on_outline)
    assert (d < 1e-9 * size).mean() > 0.8


@pytest.mark.parametrize("tess", TESSELLATIONS)
def test_same_seed_same_specimen_different_seed_different(tess):
    a = make_assembly(_job(tess, 211, seed=7))
    b = make_assembly(_job(tess, 211, seed=7))
    c = make_assembly(_job(tess, 211, seed=8))
    for name in ("vert_ptr", "verts", "pairs", "edges", "area", "centroid"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.verts.tobytes() == b.verts.tobytes()
    assert c.n_cells == a.n_cells
    assert not (len(a.verts) == len(c.verts) and np.allclose(a.verts, c.verts))
    assert not np.allclose(np.sort(a.area), np.sort(c.area))


def test_block_shapes_are_convex_with_uniform_delaunay_dual():
    from pdem.state.model import build_model
    m = build_model(_job("delaunay-dual", 626, seeding='"uniform"'))
    b = m.blocks
    size = math.sqrt(b.area.mean())
    for i in range(b.n):
        p = b.shape_xy[b.shape_ptr[i]:b.shape_ptr[i + 1]]
        d = _edge_vectors(p)
        e = np.roll(d, -1, axis=0)
        assert np.all(d[:, 0] * e[:, 1] - d[:, 1] * e[:, 0] > -1e-12 * size * size), f"block {i} is not convex"


def test_delaunay_dual_needs_more_blocks_than_the_outline_takes():
    with pytest.raises(InputError) as err:
        make_assembly(_job("delaunay-dual", 10))
    assert "n_blocks = 10" in str(err.value) and "delaunay-dual" in str(err.value)


def test_mean_block_size_sets_the_count():
    job = default_job(overrides=["specimen.mean_block_size=0.02"])
    asm = make_assembly(job)
    assert asm.n_cells == round(0.15 * 0.30 / 0.02 ** 2)


# ----------------------------------------------------------------------------- seeds

@pytest.mark.parametrize("n,w,h", [(626, 0.15, 0.30), (150, 1.0, 0.5)])
def test_poisson_disk_hard_core(n, w, h):
    r = 2.0 * math.sqrt(COVERAGE * w * h / (n * math.pi))
    pts = poisson_disk(n, w, h, np.random.default_rng(3))
    assert pts.shape == (n, 2)
    assert np.all(pts >= 0.0) and np.all(pts[:, 0] <= w) and np.all(pts[:, 1] <= h)
    dmin = cKDTree(pts).query(pts, k=2)[0][:, 1].min()
    assert dmin >= r
    # the hard core is what limits the spacing: the closest pair is near r, not far above it
    assert dmin < 1.2 * r
    again = poisson_disk(n, w, h, np.random.default_rng(3))
    assert np.array_equal(pts, again)


def test_uniform_seeding_is_not_hard_core():
    job = _job("voronoi", 626, seeding='"uniform"')
    asm = make_assembly(job)
    r = 2.0 * math.sqrt(COVERAGE * 0.15 * 0.30 / (626 * math.pi))
    dmin = cKDTree(asm.seeds).query(asm.seeds, k=2)[0][:, 1].min()
    assert asm.n_cells == 626 and dmin < 0.5 * r


# ----------------------------------------------------------------------------- mesh files

def _match_cells(a, b):
    """Index map j -> i such that cell j of b is cell i of a (by centroid)."""
    d, idx = cKDTree(a.centroid).query(b.centroid)
    assert d.max() < 1e-12 and len(set(idx)) == a.n_cells
    return idx


@pytest.mark.parametrize("tess", TESSELLATIONS)
def test_vtu_round_trip_keeps_cells_pairs_and_areas(tess, tmp_path):
    a = _assembly(tess)
    path = str(tmp_path / "specimen.vtu")
    write_assembly(a, path)
    b = read_assembly(path)
    assert b.n_cells == a.n_cells
    assert len(b.pairs) == len(a.pairs)
    idx = _match_cells(a, b)
    assert np.allclose(b.area, a.area[idx], rtol=1e-12, atol=0)
    assert np.array_equal(b.vertex_counts, a.vertex_counts[idx])
    mapped = np.sort(idx[b.pairs], axis=1)
    mapped = mapped[np.lexsort((mapped[:, 1], mapped[:, 0]))]
    assert np.array_equal(mapped, a.pairs)


def test_vtu_round_trip_keeps_block_ids(tmp_path):
    a = _assembly("voronoi")
    path = str(tmp_path / "specimen.vtu")
    write_assembly(a, path)
    b = read_assembly(path)
    assert np.array_equal(b.centroid, a.centroid)
    assert np.array_equal(b.pairs, a.pairs)


def _quad_grid(nx, ny, dx=0.1, dy=0.05):
    xs, ys = np.meshgrid(np.arange(nx + 1) * dx, np.arange(ny + 1) * dy, indexing="ij")
    pts = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)])
    vid = lambda i, j: i * (ny + 1) + j  # noqa: E731
    quads = np.array([[vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)]
                      for i in range(nx) for j in range(ny)])
    cell_j = np.array([j for i in range(nx) for j in range(ny)])
    return pts, quads, cell_j


def test_quad_grid_mesh_pairs_and_fixed_flags(tmp_path):
    nx, ny = 5, 4
    pts, quads, cell_j = _quad_grid(nx, ny)
    fixed = (cell_j == 0).astype(np.int64)  # the bottom row is held
    path = str(tmp_path / "grid.vtu")
    meshio.Mesh(pts, [("quad", quads)], cell_data={"fixed": [fixed]}).write(path)
    asm = read_assembly(path)
    assert asm.n_cells == nx * ny
    assert len(asm.pairs) == (nx - 1) * ny + nx * (ny - 1)
    assert np.array_equal(asm.fixed, fixed.astype(np.int8))
    assert asm.area == pytest.approx(np.full(nx * ny, 0.1 * 0.05), rel=1e-12)
    # neighbours are exactly the cells one step apart in i or j
    i_of = np.repeat(np.arange(nx), ny)
    j_of = np.tile(np.arange(ny), nx)
    a, b = asm.pairs[:, 0], asm.pairs[:, 1]
    steps = np.abs(i_of[a] - i_of[b]) + np.abs(j_of[a] - j_of[b])
    assert np.all(steps == 1)
    # a clockwise cell is accepted and made counter-clockwise
    quads_cw = quads.copy()
    quads_cw[0] = quads_cw[0][::-1]
    meshio.Mesh(pts, [("quad", quads_cw)]).write(path)
    asm2 = read_assembly(path)
    assert signed_area(asm2.polygon(0)) > 0 and len(asm2.pairs) == len(asm.pairs)
    assert np.all(asm2.fixed == 0)


def test_mixed_triangle_and_quad_mesh(tmp_path):
    pts = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [2, 1, 0], [1, 1, 0], [0, 1, 0]], float)
    cells = [("quad", np.array([[0, 1, 4, 5]])), ("triangle", np.array([[1, 2, 3], [1, 3, 4]]))]
    path = str(tmp_path / "mixed.vtu")
    meshio.Mesh(pts, cells, cell_data={"fixed": [np.array([1]), np.array([0, 0])]}).write(path)
    asm = read_assembly(path)
    assert asm.n_cells == 3
    assert asm.area == pytest.approx([1.0, 0.5, 0.5], rel=1e-14)
    assert asm.pairs.tolist() == [[0, 2], [1, 2]]
    assert asm.fixed.tolist() == [1, 0, 0]
    # the shared edges are (1,0)-(1,1) for quad/triangle and (1,0)-(2,1) between the triangles
    edges = {tuple(p): sorted(map(tuple, e)) for p, e in zip(map(tuple, asm.pairs), asm.edges)}
    assert edges[(0, 2)] == [(1.0, 0.0), (1.0, 1.0)]
    assert edges[(1, 2)] == [(1.0, 0.0), (2.0, 1.0)]


def test_mesh_job_uses_the_file(tmp_path):
    pts, quads, _ = _quad_grid(3, 2)
    meshio.Mesh(pts, [("quad", quads)]).write(str(tmp_path / "wall.vtu"))
    job_file = tmp_path / "job.toml"
    job_file.write_text('[specimen]\nfile = "wall.vtu"\n')
    from pdem.config import load_job
    asm = make_assembly(load_job(str(job_file)))
    assert asm.n_cells == 6 and len(asm.pairs) == 7


def test_non_convex_mesh_cell_is_refused(tmp_path):
    pts = np.array([[0, 0, 0], [2, 0, 0], [1, 0.2, 0], [2, 1, 0], [0, 1, 0]], float)
    path = str(tmp_path / "dart.vtu")
    meshio.Mesh(pts, [("polygon", np.array([[0, 1, 2, 3, 4]]))]).write(path)
    with pytest.raises(InputError) as err:
        read_assembly(path)
    assert "cell 0" in str(err.value) and "convex" in str(err.value)


def test_polygon_properties_of_a_rectangle():
    p = np.array([[1.0, 2.0], [4.0, 2.0], [4.0, 4.0], [1.0, 4.0]])
    area, c, j = properties(p)
    assert area == pytest.approx(6.0, rel=1e-14)
    assert c == pytest.approx([2.5, 3.0], rel=1e-14)
    assert j == pytest.approx(3.0 * 2.0 * (9.0 + 4.0) / 12.0, rel=1e-13)
