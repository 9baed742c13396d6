"""The distributed set-up of a converted mesh (``specimen.file`` = a ``pdem convert`` .h5):
every rank reads only a slab of the cells, in O(N/P) memory and time, and the specimen is
the same on any rank count (and the same as the mesh read whole, `pdem.specimen.mesh`).

1. **Slabs** (`pdem.io.meshfile.read_slab`): rank q reads the cells ``bb[q]`` to
   ``bb[q + 1] - 1`` (`rows.even_bounds`); a block's id is its cell's index in the file.
2. **Shared edges by a distributed hash**: every cell edge, keyed by its two point numbers
   (a < b), goes to rank hash(a, b) mod P; there the records of one edge meet, a pair of
   cells is formed (an edge of three or more cells is refused, naming their cells in the
   source mesh), and the pair goes back to the slab ranks of its two cells.
3. **Neighbours**: each rank asks the slab ranks of its cells' neighbours for their
   vertex rings, so that it holds its cells and the ring of cells around them.
4. **Blocks, interfaces, global values** as in the tiled set-up (`pdem.driver.setup`):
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

import math

import numpy as np

from ..errors import InputError
from ..fields import BLOCK_ARRAYS, GAUGE_LEFT, GAUGE_RIGHT, IFACE_ARRAYS
from ..io.meshfile import is_mesh_file, read_header, read_slab
from ..kernels.springs import stable_time_step_bound
from ..model import lateral_gauge, restored_model
from ..parallel import comm as mpi
from ..parallel.moves import segments
from ..parallel.placement import place_rows
from ..parallel.reduce import exact_sums
from ..parallel.rows import even_bounds, route_each, slab_rank
from ..specimen.assembly import Assembly
from ..specimen.mesh import edge_records, pair_edges
from ..specimen.strength import strength_factors
from ..state import BOTTOM, TOP, build_blocks, build_interfaces
from .detection import empty_history
from .setup import Setup, _assembly, _groups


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
    from .setup import tiled_setup
    return tiled_setup(job, comm)


def _agreed(comm, fn):
    """``fn()`` on every rank; an `InputError` on any is raised on all (the first rank's)."""
    msg, out = "", None
    try:
        out = fn()
    except InputError as exc:
        msg = str(exc)
    except OSError as exc:
        msg = f"cannot read the converted mesh ({exc})"
    msg = mpi.first_message(comm, msg)
    if msg:
        raise InputError(msg)
    return out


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
    load, mat, con, spec = job.loading, job.material, job.contact, job.specimen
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
    x0, y0, x1, y1 = bounds
    gid, asm = _agreed(comm, lambda: _local_assembly(comm, bb, cells, lo, hi, bounds, path))
    s0, s1 = int(np.searchsorted(gid, lo)), int(np.searchsorted(gid, hi))
    own = slice(s0, s1)

    # global constants: the mean block size, by an exact sum of the areas
    area_sum = exact_sums(comm, [asm.area[own]])[0]
    mean_size = math.sqrt(area_sum / n)
    tol = 1e-7 * mean_size
    bonded = load.test != "none" and load.platens in ("fixed", "glued")
    platen_edges = []
    if bonded:
        for k, level, outward in ((BOTTOM, y0, (0.0, -1.0)), (TOP, y1, (0.0, 1.0))):
            found, p, q = asm.boundary_edges(level, tol)
            keep = (found >= s0) & (found < s1)
            if mpi.total(comm, int(np.count_nonzero(keep))) == 0:
                raise InputError(f"{job.source}: [loading] platens = {load.platens!r}: no block edge lies on the "
                                 f"{'bottom' if k == BOTTOM else 'top'} face y = {level:g}")
            platen_edges.append((k, found[keep], p[keep], q[keep], outward))
    b = build_blocks(asm, job)
    b.block_id[:] = gid
    b.gauge[:] = lateral_gauge(asm, load.lateral_band, tol)
    groups = _groups(job, comm, b, own, cells.fields)
    f = _agreed(comm, lambda: build_interfaces(asm, job, platen_edges))

    # the stable time step: each own block's bound from all its interfaces (as build_model)
    omega2 = stable_time_step_bound(f.ia, f.ib, f.rho_a, f.rho_b, f.tangent, f.width, f.kn, f.ks,
                                    mat.springs_per_interface, b.mass, b.inertia)[own]
    l0 = con.reference_length
    k_contact = spec.thickness * (con.a1 / l0 + 2.0 * con.a2 * 0.01 * b.area[own] / l0 ** 3) * 2.0 * b.radius[own]
    if con.friction_model == "spring":
        k_contact = k_contact * (1.0 + con.tangential_stiffness_ratio)
    omega2 = omega2 + 2.0 * 2.0 * k_contact * (1.0 / b.mass[own] + b.radius[own] ** 2 / b.inertia[own])
    top = mpi.allreduce_max(comm, np.array([omega2.max() if len(omega2) else 0.0,
                                            float(f.length[f.breakable.astype(bool)].max())
                                            if f.breakable.any() else 0.0]))
    dt_crit = 2.0 / math.sqrt(top[0]) if top[0] > 0 else math.inf

    # interface ids: this rank's block-block interfaces (the lower block is its), then platen bonds
    ia, ib = f.ia.astype(np.int64), f.ib.astype(np.int64)
    pair = ib >= 0
    emit_bb = pair & (ia >= s0) & (ia < s1)
    k_bb = int(np.count_nonzero(emit_bb))
    ids = np.full(f.n, -1, dtype=np.int64)
    ids[emit_bb] = mpi.exscan(comm, k_bb) + np.arange(k_bb)
    base = mpi.total(comm, k_bb)
    for k in (BOTTOM, TOP):
        on = ib == -1 - k
        c = int(np.count_nonzero(on))
        ids[on] = base + mpi.exscan(comm, c) + np.arange(c)
        base += mpi.total(comm, c)
    emit = ids >= 0
    f.interface_id[:] = ids
    f.block_a[:] = gid[ia]
    f.block_b[:] = np.where(pair, gid[np.maximum(ib, 0)], ib)
    if mat.strength_spread > 0:
        f.strength_factor[emit, 0] = strength_factors(spec.seed, ids[emit], mat.strength_spread)

    counts = mpi.allreduce_sum(comm, np.array([np.count_nonzero(b.gauge[own] == GAUGE_LEFT),
                                               np.count_nonzero(b.gauge[own] == GAUGE_RIGHT)], dtype=np.int64))
    gauge_counts = (int(counts[0]), int(counts[1]))
    from ..validate import fracture_energy_bound_errors, lateral_gauge_errors, time_step_limit_errors
    errors = (time_step_limit_errors(job, dt_crit) + fracture_energy_bound_errors(job, float(top[1]))
              + lateral_gauge_errors(job, gauge_counts, bounds))
    if errors:
        raise InputError(errors)

    # the rows of this rank's blocks and interfaces, to the owners of their strips
    blocks = {name: np.ascontiguousarray(getattr(b, name)[own]) for name in BLOCK_ARRAYS}
    blocks["shape_count"] = np.diff(b.shape_ptr)[own]
    rows = {"blocks": blocks, "xy": np.ascontiguousarray(b.shape_xy[b.shape_ptr[s0]:b.shape_ptr[s1]]),
            "ifaces": {name: np.ascontiguousarray(getattr(f, name)[emit]) for name in IFACE_ARRAYS},
            "contacts": dict(zip(("key", "amax", "fnmax", "ut"), empty_history(con.friction_model == "spring")))}
    del b, f
    asm = cells = None  # freed before the rows move
    nb, nf, history, axis, cuts, halo = place_rows(comm, job, bb, rows, bounds, mean_size)
    model = restored_model(job, nb, nf, bounds, mean_size, dt_crit, groups, None)
    return Setup(model, history, n, base, axis, cuts, halo, gauge_counts)
