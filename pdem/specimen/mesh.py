"""Polygon assemblies from meshio-readable files (and back).

Every triangle, quad or polygon cell becomes a block; two cells that share an edge (the
same two vertices, after merging coincident points) get an interface. An optional integer
cell-data field ``fixed`` marks blocks that do not move. Cells are made counter-clockwise;
a non-convex or degenerate cell is refused with its id.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .assembly import Assembly
from .polygons import clean, is_convex, signed_area

CELL_TYPES = ("triangle", "quad", "polygon")


def read_assembly(path: str) -> Assembly:
    import meshio
    try:
        mesh = meshio.read(path)
    except FileNotFoundError:
        raise InputError(f"{path}: no such mesh file") from None
    except Exception as exc:  # meshio raises many types for unreadable files
        raise InputError(f"{path}: cannot read the mesh: {exc}") from None
    return assembly_from_mesh(mesh, path)


def assembly_from_mesh(mesh, source: str = "<mesh>") -> Assembly:
    pts = np.asarray(mesh.points, dtype=float)[:, :2]
    if len(pts) == 0:
        raise InputError(f"{source}: the mesh has no points")
    scale = float(np.ptp(pts, axis=0).max()) or 1.0
    # merge coincident points so that shared edges are found by vertex ids
    key = np.round(pts / (1e-9 * scale)).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    pts_m = pts[first]
    cells = []
    fixed = []
    ids = []
    fixed_data = mesh.cell_data.get("fixed")
    id_data = mesh.cell_data.get("block_id")
    for bi, block in enumerate(mesh.cells):
        if not any(block.type.startswith(t) for t in CELL_TYPES):
            continue
        data = block.data
        fx = np.asarray(fixed_data[bi]).reshape(-1) if fixed_data is not None else np.zeros(len(data))
        bid = np.asarray(id_data[bi]).reshape(-1) if id_data is not None else None
        for ci in range(len(data)):
            cells.append(inverse[np.asarray(data[ci], dtype=np.int64)])
            fixed.append(int(fx[ci]) if ci < len(fx) else 0)
            ids.append(int(bid[ci]) if bid is not None else len(ids))
    # cells in the order of their block_id cell data when the file has it (pdem's own exports)
    if id_data is not None and sorted(ids) == list(range(len(ids))):
        order = np.argsort(ids, kind="stable")
        cells = [cells[i] for i in order]
        fixed = [fixed[i] for i in order]
    if not cells:
        raise InputError(f"{source}: no triangle, quad or polygon cells in the mesh")
    polys, vids = [], []
    tol = 1e-9 * scale
    for c, vid in enumerate(cells):
        p = pts_m[vid]
        if len(vid) < 3 or abs(signed_area(p)) <= tol * tol:
            raise InputError(f"{source}: cell {c} is degenerate (fewer than 3 vertices or zero area)")
        if signed_area(p) < 0:
            vid = vid[::-1]
        p = pts_m[vid]
        if not is_convex(p, 1e-12 * scale * scale):
            raise InputError(f"{source}: cell {c} is not convex (split it into convex cells)")
        q = clean(p, tol)
        polys.append(q)
        vids.append(vid)
    edge_cells: dict[tuple[int, int], list[int]] = {}
    for c, vid in enumerate(vids):
        for a, b in zip(vid, np.roll(vid, -1)):
            edge_cells.setdefault((min(a, b), max(a, b)), []).append(c)
    pairs, edges = [], []
    for (a, b), cs in edge_cells.items():
        if len(cs) > 2:
            raise InputError(f"{source}: the edge between points {a} and {b} is shared by {len(cs)} cells")
        if len(cs) == 2 and cs[0] != cs[1]:
            i, j = sorted(cs)
            pairs.append((i, j))
            edges.append(pts_m[[a, b]])
    return Assembly.from_polygons(polys, np.array(pairs, dtype=np.int64).reshape(-1, 2),
                                  np.array(edges).reshape(-1, 2, 2), fixed=np.array(fixed, dtype=np.int8))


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
