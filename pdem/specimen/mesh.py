"""Polygon assemblies from meshio-readable files (and back).

Every triangle, quad or polygon cell becomes a block (higher-order triangles and quads by
their corner nodes); two cells that share an edge get an interface. An optional integer
cell-data field ``fixed`` marks blocks that do not move. The cells go through
`check.check_and_repair` first: what is safe to repair is repaired with a `MeshWarning`,
the rest is refused with the cell id and the reason (docs/meshes.md). A cell's id in the
messages is its position among all the cells of the file, from 0 (ParaView's cell id).
"""

from __future__ import annotations

import contextlib
import io
import os
import warnings
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .assembly import Assembly
from .check import MeshWarning, check_and_repair
from .rings import unique_rows

CELL_TYPES = ("triangle", "quad", "polygon")
CORNERS = {"triangle": 3, "quad": 4}  # triangle6, quad9, ...: the corner nodes come first


def read_mesh_assembly(path: str) -> Assembly:
    """The assembly of a file that meshio reads, checked (repairs warned, at the caller of
    `pdem.specimen.meshfile.read_assembly`)."""
    return assembly_from_cells(*_read_checked(path, stacklevel=4))


def read_checked(path: str) -> CheckedCells:
    """The checked cells of a meshio-readable file (`checked_cells`), repairs warned."""
    return _read_checked(path)[0]


def _read_checked(path: str, stacklevel: int = 3):
    import meshio
    if not os.path.exists(path):
        raise InputError(f"{path}: no such mesh file")
    if os.path.isdir(path):
        raise InputError(f"{path}: is a directory, expected a mesh file")
    said = io.StringIO()  # meshio prints its reasons and may call sys.exit on a bad file
    try:
        with contextlib.redirect_stdout(said), contextlib.redirect_stderr(said):
            mesh = meshio.read(path)
    except (Exception, SystemExit) as exc:
        lines = [line.strip().removeprefix("Error:").strip() for line in said.getvalue().splitlines()]
        text = "; ".join([line for line in lines if line] + ([] if isinstance(exc, SystemExit) else [str(exc)]))
        raise InputError(f"{path}: cannot read the mesh: {' '.join(text.split()) or type(exc).__name__}") from None
    for line in filter(None, map(str.strip, said.getvalue().splitlines())):
        warnings.warn(f"{path}: meshio: {line}", MeshWarning, stacklevel=stacklevel)
    cells = checked_cells(mesh, path)
    for note in cells.notes:
        warnings.warn(note, MeshWarning, stacklevel=stacklevel)
    return cells, path


def _cells(mesh, source):
    """Vertex rings (point ids), file cell ids and fixed flags of the polygon-type cells."""
    fixed_data = mesh.cell_data.get("fixed")
    id_data = mesh.cell_data.get("block_id")
    rings, file_ids, fixed, ids, others = [], [], [], [], {}
    fields = {name: [] for name, d in mesh.cell_data.items() if name not in ("block_id", "fixed")}
    offset = 0
    for bi, block in enumerate(mesh.cells):
        data = np.asarray(block.data, dtype=np.int64)
        k = len(data)
        kind = next((t for t in CELL_TYPES if block.type.startswith(t)), None)
        if kind is None:
            others[block.type] = others.get(block.type, 0) + k
        else:
            rings += list(data[:, :CORNERS.get(kind)])
            fx = np.zeros(k) if fixed_data is None else np.asarray(fixed_data[bi]).reshape(-1)
            fixed.append(np.r_[fx, np.zeros(max(0, k - len(fx)))][:k])
            if id_data is not None:
                ids.append(np.asarray(id_data[bi]).reshape(-1).astype(np.int64))
            for name in list(fields):
                col = np.asarray(mesh.cell_data[name][bi])
                if col.ndim != 1 or col.dtype.kind not in "biuf":
                    del fields[name]  # only scalar numeric fields can select a group
                else:
                    fields[name].append(col.astype(float))
            file_ids.append(offset + np.arange(k))
        offset += k
    if not rings:
        has = ", ".join(f"{k} {t}" for t, k in others.items()) or "no cells"
        raise InputError(f"{source}: no triangle, quad or polygon cells in the mesh (it has {has})")
    fixed, file_ids = np.concatenate(fixed), np.concatenate(file_ids)
    ids = np.concatenate(ids) if ids else None
    fields = {name: np.concatenate(cols) for name, cols in fields.items()}
    # cells in the order of their block_id cell data when the file has it (pdem's own exports)
    if ids is not None and np.array_equal(np.sort(ids), np.arange(len(rings))):
        order = np.argsort(ids, kind="stable")
        rings = [rings[i] for i in order]
        fixed, file_ids = fixed[order], file_ids[order]
        fields = {name: col[order] for name, col in fields.items()}
    return rings, file_ids, fixed.astype(np.int8), fields


@dataclass
class CheckedCells:
    """The cells of a mesh after `check.check_and_repair`, in block order, in CSR form.

    ``vert_ptr`` (n + 1,), ``verts`` (m, 2) [m]: counter-clockwise vertex rings; ``point_id``
    (m,): the number of each vertex's point, shared by the cells that share it (points
    numbered in lexicographic (x, y) order); ``file_id`` (n,): each cell's id in the file;
    ``fixed`` (n,) int8; ``fields``: scalar numeric cell data (name -> (n,) float);
    ``notes``: one line per kind of repair (the `MeshWarning` messages)."""

    vert_ptr: np.ndarray
    verts: np.ndarray
    point_id: np.ndarray
    file_id: np.ndarray
    fixed: np.ndarray
    fields: dict
    notes: list


def checked_cells(mesh, source: str = "<mesh>") -> CheckedCells:
    """The cells of a meshio mesh, checked and repaired (raises `InputError` listing every
    problem; docs/meshes.md)."""
    pts = np.asarray(mesh.points, dtype=float)
    if len(pts) == 0:
        raise InputError(f"{source}: the mesh has no points")
    if pts.shape[1] > 2:
        z = pts[:, 2]
        span = float(np.ptp(pts[:, :2], axis=0).max()) or 1.0
        if np.isfinite(z).all() and np.ptp(z) > 1e-9 * span:
            raise InputError(f"{source}: the mesh is not flat (z from {z.min():g} to {z.max():g}); pdem is 2D: "
                             "give the cells in a plane z = const")
    pts = pts[:, :2]
    rings, file_ids, fixed, fields = _cells(mesh, source)
    allv = np.concatenate(rings)
    wrong = (allv < 0) | (allv >= len(pts))
    if wrong.any():
        c = int(np.searchsorted(np.cumsum([len(r) for r in rings]), np.argmax(wrong), side="right"))
        raise InputError(f"{source}: cell {file_ids[c]} refers to point {int(allv[np.argmax(wrong)])}, but the "
                         f"mesh has {len(pts)} points")
    polys, notes = check_and_repair([pts[v] for v in rings], source, ids=file_ids)
    # shared points are bitwise equal after the check: number them
    counts = np.array([len(p) for p in polys], dtype=np.int64)
    ptr = np.zeros(len(polys) + 1, dtype=np.int64)
    np.cumsum(counts, out=ptr[1:])
    xy = np.vstack(polys)
    _, vid = unique_rows(xy)
    return CheckedCells(ptr, xy, vid, np.asarray(file_ids, dtype=np.int64), fixed, fields, notes)


def edge_records(vert_ptr, point_id, verts, first: int = 0) -> dict:
    """One record per cell edge: its two point numbers ``a`` < ``b``, its ``cell``
    (``first`` + the cell's index) and its ends ``p`` (the point a) and ``q`` [m]."""
    cell = first + np.repeat(np.arange(len(vert_ptr) - 1, dtype=np.int64), np.diff(vert_ptr))
    nxt = np.arange(1, len(point_id) + 1)
    nxt[vert_ptr[1:][np.diff(vert_ptr) > 0] - 1] = vert_ptr[:-1][np.diff(vert_ptr) > 0]
    u, v = point_id, point_id[nxt]
    swap = u > v
    p = np.where(swap[:, None], verts[nxt], verts)
    q = np.where(swap[:, None], verts, verts[nxt])
    return {"a": np.minimum(u, v), "b": np.maximum(u, v), "cell": cell, "p": p, "q": q}


def pair_edges(rec: dict, name_of, source: str):
    """Neighbour pairs from edge records (`edge_records`, in cell order, here all the
    records of each edge): (pairs (k, 2) i < j, edges (k, 2, 2) P, Q, points (k, 2) a, b,
    crowded), with ``crowded`` a list of ((a, b), message) for an edge shared by more than
    two cells, whose cells are named by ``name_of(rows)`` (the records' ids in the file)."""
    order = np.lexsort((rec["b"], rec["a"]))
    a, b, cell = rec["a"][order], rec["b"][order], rec["cell"][order]
    new = np.r_[True, (a[1:] != a[:-1]) | (b[1:] != b[:-1])] if len(a) else np.zeros(0, dtype=bool)
    starts = np.nonzero(new)[0]
    sizes = np.diff(np.r_[starts, len(a)])
    pt = lambda p: f"({p[0]:.6g}, {p[1]:.6g})"  # noqa: E731
    crowded = []
    for s, k in zip(starts[sizes > 2], sizes[sizes > 2]):
        names = name_of(order[s:s + k])
        crowded.append(((int(a[s]), int(b[s])), f"{source}: the edge from {pt(rec['p'][order[s]])} to "
                        f"{pt(rec['q'][order[s]])} is shared by {k} cells ({', '.join(str(c) for c in names)})"))
    two = starts[sizes == 2]
    i, j = np.minimum(cell[two], cell[two + 1]), np.maximum(cell[two], cell[two + 1])
    pairs = np.stack([i, j], axis=1).reshape(-1, 2)
    edges = np.stack([rec["p"][order[two]], rec["q"][order[two]]], axis=1).reshape(-1, 2, 2)
    return pairs, edges, np.stack([a[two], b[two]], axis=1).reshape(-1, 2), crowded


def assembly_from_mesh(mesh, source: str = "<mesh>") -> Assembly:
    cells = checked_cells(mesh, source)
    for note in cells.notes:
        warnings.warn(note, MeshWarning, stacklevel=3)
    return assembly_from_cells(cells, source)


def assembly_from_cells(cells: CheckedCells, source: str = "<mesh>") -> Assembly:
    """The whole assembly of checked cells: blocks in their order, an interface for every
    edge that two cells share (refused: an edge shared by more than two)."""
    rec = edge_records(cells.vert_ptr, cells.point_id, cells.verts)
    pairs, edges, _, crowded = pair_edges(rec, lambda rows: cells.file_id[rec["cell"][rows]], source)
    if crowded:
        raise InputError([m for _, m in crowded])
    asm = Assembly.from_csr(cells.vert_ptr, cells.verts, pairs, edges, fixed=np.asarray(cells.fixed, np.int8))
    # scalar numeric cell data, in block order ([[groups]] cell_data)
    fields = cells.fields
    asm.cell_data = fields if all(len(c) == asm.n_cells for c in fields.values()) else {}
    return asm


def write_assembly(asm: Assembly, path: str):
    """Write the cells as a meshio polygon mesh (cell data: block_id, fixed)."""
    import meshio
    counts = asm.vertex_counts
    cells, data_id, data_fixed = [], [], []
    offset = 0
    for n in np.unique(counts):
        idx = np.nonzero(counts == n)[0]
        conn = np.array([np.arange(asm.vert_ptr[i], asm.vert_ptr[i + 1]) for i in idx])
        cells.append(("triangle" if n == 3 else "quad" if n == 4 else "polygon", conn))
        data_id.append(idx)
        data_fixed.append(asm.fixed[idx].astype(np.int64))
        offset += len(idx)
    mesh = meshio.Mesh(np.column_stack([asm.verts, np.zeros(len(asm.verts))]), cells,
                       cell_data={"block_id": data_id, "fixed": data_fixed})
    mesh.write(path)
