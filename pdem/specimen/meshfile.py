"""Converted meshes: an imported mesh, checked once, as an HDF5 file that ranks read in slabs.

``pdem convert MESH OUT.h5`` (`pdem.io.meshfile.convert`) reads a meshio-readable mesh, checks
and repairs it as a job would (`pdem.specimen.check`, docs/meshes.md) and writes its cells in
block order. A job whose ``specimen.file`` is such a file is set up by every rank reading an
even slab of cells (`read_slab`; `pdem.run.mesh_setup`); `read_whole` reads it all.

Layout (format ``pdem-mesh``, version `FORMAT_VERSION`)::

    /cells/vert_ptr   (n + 1,) int64    cell i has the vertices vert_ptr[i] .. vert_ptr[i + 1] - 1
    /cells/verts      (m, 2) float64    vertex coordinates [m], counter-clockwise, cell after cell
    /cells/point_id   (m,) int64        the number of each vertex's point: two vertices have the
                                        same number exactly when their coordinates are bitwise equal
                                        (shared points of neighbours; lexicographic (x, y) order)
    /cells/file_id    (n,) int64        the cell's id in the source mesh (what messages name)
    /cells/fixed      (n,) int8         cell data `fixed`
    /cell_data/NAME   (n,) float64      the other scalar numeric cell data

    attributes: format, format_version, source (the mesh file), n_cells, n_vertices,
    n_points, bounds (x0, y0, x1, y1) [m], pdem_version, repairs (the repair warnings, JSON)

"""

from __future__ import annotations

import json
import os

import numpy as np

from ..errors import InputError
from .assembly import Assembly
from .mesh import CheckedCells, assembly_from_cells, read_mesh_assembly

FORMAT = "pdem-mesh"
FORMAT_VERSION = 1
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def is_mesh_file(path: str) -> bool:
    """True for an HDF5 file of format ``pdem-mesh`` (False for anything else, also a
    missing file or another HDF5 file such as meshio's .h5m)."""
    try:
        with open(path, "rb") as fh:
            if fh.read(8) != HDF5_SIGNATURE:
                return False
    except OSError:
        return False
    import h5py
    try:
        with h5py.File(path, "r") as h5:
            return _text(h5.attrs.get("format", "")) == FORMAT
    except OSError:
        return False


def _text(v) -> str:
    return v.decode() if isinstance(v, bytes) else str(v)


def _header(h5, path: str) -> dict:
    a = h5.attrs
    if _text(a.get("format", "")) != FORMAT:
        raise InputError(f"{path}: not a converted mesh (pdem convert MESH {os.path.basename(path)} makes one)")
    version = int(a.get("format_version", -1))
    if version != FORMAT_VERSION:
        raise InputError(f"{path}: a converted mesh of format version {version}; this pdem reads version "
                         f"{FORMAT_VERSION} (convert the mesh again)")
    for name in ("vert_ptr", "verts", "point_id", "file_id", "fixed"):
        if f"cells/{name}" not in h5:
            raise InputError(f"{path}: no dataset cells/{name} (not a complete converted mesh)")
    return {"n_cells": int(a["n_cells"]), "bounds": tuple(float(v) for v in a["bounds"]),
            "fields": sorted(h5["cell_data"]) if "cell_data" in h5 else []}


def read_header(path: str) -> dict:
    """n_cells, bounds and the names of the cell-data fields of a converted mesh."""
    import h5py
    with h5py.File(path, "r") as h5:
        return _header(h5, path)


def _slab(h5, path: str, lo: int, hi: int):
    head = _header(h5, path)
    c = h5["cells"]
    ptr = np.asarray(c["vert_ptr"][lo:hi + 1], dtype=np.int64)
    v0, v1 = (int(ptr[0]), int(ptr[-1])) if len(ptr) else (0, 0)
    fields = {name: np.asarray(h5["cell_data"][name][lo:hi], dtype=np.float64) for name in head["fields"]}
    cells = CheckedCells(ptr - v0, np.asarray(c["verts"][v0:v1], dtype=np.float64),
                         np.asarray(c["point_id"][v0:v1], dtype=np.int64),
                         np.asarray(c["file_id"][lo:hi], dtype=np.int64), np.asarray(c["fixed"][lo:hi], np.int8),
                         fields, json.loads(_text(h5.attrs.get("repairs", "[]"))))
    if len(cells.vert_ptr) != hi - lo + 1 or np.any(np.diff(cells.vert_ptr) < 3):
        raise InputError(f"{path}: cells {lo} to {hi - 1}: vert_ptr is not a CSR pointer of cells of 3 or more "
                         "vertices (not a complete converted mesh)")
    return cells


def read_slab(path: str, lo: int, hi: int, comm=None):
    """The cells lo .. hi - 1 of a converted mesh (`pdem.specimen.mesh.CheckedCells`, the
    slab's vertex pointer from 0). With ``comm`` (several ranks, h5py built with MPI) the
    file is opened collectively with the ``mpio`` driver and every rank reads its slab;
    otherwise each rank opens it on its own and reads only its slab."""
    import h5py
    if comm is not None and comm.size > 1 and h5py.get_config().mpi:
        with h5py.File(path, "r", driver="mpio", comm=comm) as h5:
            return _slab(h5, path, lo, hi)
    with h5py.File(path, "r") as h5:
        return _slab(h5, path, lo, hi)


def read_whole(path: str):
    """All the cells of a converted mesh (`pdem.specimen.mesh.CheckedCells`)."""
    import h5py
    try:
        with h5py.File(path, "r") as h5:
            return _slab(h5, path, 0, int(_header(h5, path)["n_cells"]))
    except OSError as exc:
        raise InputError(f"{path}: cannot read the converted mesh ({exc})") from None


def read_assembly(path: str) -> Assembly:
    """The assembly of a mesh file: any file meshio reads (`pdem.specimen.mesh`), or a converted
    mesh (``pdem convert``) read whole."""
    if is_mesh_file(path):
        return assembly_from_cells(read_whole(path), path)
    return read_mesh_assembly(path)
