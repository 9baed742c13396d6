"""Imported meshes: what is repaired (with a warning), what is refused (with the cell id
and the reason), and that pdem's own assemblies pass untouched."""

import os
import subprocess
import sys
import warnings

import meshio
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pdem.errors import InputError
from pdem.kernels.geometry import MAXV
from pdem.specimen.check import MAX_VERTICES, MeshWarning, check_and_repair
from pdem.specimen.mesh import write_assembly
from pdem.specimen.meshfile import read_assembly
from pdem.specimen.polygons import signed_area

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))


def _write(tmp_path, points, cells, name="mesh.vtu", write=None, **kw):
    pts = np.asarray(points, dtype=float)
    if pts.shape[1] == 2:
        pts = np.column_stack([pts, np.zeros(len(pts))])
    path = str(tmp_path / name)
    meshio.Mesh(pts, [(t, np.asarray(c)) for t, c in cells], **kw).write(path, **(write or {}))
    return path


def _read(path):
    """(assembly, warning messages)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        asm = read_assembly(path)
    return asm, [str(w.message) for w in caught if issubclass(w.category, MeshWarning)]


def _refused(path):
    with pytest.raises(InputError) as err:
        read_assembly(path)
    return err.value.messages


def _grid(nx, ny, dx=1.0, dy=1.0):
    """Points and CCW quads of an nx x ny grid; quad (i, j) is number i * ny + j."""
    xs, ys = np.meshgrid(np.arange(nx + 1) * dx, np.arange(ny + 1) * dy, indexing="ij")
    pts = np.column_stack([xs.ravel(), ys.ravel()])
    v = lambda i, j: i * (ny + 1) + j
    quads = np.array([[v(i, j), v(i + 1, j), v(i + 1, j + 1), v(i, j + 1)] for i in range(nx) for j in range(ny)])
    return pts, quads


def _areas(asm):
    return np.array([signed_area(asm.polygon(i)) for i in range(asm.n_cells)])


# ----------------------------------------------------------------------------- repaired

def test_mixed_orientation_is_made_counter_clockwise(tmp_path):
    pts, quads = _grid(3, 2)
    good, _ = _read(_write(tmp_path, pts, [("quad", quads)], "good.vtu"))
    quads[[1, 4]] = quads[[1, 4], ::-1]
    asm, notes = _read(_write(tmp_path, pts, [("quad", quads)]))
    assert notes == [(f"{tmp_path / 'mesh.vtu'}: 2 of 6 cells were clockwise; their vertices were reordered "
                     "counter-clockwise")]
    assert np.all(_areas(asm) > 0) and np.allclose(_areas(asm), 1.0, rtol=1e-14)
    assert np.array_equal(asm.pairs, good.pairs)


def test_an_all_clockwise_mesh_is_reversed(tmp_path):
    pts, quads = _grid(2, 2)
    asm, notes = _read(_write(tmp_path, pts, [("quad", quads[:, ::-1])]))
    assert "4 of 4 cells were clockwise" in notes[0]
    assert np.all(_areas(asm) > 0) and len(asm.pairs) == 4


def test_repeated_vertices_are_removed(tmp_path):
    # a closed ring (first point repeated at the end) and a doubled corner, in polygon cells
    pts, _ = _grid(2, 1)
    rings = np.array([[0, 2, 3, 1, 0], [2, 4, 4, 5, 3]])
    asm, notes = _read(_write(tmp_path, pts, [("polygon", rings)]))
    assert any("removed 2 repeated consecutive vertices in 2 cells" in n for n in notes)
    assert asm.vertex_counts.tolist() == [4, 4]
    assert np.allclose(_areas(asm), 1.0) and asm.pairs.tolist() == [[0, 1]]


def test_duplicate_points_of_a_polygon_soup_merge_silently(tmp_path):
    # every cell with its own copies of the shared points (as pdem writes them)
    pts, quads = _grid(2, 2)
    soup = pts[quads].reshape(-1, 2)
    asm, notes = _read(_write(tmp_path, soup, [("quad", np.arange(16).reshape(4, 4))]))
    assert notes == [] and len(asm.pairs) == 4


def test_collinear_vertex_on_the_outline_is_removed(tmp_path):
    pts = np.array([[0, 0], [0.5, 0], [1, 0], [1, 1], [0, 1], [2, 0], [2, 1]], float)
    cells = [("polygon", np.array([[0, 1, 2, 3, 4]])), ("quad", np.array([[2, 5, 6, 3]]))]
    asm, notes = _read(_write(tmp_path, pts, cells))
    assert notes == [(f"{tmp_path / 'mesh.vtu'}: removed 1 collinear vertices (on the straight line between their "
                     "neighbours) in 1 cells")]
    assert asm.vertex_counts.tolist() == [4, 4]
    assert np.allclose(_areas(asm), 1.0) and asm.pairs.tolist() == [[0, 1]]


def test_collinear_vertex_shared_with_neighbours_is_kept(tmp_path):
    # a conforming mesh with a hanging corner: the top cell lists the point (1, 1)
    pts = np.array([[0, 0], [1, 0], [2, 0], [0, 1], [1, 1], [2, 1], [0, 2], [2, 2]], float)
    cells = [("quad", np.array([[0, 1, 4, 3], [1, 2, 5, 4]])), ("polygon", np.array([[3, 4, 5, 7, 6]]))]
    asm, notes = _read(_write(tmp_path, pts, cells))
    assert notes == []
    assert asm.pairs.tolist() == [[0, 1], [0, 2], [1, 2]]
    assert asm.vertex_counts.tolist() == [4, 4, 5] and np.allclose(_areas(asm), [1, 1, 2])


def test_hanging_node_splits_the_long_edge(tmp_path):
    # the same, but the top cell does not list (1, 1): its bottom edge is split there
    pts = np.array([[0, 0], [1, 0], [2, 0], [0, 1], [1, 1 + 3e-5], [2, 1], [0, 2], [2, 2]], float)
    cells = [("quad", np.array([[0, 1, 4, 3], [1, 2, 5, 4], [3, 5, 7, 6]]))]
    asm, notes = _read(_write(tmp_path, pts, cells))
    assert len(notes) == 1 and "inserted 1 hanging nodes (a neighbour's corner on the middle" in notes[0]
    assert "up to 3e-05 off it" in notes[0]
    assert asm.pairs.tolist() == [[0, 1], [0, 2], [1, 2]]
    assert np.allclose(asm.polygon(2), [[0, 1], [1, 1], [2, 1], [2, 2], [0, 2]], atol=1e-15)
    assert np.allclose(_areas(asm), [1, 1, 2], rtol=1e-12)


def test_running_bond_masonry_gets_every_interface(tmp_path):
    # bricks 2 x 1, the upper course offset by half a brick: no point is shared at all
    bricks = [(0, 0, 2), (2, 0, 2), (0, 1, 1), (1, 1, 2), (3, 1, 1)]
    pts, cells = [], []
    for x, y, w in bricks:
        cells.append(np.arange(len(pts), len(pts) + 4))
        pts += [(x, y), (x + w, y), (x + w, y + 1), (x, y + 1)]
    asm, notes = _read(_write(tmp_path, pts, [("quad", np.array(cells))]))
    assert len(notes) == 1 and "inserted 3 hanging nodes" in notes[0]
    assert asm.pairs.tolist() == [[0, 1], [0, 2], [0, 3], [1, 3], [1, 4], [2, 3], [3, 4]]


def test_near_miss_points_within_the_tolerance_are_snapped(tmp_path):
    # a polygon soup whose copies of the shared points differ by 2e-5 of the block size
    pts, quads = _grid(3, 3)
    rng = np.random.default_rng(3)
    soup = pts[quads].reshape(-1, 2) + rng.uniform(-1e-5, 1e-5, (36, 2))
    asm, notes = _read(_write(tmp_path, soup, [("quad", np.arange(36).reshape(9, 4))]))
    assert len(notes) == 1 and "snapped 32 points of neighbouring cells" in notes[0]
    assert len(asm.pairs) == 12
    assert np.allclose(asm.area, 1.0, atol=1e-4) and asm.area.sum() == pytest.approx(9.0, abs=1e-4)


def test_small_cell_is_warned_with_the_time_step_factor(tmp_path):
    pts, quads = _grid(3, 3)
    tiny = np.array([[10, 10], [10.01, 10], [10.01, 10.01], [10, 10.01]])
    allp = np.vstack([pts, tiny])
    cells = np.vstack([quads, [[16, 17, 18, 19]]])
    asm, notes = _read(_write(tmp_path, allp, [("quad", cells)]))
    assert len(notes) == 1
    assert "1 cells are small or thin and shorten the stable time step" in notes[0]
    assert "cell 9 (area 0.0001 of the median, about 100x)" in notes[0]
    assert asm.n_cells == 10


def test_higher_order_cells_use_their_corners(tmp_path):
    pts = np.array([[0, 0], [1, 0], [0, 1], [0.5, 0], [0.5, 0.5], [0, 0.5], [1, 1], [1, 0.5], [0.5, 1]], float)
    cells = [("triangle6", np.array([[0, 1, 2, 3, 4, 5], [1, 6, 2, 7, 8, 4]]))]
    asm, notes = _read(_write(tmp_path, pts, cells, name="mesh.msh",
                              write={"file_format": "gmsh22", "binary": False}))
    assert notes == [] and asm.vertex_counts.tolist() == [3, 3] and asm.pairs.tolist() == [[0, 1]]


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31), angle=st.floats(0, 2 * np.pi), scale=st.floats(1e-3, 1e3),
       nx=st.integers(1, 6), ny=st.integers(1, 6))
def test_repairs_keep_every_area(seed, angle, scale, nx, ny):
    # a jittered grid, rotated and scaled, some cells clockwise, some with doubled corners
    rng = np.random.default_rng(seed)
    pts, quads = _grid(nx, ny)
    inner = (pts[:, 0] > 0) & (pts[:, 0] < nx) & (pts[:, 1] > 0) & (pts[:, 1] < ny)
    pts = pts + np.where(inner[:, None], rng.uniform(-0.2, 0.2, pts.shape), 0.0)
    c, s = np.cos(angle), np.sin(angle)
    pts = scale * pts @ np.array([[c, s], [-s, c]]) + rng.uniform(-10, 10, 2) * scale
    polys = [pts[q] for q in quads]
    want = np.array([signed_area(p) for p in polys])
    for i in np.nonzero(rng.random(len(polys)) < 0.4)[0]:
        polys[i] = polys[i][::-1]
    for i in np.nonzero(rng.random(len(polys)) < 0.3)[0]:
        polys[i] = np.insert(polys[i], 1, polys[i][1], axis=0)
    rings, _ = check_and_repair(polys, "grid")
    got = np.array([signed_area(r) for r in rings])
    assert np.allclose(got, want, rtol=1e-9)
    assert all(len(r) == 4 for r in rings)


def test_at_most_twenty_lines_per_kind_of_problem(tmp_path):
    pts = np.array([[0, 0], [2, 0], [1, 0.2], [2, 1], [0, 1]], float)
    darts = [pts + [3 * k, 0] for k in range(25)]
    with pytest.raises(InputError) as err:
        check_and_repair(darts, "darts.vtu")
    msgs = err.value.messages
    assert len(msgs) == 21 and msgs[-1] == "darts.vtu: ... and 5 more non-convex cells"
    assert [m.split(" is not")[0] for m in msgs[:3]] == ["darts.vtu: cell 0", "darts.vtu: cell 1", "darts.vtu: cell 2"]


# ----------------------------------------------------------------------------- refused

def test_non_convex_cell_is_refused_with_its_reflex_vertex(tmp_path):
    pts = np.array([[0, 0], [2, 0], [1, 0.2], [2, 1], [0, 1]], float)
    msgs = _refused(_write(tmp_path, pts, [("polygon", np.array([[0, 1, 2, 3, 4]]))]))
    assert len(msgs) == 1
    assert msgs[0].startswith(f"{tmp_path / 'mesh.vtu'}: cell 0 is not convex (reflex vertex at (1, 0.2),")
    assert "split it into convex cells" in msgs[0]


def test_bow_tie_is_refused_as_self_intersecting(tmp_path):
    pts = np.array([[0, 0], [1, 1], [1, 0], [0, 1]], float)
    msgs = _refused(_write(tmp_path, pts, [("quad", np.array([[0, 1, 2, 3]]))]))
    assert msgs == [f"{tmp_path / 'mesh.vtu'}: cell 0 intersects itself (its edges 0 and 2 cross at (0.5, 0.5))"]


def test_pentagram_is_refused_as_self_intersecting(tmp_path):
    ang = np.pi / 2 + 2 * np.pi * np.arange(5) / 5
    star = np.column_stack([np.cos(ang), np.sin(ang)])[[0, 2, 4, 1, 3]]
    msgs = _refused(_write(tmp_path, star, [("polygon", np.array([[0, 1, 2, 3, 4]]))]))
    assert len(msgs) == 1 and "cell 0 intersects itself" in msgs[0]


def test_cell_touching_itself_is_refused(tmp_path):
    pts = np.array([[0, 0], [1, 0], [1, 1], [2, 1], [2, 2], [1, 2], [1, 1], [0, 1]], float)
    msgs = _refused(_write(tmp_path, pts, [("polygon", np.array([[0, 1, 2, 3, 4, 5, 6, 7]]))]))
    assert len(msgs) == 1 and "cell 0 touches itself at (1, 1) (a vertex used twice)" in msgs[0]


def test_cell_folding_back_on_itself_is_refused(tmp_path):
    pts = np.array([[0, 0], [2, 0], [1, 0], [1, 1], [0, 1]], float)
    msgs = _refused(_write(tmp_path, pts, [("polygon", np.array([[0, 1, 2, 3, 4]]))]))
    assert msgs == [f"{tmp_path / 'mesh.vtu'}: cell 0 folds back on itself at (2, 0)"]


def test_short_edges_are_not_folds():
    # a convex cell with an edge far below the snap tolerance, turning by more than 90 degrees
    a = np.array([[0, 0], [1, 0], [1 - 0.5e-7, 1e-7], [0.2, 1]])
    b = np.array([[1, 0], [2, 0], [2, 1], [1 - 0.5e-7, 1e-7]])
    rings, notes = check_and_repair([a, b], "x")
    assert notes == [] and np.array_equal(rings[0], a) and np.array_equal(rings[1], b)


def test_overlapping_cells_are_refused_with_both_ids(tmp_path):
    pts = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.6, 0], [1.6, 0], [1.6, 1], [0.6, 1],
                    [5, 5], [7, 5], [7, 7], [5, 7], [5.5, 5.5], [6, 5.5], [6, 6], [5.5, 6]], float)
    msgs = _refused(_write(tmp_path, pts, [("quad", np.arange(16).reshape(4, 4))]))
    src = tmp_path / "mesh.vtu"
    assert msgs == [f"{src}: cells 0 and 1 overlap (by 0.4, 0.4 of the block size)",
                    f"{src}: cells 2 and 3 overlap (by 1, 1 of the block size)"]


def test_gap_wider_than_the_tolerance_is_refused(tmp_path):
    pts = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [1.002, 0], [2, 0], [2, 1], [1.002, 1]], float)
    msgs = _refused(_write(tmp_path, pts, [("quad", np.arange(8).reshape(2, 4))]))
    assert len(msgs) == 1
    assert msgs[0].startswith(f"{tmp_path / 'mesh.vtu'}: cells 0 and 1 nearly share an edge but leave a gap of "
                              "0.002 (0.002 of the block size")


def test_a_wide_notch_is_a_free_surface(tmp_path):
    pts = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [1.2, 0], [2, 0], [2, 1], [1.2, 1]], float)
    asm, notes = _read(_write(tmp_path, pts, [("quad", np.arange(8).reshape(2, 4))]))
    assert notes == [] and len(asm.pairs) == 0


def test_degenerate_cells_are_refused(tmp_path):
    pts, quads = _grid(2, 1)
    allp = np.vstack([pts, [[5, 0], [6, 0], [7, 0]]])
    cells = [("quad", quads), ("triangle", np.array([[6, 7, 8], [0, 2, 2]]))]
    msgs = _refused(_write(tmp_path, allp, cells))
    src = tmp_path / "mesh.vtu"
    assert msgs == [f"{src}: cell 2 is degenerate (area 0: its vertices lie on one line, within the snap tolerance)",
                    f"{src}: cell 3 is degenerate (fewer than 3 distinct vertices)"]


def test_sliver_too_small_for_the_time_step_is_refused(tmp_path):
    pts, quads = _grid(3, 3)
    allp = np.vstack([pts, [[10, 0], [11, 0], [10.5, 5e-4]]])
    cells = [("quad", quads), ("triangle", np.array([[16, 17, 18]]))]
    msgs = _refused(_write(tmp_path, allp, cells))
    assert len(msgs) == 1
    assert msgs[0].startswith(f"{tmp_path / 'mesh.vtu'}: cell 9 is too small for the time step (area 0.00025 of "
                              "the median; the stable time step would shrink about 2e+03x)")
    assert msgs[0].endswith(": merge it into a neighbour")


def test_too_many_vertices_are_refused(tmp_path):
    ang = 2 * np.pi * np.arange(40) / 40
    msgs = _refused(_write(tmp_path, np.column_stack([np.cos(ang), np.sin(ang)]),
                           [("polygon", np.arange(40)[None, :])]))
    assert msgs == [(f"{tmp_path / 'mesh.vtu'}: cell 0 has 40 vertices; a block may have at most {MAX_VERTICES} "
                    "(simplify its outline or split it)")]
    assert 2 * MAX_VERTICES <= MAXV  # the overlap of two blocks fits the contact kernels' buffers


def test_every_problem_is_reported_at_once_with_file_cell_ids(tmp_path):
    # two line cells come first in the file: the quads are file cells 2 .. 7
    pts, quads = _grid(3, 2)
    pts = pts.copy()
    quads = quads.copy()
    quads[4] = [quads[4][0], quads[4][2], quads[4][1], quads[4][3]]  # a bow-tie
    pts = np.vstack([pts, [[0.4, 0.4]]])
    quads[0] = [quads[0][0], quads[0][1], 12, quads[0][3]]  # a dart: (1, 1) moved in to (0.4, 0.4)
    msgs = _refused(_write(tmp_path, pts, [("line", np.array([[0, 1], [1, 2]])), ("quad", quads)]))
    src = tmp_path / "mesh.vtu"
    assert len(msgs) == 2
    assert msgs[0].startswith(f"{src}: cell 2 is not convex (reflex vertex at (0.4, 0.4), 0.14 of the block size")
    assert msgs[1] == f"{src}: cell 6 intersects itself (its edges 0 and 2 cross at (2.5, 0.5))"


def test_non_flat_mesh_is_refused(tmp_path):
    pts, quads = _grid(1, 1)
    p3 = np.column_stack([pts, [0, 0, 0.5, 0]])
    msgs = _refused(_write(tmp_path, p3, [("quad", quads)]))
    assert msgs == [(f"{tmp_path / 'mesh.vtu'}: the mesh is not flat (z from 0 to 0.5); pdem is 2D: give the cells "
                    "in a plane z = const")]


def test_mesh_without_polygon_cells_is_refused(tmp_path):
    path = _write(tmp_path, [[0, 0], [1, 0], [1, 1]], [("line", np.array([[0, 1], [1, 2], [2, 0]]))])
    assert _refused(path) == [f"{path}: no triangle, quad or polygon cells in the mesh (it has 3 line)"]


def test_unreadable_and_missing_files_give_one_line(tmp_path):
    bad = tmp_path / "garbage.vtu"
    bad.write_text("this is not\na VTU file\n")
    msgs = _refused(str(bad))
    assert len(msgs) == 1 and msgs[0].startswith(f"{bad}: cannot read the mesh: ") and "\n" not in msgs[0]
    unknown = tmp_path / "wall.xyz123"
    unknown.write_text("1 2 3\n")
    msgs = _refused(str(unknown))
    assert len(msgs) == 1 and msgs[0].startswith(f"{unknown}: cannot read the mesh: ")
    missing = str(tmp_path / "nowhere.vtu")
    assert _refused(missing) == [f"{missing}: no such mesh file"]


# ----------------------------------------------------------------------------- good input

@pytest.mark.parametrize("tess", ["voronoi", "delaunay-dual"])
def test_pdem_assemblies_pass_unchanged(tess, tmp_path):
    from pdem.config import default_job
    from pdem.specimen.generate import make_assembly
    a = make_assembly(default_job(overrides=[f'specimen.tessellation="{tess}"', "specimen.n_blocks=400"]))
    polys = [a.polygon(i) for i in range(a.n_cells)]
    rings, notes = check_and_repair(polys, "specimen")
    assert notes == []
    assert all(np.array_equal(r, p) for r, p in zip(rings, polys))
    path = str(tmp_path / "specimen.vtu")
    write_assembly(a, path)
    b, notes = _read(path)
    assert notes == [] and np.array_equal(b.verts, a.verts) and np.array_equal(b.pairs, a.pairs)


def test_a_large_mesh_is_checked(tmp_path):
    # 20,000 jittered quads (timing-free: it just has to run)
    pts, quads = _grid(200, 100, 1.0, 1.0)
    rng = np.random.default_rng(7)
    inner = (pts[:, 0] > 0) & (pts[:, 0] < 200) & (pts[:, 1] > 0) & (pts[:, 1] < 100)
    pts = pts + np.where(inner[:, None], rng.uniform(-0.25, 0.25, pts.shape), 0.0)
    quads[::7] = quads[::7, ::-1]
    rings, notes = check_and_repair([pts[q] for q in quads], "big")
    assert len(rings) == 20000 and len(notes) == 1 and "2858 of 20000 cells were clockwise" in notes[0]
    assert all(signed_area(r) > 0 for r in rings[:100])


def test_cli_prints_one_line_per_warning_and_per_problem(tmp_path):
    pts, quads = _grid(2, 1, 0.05, 0.05)
    _write(tmp_path, pts, [("quad", quads[:, ::-1])], "cw.vtu")
    _write(tmp_path, np.vstack([pts, [[0.02, 0.01]]]), [("quad", np.array([[0, 2, 6, 1], [2, 4, 5, 3]]))], "bad.vtu")
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    for name in ("cw", "bad"):
        (tmp_path / f"{name}.toml").write_text(f'[specimen]\nfile = "{name}.vtu"\n[loading]\ntest = "none"\n')

    def run(name):
        return subprocess.run([sys.executable, "-m", "pdem.cli", "validate", str(tmp_path / f"{name}.toml")],
                              capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path, check=False)

    ok = run("cw")
    assert ok.returncode == 0, ok.stderr
    warn = [line for line in ok.stderr.splitlines() if line.startswith("pdem: warning:")]
    assert warn == [(f"pdem: warning: {tmp_path / 'cw.vtu'}: 2 of 2 cells were clockwise; their vertices were "
                    "reordered counter-clockwise")]
    bad = run("bad")
    assert bad.returncode == 2
    errors = bad.stderr.strip().splitlines()
    assert len(errors) == 1 and errors[0].startswith(f"pdem: error: {tmp_path / 'bad.vtu'}: cell 0 is not convex")
