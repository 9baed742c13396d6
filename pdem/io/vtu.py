"""VTU export of results.h5 frames through meshio, with a .pvd time series for ParaView.

Each frame becomes one .vtu file (or, with ``pieces``, a .pvtu with one .vtu piece per
rank that owned blocks when the frame was written): the blocks as polygon cells in world
coordinates (cell data: block_id, rank, angle, angular_velocity, speed, damage = failed fraction of the springs
of the block's interfaces) and the interfaces as line cells along their spring line
(cell data: interface_id, interface_mode 0 intact, 1 partly failed, 2 cracked in tension,
3 cracked in shear). ``frames.pvd`` lists the files with their times.
"""

from __future__ import annotations

import os
from xml.sax.saxutils import quoteattr

import numpy as np

from ..errors import InputError
from .outdir import VTU_FOLDER, VTU_SERIES
from .reader import Results
from ..specimen.polygons import rotate
from ..state.arrays import failed_count


def frame_mesh(res: Results, k: int, piece=None):
    """meshio.Mesh of frame ``k`` of a run's `Results`, and the frame's time.

    ``piece``: an owner rank; only the blocks that rank owned when the frame was written
    (and the interfaces of those blocks as side A) are included."""
    import meshio
    blocks = res.blocks(["block_id", "shape_ptr", "shape_xy"])
    ifaces = res.interfaces(["block_a", "block_b", "rho_a", "tangent", "width", "interface_id"])
    fr = res.frame(k, fields=("position", "angle", "velocity", "angular_velocity", "interface_mode",
                              "interface_failed"))
    ptr = blocks["shape_ptr"]
    shape = blocks["shape_xy"]
    pos = fr["position"]
    ang = fr["angle"]
    vel = fr["velocity"]
    n = len(pos)
    counts = np.diff(ptr)
    owner = np.repeat(np.arange(n), counts)
    verts = pos[owner] + rotate(shape, ang[owner])
    # interfaces: the spring line, carried by block A
    ga = ifaces["block_a"]
    rho = ifaces["rho_a"]
    tan = ifaces["tangent"]
    half = 0.5 * ifaces["width"][:, None] * tan
    ends = np.concatenate([rho - half, rho + half], axis=1).reshape(-1, 2, 2)
    line_pts = (pos[ga][:, None, :] + rotate(ends, ang[ga][:, None])).reshape(-1, 2)
    mode = fr["interface_mode"].astype(np.int64)
    failed = fr["interface_failed"]
    nsp = int(res.attrs.get("springs_per_interface", 4))
    nfail = failed_count(failed)
    gb = ifaces["block_b"]
    dmg_num = np.bincount(ga, weights=nfail, minlength=n) + np.bincount(gb[gb >= 0], weights=nfail[gb >= 0],
                                                                        minlength=n)
    dmg_den = nsp * (np.bincount(ga, minlength=n) + np.bincount(gb[gb >= 0], minlength=n))
    damage = np.divide(dmg_num, dmg_den, out=np.zeros(n), where=dmg_den > 0)
    speed = np.hypot(vel[:, 0], vel[:, 1])
    block_id, omega = blocks["block_id"], fr["angular_velocity"]
    rank = res.frame_ranks(k)
    rank = np.zeros(n, dtype=np.int64) if rank is None else rank
    keep_b = np.ones(n, dtype=bool) if piece is None else rank == piece
    keep_i = keep_b[ga]
    # renumber the kept vertices and line ends
    vkeep = keep_b[owner]
    new_ptr = np.concatenate([[0], np.cumsum(counts[keep_b])])
    bidx = np.nonzero(keep_b)[0]
    iidx = np.nonzero(keep_i)[0]
    pts = np.vstack([verts[vkeep], line_pts.reshape(-1, 2, 2)[iidx].reshape(-1, 2)])
    points = np.column_stack([pts, np.zeros(len(pts))])
    kc = counts[bidx]
    cells, data = [], {"block_id": [], "rank": [], "angle": [], "angular_velocity": [], "speed": [],
                       "damage": [], "interface_id": [], "interface_mode": []}
    for k in np.unique(kc):
        sel = np.nonzero(kc == k)[0]
        idx = bidx[sel]
        conn = new_ptr[sel][:, None] + np.arange(k)[None, :]
        cells.append(("triangle" if k == 3 else "quad" if k == 4 else "polygon", conn))
        for key, val in (("block_id", block_id[idx]), ("rank", rank[idx]), ("angle", ang[idx]),
                         ("angular_velocity", omega[idx]), ("speed", speed[idx]),
                         ("damage", damage[idx])):
            data[key].append(np.asarray(val, dtype=float))
        data["interface_id"].append(np.full(len(idx), -1.0))
        data["interface_mode"].append(np.full(len(idx), -1.0))
    m = int(new_ptr[-1])
    kf = len(iidx)
    if kf:
        cells.append(("line", m + np.arange(2 * kf).reshape(kf, 2)))
        for key in ("block_id", "rank", "angle", "angular_velocity", "speed", "damage"):
            data[key].append(np.full(kf, np.nan))
        data["interface_id"].append(ifaces["interface_id"][iidx].astype(float))
        data["interface_mode"].append(mode[iidx].astype(float))
    return meshio.Mesh(points, cells, cell_data=data), float(fr["time"])


def _write_pvtu(path: str, pieces: list[str], fields: list[str]):
    """A .pvtu naming the piece files (relative to its folder) and the cell arrays."""
    out = ['<?xml version="1.0"?>',
           '<VTKFile type="PUnstructuredGrid" version="0.1" byte_order="LittleEndian">',
           '  <PUnstructuredGrid GhostLevel="0">',
           '    <PPoints>', '      <PDataArray type="Float64" NumberOfComponents="3"/>', '    </PPoints>',
           '    <PCellData>']
    out += [f'      <PDataArray type="Float64" Name={quoteattr(f)} NumberOfComponents="1"/>' for f in fields]
    out.append('    </PCellData>')
    out += [f'    <Piece Source={quoteattr(p)}/>' for p in pieces]
    out += ['  </PUnstructuredGrid>', '</VTKFile>', '']
    with open(path, "w") as fh:
        fh.write("\n".join(out))


def export_vtu(out_dir: str, frames=None, pieces: bool = False) -> list[str]:
    """Write DIR/vtu/frame_<k>.vtu for the chosen frames (default: all) and DIR/vtu/frames.pvd.

    With ``pieces``, every frame is instead a ``frame_<k>.pvtu`` with one piece per rank
    that owned blocks in it (``frame_<k>/piece_<r>.vtu``)."""
    res = Results(out_dir)
    if "rho_a" not in res.interface_names:
        raise InputError(f"{res.path}: written by an older pdem without the interface geometry VTU export needs")
    target = os.path.join(out_dir, VTU_FOLDER)
    os.makedirs(target, exist_ok=True)
    written = []
    n_frames = res.n_frames
    if frames is None:
        chosen = list(range(n_frames))
    else:
        chosen = []
        for f in frames:
            if not -n_frames <= f < n_frames:
                raise InputError(f"--frames {f}: the run has frames 0 to {n_frames - 1}")
            chosen.append(f % n_frames)
    entries = []
    for k in chosen:
        if not pieces:
            mesh, t = frame_mesh(res, k)
            fn = os.path.join(target, f"frame_{k:05d}.vtu")
            mesh.write(fn)
            written.append(fn)
            entries.append((t, os.path.basename(fn)))
            continue
        owners = res.frame_ranks(k)
        ranks = [0] if owners is None else np.unique(owners)
        sub = f"frame_{k:05d}"
        os.makedirs(os.path.join(target, sub), exist_ok=True)
        files = []
        for r in ranks:
            mesh, t = frame_mesh(res, k, piece=int(r))
            fn = os.path.join(target, sub, f"piece_{int(r):04d}.vtu")
            mesh.write(fn)
            written.append(fn)
            files.append(f"{sub}/piece_{int(r):04d}.vtu")
        fn = os.path.join(target, f"{sub}.pvtu")
        _write_pvtu(fn, files, list(mesh.cell_data))
        written.append(fn)
        entries.append((t, os.path.basename(fn)))
    pvd = os.path.join(target, VTU_SERIES)
    with open(pvd, "w") as fh:
        fh.write('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n')
        for t, fn in entries:
            fh.write(f'    <DataSet timestep="{t!r}" part="0" file={quoteattr(fn)}/>\n')
        fh.write("  </Collection>\n</VTKFile>\n")
    return written + [pvd]
