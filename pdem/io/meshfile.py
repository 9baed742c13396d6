"""``pdem convert``: a mesh file checked (`pdem.specimen.mesh`) and written as a converted mesh,
the HDF5 file that every rank of a run reads its slab of (its layout and reading:
`pdem.specimen.meshfile`). It is written as OUT.h5.part and renamed, so a failed conversion
leaves no file.
"""

from __future__ import annotations

import json
import os

import numpy as np

from .. import __version__
from ..errors import InputError
from ..specimen.mesh import read_checked
from ..specimen.meshfile import FORMAT, FORMAT_VERSION
from .outdir import part_name


def write_mesh_file(cells, path: str, source: str) -> None:
    """Write `pdem.specimen.mesh.CheckedCells` to ``path`` (through path.part, renamed)."""
    import h5py
    part = part_name(path)
    try:
        with h5py.File(part, "w") as h5:
            c = h5.create_group("cells")
            c["vert_ptr"] = np.asarray(cells.vert_ptr, dtype=np.int64)
            c["verts"] = np.asarray(cells.verts, dtype=np.float64)
            c["point_id"] = np.asarray(cells.point_id, dtype=np.int64)
            c["file_id"] = np.asarray(cells.file_id, dtype=np.int64)
            c["fixed"] = np.asarray(cells.fixed, dtype=np.int8)
            d = h5.create_group("cell_data")
            for name, col in cells.fields.items():
                d[name] = np.asarray(col, dtype=np.float64)
            v = np.asarray(cells.verts)
            h5.attrs.update({"format": FORMAT, "format_version": FORMAT_VERSION, "source": source,
                             "n_cells": len(cells.vert_ptr) - 1, "n_vertices": len(v),
                             "n_points": int(cells.point_id.max()) + 1 if len(v) else 0,
                             "bounds": np.r_[v.min(axis=0), v.max(axis=0)] if len(v) else np.zeros(4),
                             "pdem_version": __version__, "repairs": json.dumps(list(cells.notes))})
        os.replace(part, path)
    except BaseException:
        if os.path.exists(part):
            os.remove(part)
        raise


def convert(mesh_path: str, out_path: str) -> tuple:
    """``pdem convert``: the mesh ``mesh_path`` checked (repairs warned, problems refused
    as `InputError`) and written to ``out_path``. Returns (cells, repair notes)."""
    if not out_path.endswith((".h5", ".hdf5")):
        raise InputError(f"{out_path}: expected an output file name ending in .h5")
    folder = os.path.dirname(os.path.abspath(out_path))
    if not os.path.isdir(folder):
        raise InputError(f"{out_path}: no such folder {folder}")
    if os.path.isdir(out_path):
        raise InputError(f"{out_path}: is a directory, expected a file name")
    if os.path.abspath(out_path) == os.path.abspath(mesh_path):
        raise InputError(f"{out_path}: is the input mesh; give another output file")
    cells = read_checked(mesh_path)
    try:
        write_mesh_file(cells, out_path, mesh_path)
    except OSError as exc:
        raise InputError(f"{out_path}: cannot write it ({exc.strerror or exc})") from None
    return cells
