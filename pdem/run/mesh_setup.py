"""The distributed set-up of a converted mesh (``specimen.file`` = a ``pdem convert`` .h5):
every rank reads only a slab of the cells, in O(N/P) memory and time, and the specimen is
the same on any rank count (and the same as the mesh read whole, `pdem.specimen.mesh`).

1. **Slabs** (`pdem.specimen.meshfile.read_slab`): rank q reads the cells ``bb[q]`` to
   ``bb[q + 1] - 1`` (`rows.even_bounds`); a block's id is its cell's index in the file.
2. **Shared edges by a distributed hash**: every cell edge, keyed by its two point numbers
   (a < b), goes to rank hash(a, b) mod P; there the records of one edge meet, a pair of
   cells is formed (an edge of three or more cells is refused, naming their cells in the
   source mesh), and the pair goes back to the slab ranks of its two cells.
3. **Neighbours**: each rank asks the slab ranks of its cells' neighbours for their
   vertex rings, so that it holds its cells and the ring of cells around them.
4. **Blocks, interfaces, global values** as in the tiled set-up (`pdem.run.setup`):
   a block-block interface is made by the rank of its lower block id, interface ids come
   from exclusive prefix sums in (block a, block b) order, then the bottom and the top
   platen bonds; the mean block size by an exact sum, the stable time step by a maximum.
5. **Placement** (`parallel.placement.place_rows`): the strips of this rank count are cut
   and every row goes to the rank that owns its strip.

No rank holds more than its slab, the neighbours of its cells and, in step 2, the edge
records that hash to it; no message carries more than O(N/P) rows. The mesh checks of
docs/meshes.md ran when the file was converted; what needs the neighbours across slabs
(an edge of more than two cells) is checked here.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..specimen.meshfile import is_mesh_file, read_header, read_slab
from ..state.model import restored_model
from ..parallel import comm as mpi
from ..parallel.moves import segments
from ..parallel.placement import place_rows
from ..parallel.rows import even_bounds, route_each, slab_rank
from ..specimen.assembly import Assembly
from ..specimen.mesh import edge_records, pair_edges
from .setup import Setup, _assembly, own_rows, tiled_setup


def converted_mesh(job) -> bool:
    """True when the job's specimen is a converted mesh (set up by `mesh_setup`)."""
    return bool(job.specimen.file) and is_mesh_file(job.specimen_file)


def distributed_specimen(job) -> bool:
    """True when every rank builds only its share of the job's specimen (tiled or converted)."""
    return job.specimen.generator == "tiled" or converted_mesh(job)


def distributed_setup(job, comm=None) -> Setup:
    """`setup.tiled_setup` or `mesh_setup`, whichever the job's specimen needs (collective)."""
    if converted_mesh(job):
        return mesh_setup(job, comm)
    return tiled_setup(job, comm)


def _agreed(comm, fn):
    """``fn()`` on every rank; an `InputError` on any is raised on all (the first rank's)."""
    return mpi.agreed(comm, fn, (OSError,), lambda exc: f"cannot read the converted mesh ({exc})")


def edge_ranks(a: np.ndarray, b: np.ndarray, size: int) -> np.ndarray:
    """The rank that pairs the edge of points a and b: a hash of (a, b), mod ``size``."""
    with np.errstate(over="ignore"):
        h = (a.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)) ^ (b.astype(np.uint64) * np.uint64(0xC2B2AE3D27D4EB4F))
        h ^= h >> np.uint64(31)
    return (h % np.uint64(max(size, 1))).astype(np.int64)


def _pairs(comm, bb, cells, lo: int, path: str):
    """Step 2: the pairs (i, j) of this rank's cells with their shared edges (P, Q), sorted
    by (i, j, a, b) (the order of the whole assembly), from all ranks' edge records."""
    size = mpi.size(comm)
    rec = edge_records(cells.vert_ptr, cells.point_id, cells.verts, first=lo)
    rec["file_id"] = cells.file_id[rec["cell"] - lo]
    got = route_each(comm, edge_ranks(rec["a"], rec["b"], size), rec, consume=True)
    pairs, edges, ab, crowded = pair_edges(got, lambda rows: got["file_id"][rows], path)
    got = None  # the edge records that hashed here are done with
    crowded = [c for part in mpi.allgather(comm, crowded) for c in part]
    if crowded:
        raise InputError([m for _, m in sorted(crowded)])
    ri, rj = slab_rank(bb, pairs[:, 0]), slab_rank(bb, pairs[:, 1])
    twice = np.nonzero(rj != ri)[0]
    rows = np.concatenate([np.arange(len(pairs)), twice])
    back = route_each(comm, np.concatenate([ri, rj[twice]]),
                      {"i": pairs[rows, 0], "j": pairs[rows, 1], "a": ab[rows, 0], "b": ab[rows, 1],
                       "edge": edges[rows]})
    order = np.lexsort((back["b"], back["a"], back["j"], back["i"]))
    return np.stack([back["i"][order], back["j"][order]], axis=1).reshape(-1, 2), back["edge"][order]


def _neighbour_rings(comm, bb, cells, lo: int, want: np.ndarray):
    """Step 3: (gid, vertex pointer, vertices) of the cells ``want`` (not this rank's), by gid."""
    rank = mpi.rank(comm)
    asked = route_each(comm, slab_rank(bb, want), {"gid": want, "by": np.full(len(want), rank, np.int64)})
    k = asked["gid"] - lo
    ptr = cells.vert_ptr
    count = np.diff(ptr)[k]
    heads = route_each(comm, asked["by"], {"gid": asked["gid"], "count": count})
    slots = route_each(comm, np.repeat(asked["by"], count), {"xy": cells.verts[segments(ptr, k)]})
    vptr = np.concatenate([[0], np.cumsum(heads["count"])]).astype(np.int64)
    order = np.argsort(heads["gid"], kind="stable")
    sel = segments(vptr, order)
    cnt = heads["count"][order]
    return heads["gid"][order], np.concatenate([[0], np.cumsum(cnt)]).astype(np.int64), slots["xy"][sel]


def _local_assembly(comm, bb, cells, lo: int, hi: int, bounds, path: str):
    """This rank's cells and the ring of their neighbours, in gid order: (gid, assembly)."""
    pairs, edges = _pairs(comm, bb, cells, lo, path)
    ends = np.unique(pairs.ravel())
    want = ends[(ends < lo) | (ends >= hi)]
    ngid, nptr, nxy = _neighbour_rings(comm, bb, cells, lo, want)
    gid = np.concatenate([np.arange(lo, hi, dtype=np.int64), ngid])
    counts = np.concatenate([np.diff(cells.vert_ptr), np.diff(nptr)])
    verts = np.concatenate([cells.verts, nxy]).reshape(-1, 2)
    fixed = np.concatenate([cells.fixed, np.zeros(len(ngid), np.int8)])
    order = np.argsort(gid, kind="stable")  # own cells are one contiguous run of ids
    vptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    sel = segments(vptr, order)
    gid, counts, fixed, verts = gid[order], counts[order], fixed[order], verts[sel]
    ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    local = np.searchsorted(gid, pairs).reshape(-1, 2)
    if len(gid) == 0:
        return gid, _assembly(ptr, verts.reshape(-1, 2), local, edges.reshape(-1, 2, 2), bounds)
    return gid, Assembly.from_csr(ptr, verts, local, edges.reshape(-1, 2, 2), bounds=bounds, fixed=fixed)


def mesh_setup(job, comm=None) -> Setup:
    """This rank's part of the job's converted mesh, placed in the strips of this rank count
    (collective; see the module's docstring). Raises `InputError` on every rank."""
    comm = mpi.normalise(comm)
    rank, size = mpi.rank(comm), mpi.size(comm)
    path = job.specimen_file
    if job.output.cmod_points:
        raise InputError(f"{job.source}: [output] cmod_points: not with a converted mesh ({job.specimen.file}); "
                         "give the mesh file itself (read whole) for a CMOD gauge")
    head = _agreed(comm, lambda: read_header(path))
    n = head["n_cells"]
    bb = even_bounds(n, size)
    lo, hi = int(bb[rank]), int(bb[rank + 1])
    cells = _agreed(comm, lambda: read_slab(path, lo, hi, comm))
    v = cells.verts
    lo_xy = mpi.allreduce_min(comm, v.min(axis=0) if len(v) else np.full(2, np.inf))
    hi_xy = mpi.allreduce_max(comm, v.max(axis=0) if len(v) else np.full(2, -np.inf))
    bounds = (float(lo_xy[0]), float(lo_xy[1]), float(hi_xy[0]), float(hi_xy[1]))
    gid, asm = _agreed(comm, lambda: _local_assembly(comm, bb, cells, lo, hi, bounds, path))
    own = slice(int(np.searchsorted(gid, lo)), int(np.searchsorted(gid, hi)))
    rows, mean_size, dt_crit, groups, n_ifaces, gauge_counts = own_rows(comm, job, asm, gid, own, n, bounds,
                                                                        cells.fields)
    asm = cells = None  # freed before the rows move
    nb, nf, history, axis, cuts, halo = place_rows(comm, job, bb, rows, bounds, mean_size)
    model = restored_model(job, nb, nf, bounds, mean_size, dt_crit, groups, None)
    return Setup(model, history, n, n_ifaces, axis, cuts, halo, gauge_counts)
