"""results.xdmf: the frames of results.h5 as a temporal collection that ParaView opens.

Each frame is one grid with a ``Mixed`` topology: every block a polygon cell (XDMF type 3,
vertex count, vertex ids) and every interface a 2-node polyline (type 2) along its spring
line. The topology is static (``/xdmf/topology``); the world coordinates of the vertices
(``/frames/<k>/xdmf/points``) and the cell fields (``/frames/<k>/xdmf/<name>``, one value
per cell, blocks first, then interfaces) are written with each frame. Fields that do not
apply to a kind of cell hold -1 (ids, modes) or NaN.
"""

from __future__ import annotations

import os
from xml.sax.saxutils import quoteattr

import numpy as np

CELL_FIELDS = ("block_id", "rank", "angle", "angular_velocity", "speed", "damage", "interface_id",
               "interface_mode")


def mixed_topology(shape_ptr: np.ndarray, n_ifaces: int) -> np.ndarray:
    """XDMF Mixed connectivity: blocks (3, count, ids...), then interfaces (2, 2, id, id)."""
    counts = np.diff(shape_ptr)
    n = len(counts)
    parts = []
    for i in range(n):
        parts.append(np.concatenate([[3, counts[i]], np.arange(shape_ptr[i], shape_ptr[i + 1])]))
    m = int(shape_ptr[-1])
    lines = np.column_stack([np.full(n_ifaces, 2), np.full(n_ifaces, 2), m + 2 * np.arange(n_ifaces),
                             m + 2 * np.arange(n_ifaces) + 1]).reshape(-1)
    parts.append(lines)
    return np.concatenate(parts).astype(np.int64) if parts else np.zeros(0, dtype=np.int64)


def _rotate(xy, angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * xy[..., 0] - s * xy[..., 1], s * xy[..., 0] + c * xy[..., 1]], axis=-1)


def frame_points_and_fields(static, pos, ang, vel, om, rank, mode, failed, nsp):
    """World vertex coordinates (m + 2k, 2) and the per-cell fields of one frame."""
    blocks, ifaces = static
    ptr, shape = blocks["shape_ptr"], blocks["shape_xy"]
    n = len(pos)
    counts = np.diff(ptr)
    owner = np.repeat(np.arange(n), counts)
    verts = pos[owner] + _rotate(shape, ang[owner])
    ga, gb = ifaces["block_a"], ifaces["block_b"]
    half = 0.5 * ifaces["width"][:, None] * ifaces["tangent"]
    ends = np.concatenate([ifaces["rho_a"] - half, ifaces["rho_a"] + half], axis=1).reshape(-1, 2, 2)
    line_pts = (pos[ga][:, None, :] + _rotate(ends, ang[ga][:, None])).reshape(-1, 2)
    points = np.vstack([verts, line_pts])
    nfail = np.zeros(len(failed))
    for bit in range(nsp):
        nfail += (failed >> bit) & 1
    inner = gb >= 0
    num = np.bincount(ga, weights=nfail, minlength=n) + np.bincount(gb[inner], weights=nfail[inner], minlength=n)
    den = nsp * (np.bincount(ga, minlength=n) + np.bincount(gb[inner], minlength=n))
    damage = np.divide(num, den, out=np.zeros(n), where=den > 0)
    k = len(ga)
    nan_k = np.full(k, np.nan)
    minus_k = np.full(k, -1.0)
    minus_n = np.full(n, -1.0)
    fields = {
        "block_id": np.concatenate([blocks["block_id"].astype(float), minus_k]),
        "rank": np.concatenate([rank.astype(float), minus_k]),
        "angle": np.concatenate([ang, nan_k]),
        "angular_velocity": np.concatenate([om, nan_k]),
        "speed": np.concatenate([np.hypot(vel[:, 0], vel[:, 1]), nan_k]),
        "damage": np.concatenate([damage, nan_k]),
        "interface_id": np.concatenate([minus_n, ifaces["interface_id"].astype(float)]),
        "interface_mode": np.concatenate([minus_n, mode.astype(float)]),
    }
    return points, fields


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
        out.append('   </Grid>')
    out += ['  </Grid>', ' </Domain>', '</Xdmf>', '']
    tmp = path_xdmf + ".part"
    with open(tmp, "w") as fh:
        fh.write("\n".join(out))
    os.replace(tmp, path_xdmf)
