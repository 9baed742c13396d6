"""``pdem convert``'s HDF5 mesh (pdem/io/meshfile.py): a round trip to the mesh read whole,
slabs, the checks naming the cells of the source mesh, and no file left by a failure."""

import json
import os
import warnings

import h5py
import meshio
import numpy as np
import pytest

from pdem.errors import InputError
from pdem.io import meshfile
from pdem.io.meshfile import convert
from pdem.specimen.meshfile import FORMAT_VERSION, is_mesh_file, read_header, read_slab, read_whole
from pdem.specimen.check import MeshWarning
from pdem.specimen.meshfile import read_assembly


def _grid(nx, ny):
    xs, ys = np.meshgrid(np.arange(nx + 1, dtype=float), np.arange(ny + 1, dtype=float), indexing="ij")
    pts = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)])
    v = lambda i, j: i * (ny + 1) + j  # noqa: E731
    return pts, np.array([[v(i, j), v(i + 1, j), v(i + 1, j + 1), v(i, j + 1)] for i in range(nx) for j in range(ny)])


@pytest.fixture
def wall(tmp_path):
    """A 4 x 3 quad mesh after two line cells (the quads are file cells 2 .. 13), quad 5
    clockwise, cell data `fixed` and `mat`."""
    pts, quads = _grid(4, 3)
    quads[5] = quads[5][::-1]
    path = str(tmp_path / "wall.vtu")
    k = len(quads)
    meshio.Mesh(pts, [("line", np.array([[0, 1], [1, 2]])), ("quad", quads)],
                cell_data={"fixed": [np.zeros(2, int), (np.arange(k) < 3).astype(int)],
                           "mat": [np.zeros(2), np.arange(k) % 2 * 1.0]}).write(path)
    return path


def _quiet(fn, *args):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = fn(*args)
    return out, [str(w.message) for w in caught if issubclass(w.category, MeshWarning)]


def test_round_trip_is_the_mesh_read_whole(wall, tmp_path):
    out = str(tmp_path / "wall.h5")
    cells, notes = _quiet(convert, wall, out)
    assert sorted(os.listdir(tmp_path)) == ["wall.h5", "wall.vtu"]  # no .part left
    assert notes == [f"{wall}: 1 of 12 cells were clockwise; their vertices were reordered counter-clockwise"]
    assert is_mesh_file(out) and not is_mesh_file(wall) and not is_mesh_file(str(tmp_path / "none.h5"))
    with h5py.File(out, "r") as h5:
        a = dict(h5.attrs)
        assert a["format"] == "pdem-mesh" and a["format_version"] == FORMAT_VERSION
        assert a["source"] == wall and a["n_cells"] == 12 and a["n_vertices"] == 48 and a["n_points"] == 20
        assert np.array_equal(a["bounds"], [0, 0, 4, 3])
        assert json.loads(a["repairs"]) == notes
        assert np.array_equal(h5["cells/file_id"][:], np.arange(2, 14))
    whole, _ = _quiet(read_assembly, wall)
    again = read_assembly(out)
    for key in ("vert_ptr", "verts", "pairs", "edges", "fixed", "area", "centroid"):
        assert np.array_equal(getattr(again, key), getattr(whole, key)), key
    assert again.bounds == whole.bounds
    assert set(again.cell_data) == {"mat"} and np.array_equal(again.cell_data["mat"], whole.cell_data["mat"])
    assert np.array_equal(again.fixed, (np.arange(12) < 3).astype(np.int8))
    assert read_header(out) == {"n_cells": 12, "bounds": (0.0, 0.0, 4.0, 3.0), "fields": ["mat"]}


def test_slabs_make_up_the_whole_file(wall, tmp_path):
    out = str(tmp_path / "wall.h5")
    _quiet(convert, wall, out)
    full = read_whole(out)
    parts = [read_slab(out, lo, hi) for lo, hi in ((0, 5), (5, 5), (5, 12))]
    assert [len(p.vert_ptr) - 1 for p in parts] == [5, 0, 7]
    assert np.array_equal(np.concatenate([p.verts for p in parts]), full.verts)
    assert np.array_equal(np.concatenate([p.point_id for p in parts]), full.point_id)
    assert np.array_equal(np.concatenate([p.file_id for p in parts]), full.file_id)
    assert np.array_equal(np.concatenate([p.fields["mat"] for p in parts]), full.fields["mat"])
    assert parts[2].vert_ptr[0] == 0 and np.array_equal(parts[2].vert_ptr, full.vert_ptr[5:] - full.vert_ptr[5])


def test_a_refused_mesh_names_the_same_cells_as_a_job_and_leaves_no_file(tmp_path):
    # the quads are file cells 2 .. 7; cell 2 is a dart (not convex), cell 6 a bow-tie
    pts, quads = _grid(3, 2)
    quads[4] = [quads[4][0], quads[4][2], quads[4][1], quads[4][3]]
    pts = np.vstack([pts, [[0.4, 0.4, 0.0]]])
    quads[0] = [quads[0][0], quads[0][1], 12, quads[0][3]]
    src = str(tmp_path / "bad.vtu")
    meshio.Mesh(pts, [("line", np.array([[0, 1], [1, 2]])), ("quad", quads)]).write(src)
    with pytest.raises(InputError) as job_err:
        read_assembly(src)
    with pytest.raises(InputError) as err:
        convert(src, str(tmp_path / "bad.h5"))
    assert err.value.messages == job_err.value.messages
    assert err.value.messages[0].startswith(f"{src}: cell 2 is not convex (reflex vertex at (0.4, 0.4)")
    assert err.value.messages[1] == f"{src}: cell 6 intersects itself (its edges 0 and 2 cross at (2.5, 0.5))"
    assert os.listdir(tmp_path) == ["bad.vtu"]


def test_bad_output_names_are_refused(wall, tmp_path):
    for out, text in ((str(tmp_path / "no" / "x.h5"), "no such folder"), (str(tmp_path / "x.vtu"), "ending in .h5"),
                      (str(tmp_path), "ending in .h5")):
        with pytest.raises(InputError, match=text):
            convert(wall, out)
    os.mkdir(tmp_path / "dir.h5")
    with pytest.raises(InputError, match="is a directory"):
        convert(wall, str(tmp_path / "dir.h5"))


def test_a_failed_write_leaves_no_part_file(wall, tmp_path, monkeypatch):
    def broken(src, dst):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(meshfile.os, "replace", broken)
    with pytest.raises(InputError, match="cannot write it .No space left on device"):
        _quiet(convert, wall, str(tmp_path / "wall.h5"))
    assert sorted(os.listdir(tmp_path)) == ["wall.vtu"]


def test_other_hdf5_files_and_other_versions_are_refused(wall, tmp_path):
    other = str(tmp_path / "other.h5")
    with h5py.File(other, "w") as h5:
        h5["x"] = np.zeros(3)
    assert not is_mesh_file(other)
    with pytest.raises(InputError, match="not a converted mesh"):
        read_whole(other)
    out = str(tmp_path / "wall.h5")
    _quiet(convert, wall, out)
    with h5py.File(out, "r+") as h5:
        h5.attrs["format_version"] = FORMAT_VERSION + 1
    with pytest.raises(InputError, match=f"format version {FORMAT_VERSION + 1}; this pdem reads version"):
        read_assembly(out)
