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
from ..kernels.runs import mixed_polygons

CELL_FIELDS = ("block_id", "rank", "angle", "angular_velocity", "speed", "damage", "interface_id",
               "interface_mode")
VECTOR_FIELDS = ("velocity",)  # (cells, 3): x, y, 0 for ParaView's vector glyphs


def topology_slabs(ptr, lo, voff, ilo, nk, n, m):
    """This rank's two slabs of the XDMF Mixed connectivity.

    Blocks lo.. (local CSR ``ptr`` of their vertex counts, first vertex id ``voff``) as
    ``3, count, vertex ids...``; interfaces ilo..ilo+nk-1 as ``2, 2, id, id`` after all
    n blocks' m vertices. Returns ((start, slab), (start, slab)) in the global array."""
    ptr = np.asarray(ptr, dtype=np.int64)
    blk = np.empty(2 * (len(ptr) - 1) + int(ptr[-1]), dtype=np.int64)
    mixed_polygons(ptr, int(voff), blk)
    lines = np.empty(4 * nk, dtype=np.int64)
    lines[0::4] = 2
    lines[1::4] = 2
    lines[2::4] = m + 2 * (ilo + np.arange(nk, dtype=np.int64))
    lines[3::4] = lines[2::4] + 1
    return (2 * lo + voff, blk), (2 * n + m + 4 * ilo, lines)


def block_cell_field(name: str, cols: dict) -> np.ndarray:
    """Cell field ``name`` of the block cells, from the blocks' routed columns ``cols``
    (block_id, rank, angle, angular_velocity, velocity, damage); fields of interfaces
    hold -1."""
    if name in ("block_id", "rank"):
        return cols[name].astype(float)
    if name in ("angle", "angular_velocity", "damage"):
        return cols[name]
    vel = cols["velocity"]
    if name == "speed":
        return np.hypot(vel[:, 0], vel[:, 1])
    if name == "velocity":
        return np.column_stack([vel, np.zeros(len(vel))])
    return np.full(len(vel), -1.0)  # interface_id, interface_mode


def interface_cell_field(name: str, cols: dict, k: int) -> np.ndarray:
    """Cell field ``name`` of the ``k`` interface cells, from their routed columns ``cols``
    (interface_id, interface_mode); fields of blocks hold -1 (ids) or NaN."""
    if name in ("interface_id", "interface_mode"):
        return cols[name].astype(float)
    if name in ("block_id", "rank"):
        return np.full(k, -1.0)
    if name == "velocity":
        return np.full((k, 3), np.nan)
    return np.full(k, np.nan)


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
