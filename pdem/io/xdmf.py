"""results.xdmf: the frames of results.h5 as a temporal collection that ParaView opens.

Each frame is one grid with a ``Mixed`` topology: every block a polygon cell (XDMF type 3,
vertex count, vertex ids) and every interface a 2-node polyline (type 2) along its spring
line. The topology is static (``/xdmf/topology``); the world coordinates of the vertices
(``/frames/<k>/xdmf/points``) and the cell fields (``/frames/<k>/xdmf/<name>``, one value
per cell, blocks first, then interfaces) are written with each frame. Fields that do not
apply to a kind of cell hold -1 (ids, modes) or NaN.
"""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

import numpy as np

from .outdir import write_atomically

CELL_FIELDS = ("block_id", "rank", "angle", "angular_velocity", "speed", "damage", "interface_id",
               "interface_mode")
VECTOR_FIELDS = ("velocity",)  # (cells, 3): x, y, 0 for ParaView's vector glyphs


def topology_slabs(ptr, lo, voff, ilo, nk, n, m):
    """This rank's two slabs of the XDMF Mixed connectivity.

    Blocks lo.. (local CSR ``ptr`` of their vertex counts, first vertex id ``voff``) as
    ``3, count, vertex ids...``; interfaces ilo..ilo+nk-1 as ``2, 2, id, id`` after all
    n blocks' m vertices. Returns ((start, slab), (start, slab)) in the global array."""
    counts = np.diff(ptr)
    nb = len(counts)
    blk = np.empty(2 * nb + int(ptr[-1]), dtype=np.int64)
    head = 2 * np.arange(nb, dtype=np.int64) + ptr[:-1]
    blk[head] = 3
    blk[head + 1] = counts
    body = np.ones(len(blk), dtype=bool)
    body[head] = body[head + 1] = False
    blk[body] = voff + np.arange(int(ptr[-1]), dtype=np.int64)
    j = ilo + np.arange(nk, dtype=np.int64)
    lines = np.column_stack([np.full(nk, 2), np.full(nk, 2), m + 2 * j, m + 2 * j + 1]).reshape(-1)
    return (2 * lo + voff, blk), (2 * n + m + 4 * ilo, lines.astype(np.int64))


def block_cell_fields(gid, rank, ang, om, vel, damage):
    """Cell fields of block cells (fields of interfaces hold -1 or NaN)."""
    minus = np.full(len(gid), -1.0)
    return {"block_id": gid.astype(float), "rank": rank.astype(float), "angle": ang, "angular_velocity": om,
            "speed": np.hypot(vel[:, 0], vel[:, 1]), "damage": damage, "interface_id": minus,
            "velocity": np.column_stack([vel, np.zeros(len(gid))]),
            "interface_mode": minus}


def interface_cell_fields(iid, mode):
    """Cell fields of interface cells (fields of blocks hold -1 or NaN)."""
    k = len(iid)
    minus, nan = np.full(k, -1.0), np.full(k, np.nan)
    return {"block_id": minus, "rank": minus, "angle": nan, "angular_velocity": nan, "speed": nan,
            "velocity": np.full((k, 3), np.nan),
            "damage": nan, "interface_id": iid.astype(float), "interface_mode": mode.astype(float)}


def write_xdmf(path_xdmf: str, h5_name: str, frames: list, n_cells: int, topo_len: int, n_points: int):
    """The XDMF text for frames = [(group name, time), ...] of results.h5."""
    def item(dims, dtype, prec, where):
        return (f'<DataItem Dimensions="{dims}" NumberType="{dtype}" Precision="{prec}" Format="HDF">'
                f'{h5_name}:{where}</DataItem>')
    out = ['<?xml version="1.0" ?>', '<Xdmf Version="3.0">', ' <Domain>',
           '  <Grid Name="frames" GridType="Collection" CollectionType="Temporal">']
    for name, t in frames:
        out.append(f'   <Grid Name={quoteattr(name)} GridType="Uniform">')
        out.append(f'    <Time Value="{t!r}"/>')
        out.append(f'    <Topology TopologyType="Mixed" NumberOfElements="{n_cells}">')
        out.append('     ' + item(topo_len, "Int", 8, "/xdmf/topology"))
        out.append('    </Topology>')
        out.append('    <Geometry GeometryType="XY">')
        out.append('     ' + item(f"{n_points} 2", "Float", 8, f"/frames/{name}/xdmf/points"))
        out.append('    </Geometry>')
        for field in CELL_FIELDS:
            out.append(f'    <Attribute Name="{field}" AttributeType="Scalar" Center="Cell">')
            out.append('     ' + item(n_cells, "Float", 8, f"/frames/{name}/xdmf/{field}"))
            out.append('    </Attribute>')
        for field in VECTOR_FIELDS:
            out.append(f'    <Attribute Name="{field}" AttributeType="Vector" Center="Cell">')
            out.append('     ' + item(f"{n_cells} 3", "Float", 8, f"/frames/{name}/xdmf/{field}"))
            out.append('    </Attribute>')
        out.append('   </Grid>')
    out += ['  </Grid>', ' </Domain>', '</Xdmf>', '']
    write_atomically(path_xdmf, "\n".join(out))
