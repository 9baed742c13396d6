"""The distributed set-up (``specimen.generator = "tiled"``): every rank builds only its share
of the specimen, in O(N/P) memory and time, the same specimen on any rank count.

1. **Tiles** (`pdem.specimen.tiles`): the rectangle is cut into fixed tiles, each with a
   known block count and its own random stream. Rank q generates the tiles
   ``tb[q]`` to ``tb[q + 1] - 1`` (contiguous block ids, near-equal counts) and takes the
   seeds of those tiles and those of the ring of tiles around them within
   `MARGIN_SPACINGS` mean spacings (all of the ring if a cell needs more).
2. **Cells** (`pdem.specimen.local_voronoi`) of its blocks and of their neighbours, with
   the same bits wherever they are computed.
3. **Blocks and interfaces** (`state.build_blocks`, `state.build_interfaces`) of its
   blocks. A block-block interface is made by the rank of its lower block id; interface ids
   come from exclusive prefix sums over the ranks in block-id order: the block-block
   interfaces in (block a, block b) order, then the bottom and the top platen bonds.
4. **Global values** by reductions: the mean block size (an exact sum of the areas,
   `parallel.reduce`), the stable time step (a maximum over the blocks of each block's
   Gershgorin bound, summed over all its interfaces in that order), the largest radius,
   the groups (a region by the centroids; ``near`` by the ``count`` smallest (distance,
   id) over the ranks), the lateral gauge's blocks.
5. **Placement** (`parallel.placement.place_rows`): the strips of this rank count are cut
   and every row goes to its owner, as a restart does.

No rank holds more than its tiles, the ring around them and its strip; no message carries
more than O(N/P) rows. The specimen differs from the whole generator's
(``generator = "whole"``, `pdem.specimen.generate.make_assembly`): its seeds come from the tiles'
streams.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..checks.model import fracture_energy_bound_errors, lateral_gauge_errors, time_step_limit_errors
from ..errors import InputError
from ..fields import BLOCK_ARRAYS, GAUGE_LEFT, GAUGE_RIGHT, IFACE_ARRAYS, STARTS_ZERO
from ..state.groups import group_info, mark
from ..kernels.springs import stable_time_step_bound
from ..state.model import Model, lateral_gauge, restored_model
from ..parallel import comm as mpi
from ..parallel.reduce import exact_sums
from ..parallel.strips import choose_axis
from ..specimen.outlines import block_count
from ..specimen.assembly import Assembly
from ..specimen.local_voronoi import local_cells
from ..specimen.strength import strength_factors
from ..specimen.tiles import TileGrid
from ..state.arrays import BOTTOM, TOP, build_blocks, build_interfaces
from .detection import empty_history
from ..parallel.placement import place_rows


@dataclass
class Setup:
    """What a `Simulation` starts from after the distributed set-up: this rank's part."""

    model: Model  # its blocks (owned, then ghosts) and interfaces are this rank's
    contacts: tuple  # (key, amax, fnmax, ut): none yet
    n_blocks: int
    n_interfaces: int
    axis: int
    cuts: np.ndarray
    halo: float
    gauge_counts: tuple  # blocks of the lateral gauge on the left and the right face, all ranks


MARGIN_SPACINGS = 8.0  # how far beyond its tiles a rank takes the seeds it tessellates with


def _near(grid: TileGrid, mine: np.ndarray, x, y, margin: float):
    """True where (x, y), a point of the specimen, lies in a tile of ``mine`` (a mask over the
    tiles) or within ``margin`` of one."""
    tx = np.clip(np.floor(x / grid.tw).astype(np.int64), 0, grid.nx - 1)
    ty = np.clip(np.floor(y / grid.th).astype(np.int64), 0, grid.ny - 1)
    out = mine[grid.tile(tx, ty)]
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            if dx == dy == 0:
                continue
            ux, uy = tx + dx, ty + dy
            inside = (ux >= 0) & (ux < grid.nx) & (uy >= 0) & (uy < grid.ny)
            has = inside & mine[grid.tile(np.clip(ux, 0, grid.nx - 1), np.clip(uy, 0, grid.ny - 1))]
            ex = np.maximum(np.maximum(ux * grid.tw - x, x - (ux + 1) * grid.tw), 0.0)
            ey = np.maximum(np.maximum(uy * grid.th - y, y - (uy + 1) * grid.th), 0.0)
            out |= has & (np.hypot(ex, ey) <= margin)
    return out


def _known(grid: TileGrid, mine: np.ndarray, band: float, margin: float):
    """``known(x, y)``: True where every seed near (x, y) is held: within ``margin`` of a tile
    of ``mine`` (a mask over the tiles), or beyond a side (within ``band``) over such a
    place's mirror."""
    w, h = grid.width, grid.height

    def known(x, y):
        ok = (x > -band) & (x < w + band) & (y > -band) & (y < h + band)
        xr = np.where(x < 0, -x, np.where(x > w, 2 * w - x, x))
        yr = np.where(y < 0, -y, np.where(y > h, 2 * h - y, y))
        return ok & _near(grid, mine, xr, yr, margin)
    return known


def _cells(grid: TileGrid, mine_tiles: list, lo: int, hi: int, band: float):
    """(gid of the seeds held, the cells of `local_voronoi.local_cells`) of this rank's blocks
    lo..hi-1: the seeds of its tiles and of the ring around them within `MARGIN_SPACINGS`
    of its tiles (all of the ring when that is not enough for a cell)."""
    loaded = np.array(sorted(grid.ring(mine_tiles)), dtype=np.int64)
    seeds = grid.seeds(loaded)
    pts = np.vstack([seeds[int(t)] for t in loaded])
    gid = np.concatenate([grid.gids(int(t)) for t in loaded])
    del seeds
    mine = np.zeros(grid.n_tiles, dtype=bool)
    mine[mine_tiles] = True
    for margin in (MARGIN_SPACINGS * grid.spacing, np.inf):  # inf: every seed of the ring
        keep = np.nonzero(_near(grid, mine, pts[:, 0], pts[:, 1], margin))[0]
        p, g = pts[keep], gid[keep]
        own = np.nonzero((g >= lo) & (g < hi))[0]
        try:
            return g, local_cells(p, g, own, grid.width, grid.height, band, grid.spacing,
                                  _known(grid, mine, band, margin))
        except RuntimeError:
            if np.isinf(margin):
                raise
    raise AssertionError("unreachable")  # pragma: no cover


def _groups(job, comm, b, mine: slice, cell_data=None):
    """Set the group arrays of this rank's blocks ``mine`` of ``b`` (all ranks agree on the
    selection); returns the GroupInfo tuple. Raises `InputError` as `groups.apply_groups`.
    ``cell_data``: the cell-data fields of these blocks (a converted mesh), else None."""
    pos, gid = b.position[mine], b.block_id[mine]
    info = []
    for i, g in enumerate(job.groups):
        where = f"{job.source}: groups[{i}]"
        if g.cell_data and cell_data is not None:
            if g.cell_data not in cell_data:
                raise InputError(f"{where}.cell_data = {g.cell_data!r}: no such cell-data field in "
                                 f"{job.specimen.file} (fields: {', '.join(sorted(cell_data)) or 'none'})")
            sel = np.nonzero(cell_data[g.cell_data] == g.value)[0]
            what = f"cell_data = {g.cell_data!r}, value = {g.value:g}"
        elif g.cell_data:
            raise InputError(f"{where}.cell_data = {g.cell_data!r}: a generated specimen has no cell data "
                             "(cell_data groups select cells of an imported mesh, specimen.file)")
        elif g.region:
            x0, y0, x1, y1 = g.region
            sel = np.nonzero((pos[:, 0] >= x0) & (pos[:, 0] <= x1) & (pos[:, 1] >= y0) & (pos[:, 1] <= y1))[0]
            what = f"region = {list(g.region)}"
        else:
            d = np.hypot(pos[:, 0] - g.near[0], pos[:, 1] - g.near[1])
            best = np.lexsort((gid, d))[:g.count]
            cand = mpi.allgather(comm, (d[best], gid[best]))
            dd = np.concatenate([c[0] for c in cand])
            gg = np.concatenate([c[1] for c in cand]).astype(np.int64)
            chosen = gg[np.lexsort((gg, dd))[:g.count]]
            sel = np.nonzero(np.isin(gid, chosen))[0]
            what = f"near = {list(g.near)}"
        count = mpi.total(comm, len(sel))
        if count == 0:
            lo = mpi.allreduce_min(comm, pos.min(axis=0) if len(pos) else np.full(2, np.inf))
            hi = mpi.allreduce_max(comm, pos.max(axis=0) if len(pos) else np.full(2, -np.inf))
            raise InputError(f"{where}.{what}: selects no block (block centroids lie in [{lo[0]:.4g}, {hi[0]:.4g}] x "
                             f"[{lo[1]:.4g}, {hi[1]:.4g}] m)")
        grp = b.group[mine]
        taken = np.nonzero(grp[sel] >= 0)[0]
        msg = ""
        if len(taken):
            j = int(grp[sel[taken[0]]])
            msg = (f"{where}.{what}: block {int(gid[sel[taken[0]]])} is already in groups[{j}] "
                   f"({job.groups[j].name!r}); a block belongs to one group at most")
        msg = mpi.first_message(comm, msg)
        if msg:
            raise InputError(msg)
        idx = np.arange(mine.start, mine.stop)[sel]
        mark(b, idx, i, g)
        info.append(group_info(g, count, float(exact_sums(comm, [b.mass[idx]])[0])))
    return tuple(info)


def tiled_setup(job, comm=None) -> Setup:
    """This rank's part of the job's tiled specimen, placed in the strips of this rank count
    (collective; see the module's docstring). Raises `InputError` for what needs the
    specimen (as `pdem.run.validate.check_model` does for the whole generator), on every rank."""
    comm = mpi.normalise(comm)
    rank, size = mpi.rank(comm), mpi.size(comm)
    spec = job.specimen
    n = block_count(spec)
    w, h = float(spec.width), float(spec.height)
    bounds = (0.0, 0.0, w, h)
    axis = choose_axis(w, h, job.parallel.axis)
    grid = TileGrid(w, h, n, axis, spec.seed, spec.seeding)
    tb = grid.rank_tiles(size)
    bb = grid.offsets[tb]
    lo, hi = int(bb[rank]), int(bb[rank + 1])
    mine_tiles = list(range(int(tb[rank]), int(tb[rank + 1])))
    band = min(6.0 * grid.spacing, max(w, h))
    if hi > lo:
        gid, (want, ptr, verts, pairs, edges) = _cells(grid, mine_tiles, lo, hi, band)
    else:
        gid, want, ptr = np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(1, np.int64)
        verts, pairs, edges = np.zeros((0, 2)), np.zeros((0, 2), np.int64), np.zeros((0, 2, 2))
    wgid = gid[want]
    s0, s1 = int(np.searchsorted(wgid, lo)), int(np.searchsorted(wgid, hi))  # this rank's blocks in `want`
    own = slice(s0, s1)
    asm = _assembly(ptr, verts, pairs, edges, bounds)
    del gid, want, ptr, verts, pairs, edges
    rows, mean_size, dt_crit, groups, n_ifaces, gauge_counts = own_rows(comm, job, asm, wgid, own, n, bounds)
    del asm
    nb, nf, history, axis, cuts, halo = place_rows(comm, job, bb, rows, bounds, mean_size)
    model = restored_model(job, nb, nf, bounds, mean_size, dt_crit, groups, None)
    return Setup(model, history, n, n_ifaces, axis, cuts, halo, gauge_counts)


def own_rows(comm, job, asm, gid, own: slice, n: int, bounds: tuple, cell_data=None) -> tuple:
    """What a distributed set-up does after the cells (tiled or converted mesh): from this
    rank's cells ``asm`` (global ids ``gid``; ``own`` its own blocks, the rest their
    neighbours) of an ``n``-block specimen inside ``bounds``, the global values, the checks
    that need the specimen, the interface ids and the rows of this rank's blocks and
    interfaces for `place_rows` (collective; `InputError` on every rank). ``cell_data``: the
    converted mesh's cell-data fields of ``own``, else None. Returns (rows, mean size,
    stable time step, groups, interface count, lateral gauge counts)."""
    load, mat, con = job.loading, job.material, job.contact
    s0, s1 = own.start, own.stop
    # global constants: the mean block size, by an exact sum of the areas
    area_sum = exact_sums(comm, [asm.area[own]])[0]
    mean_size = math.sqrt(area_sum / n)
    tol = 1e-7 * mean_size
    bonded = load.test != "none" and load.platens in ("fixed", "glued")
    platen_edges = []
    if bonded:
        for k, level, outward in ((BOTTOM, bounds[1], (0.0, -1.0)), (TOP, bounds[3], (0.0, 1.0))):
            cells, p, q = asm.boundary_edges(level, tol)
            keep = (cells >= s0) & (cells < s1)
            if mpi.total(comm, int(np.count_nonzero(keep))) == 0:
                raise InputError(f"{job.source}: [loading] platens = {load.platens!r}: no block edge lies on the "
                                 f"{'bottom' if k == BOTTOM else 'top'} face y = {level:g}")
            platen_edges.append((k, cells[keep], p[keep], q[keep], outward))
    b = build_blocks(asm, job)
    b.block_id[:] = gid
    b.gauge[:] = lateral_gauge(asm, load.lateral_band, tol)
    groups = _groups(job, comm, b, own, cell_data)
    f = mpi.agreed(comm, lambda: build_interfaces(asm, job, platen_edges))

    # the stable time step: each own block's bound from all its interfaces (as build_model)
    omega2 = stable_bounds(job, b, f, own)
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
        f.strength_factor[emit, 0] = strength_factors(job.specimen.seed, ids[emit], mat.strength_spread)

    counts = mpi.allreduce_sum(comm, np.array([np.count_nonzero(b.gauge[own] == GAUGE_LEFT),
                                               np.count_nonzero(b.gauge[own] == GAUGE_RIGHT)], dtype=np.int64))
    gauge_counts = (int(counts[0]), int(counts[1]))
    errors = _errors(job, dt_crit, float(top[1]), gauge_counts, bounds)
    if errors:
        raise InputError(errors)

    # the rows of this rank's blocks and interfaces, to their owners
    # (not the fields that start at zero: they are made where the rows land, `place_rows`)
    zero = {"blocks": _trailing(b, BLOCK_ARRAYS), "ifaces": _trailing(f, IFACE_ARRAYS)}
    blocks = {name: np.ascontiguousarray(getattr(b, name)[own]) for name in BLOCK_ARRAYS if name not in STARTS_ZERO}
    blocks["shape_count"] = np.diff(b.shape_ptr)[own]
    rows = {"blocks": blocks, "xy": np.ascontiguousarray(b.shape_xy[b.shape_ptr[s0]:b.shape_ptr[s1]]),
            "ifaces": _emitted(f, emit),
            "contacts": dict(zip(("key", "amax", "fnmax", "ut"), empty_history(con.friction_model == "spring"))),
            "zero": zero}
    return rows, mean_size, dt_crit, groups, base, gauge_counts


def _emitted(f, emit: np.ndarray) -> dict:
    """The rows ``emit`` of every interface column but those that start at zero
    (`fields.STARTS_ZERO`), each column taken out of ``f`` as it is copied (one column's two
    copies alive at a time; none when every row is emitted)."""
    every = bool(np.all(emit))
    out = {}
    for name in IFACE_ARRAYS:
        col = getattr(f, name)
        setattr(f, name, None)
        if name not in STARTS_ZERO:
            out[name] = col if every else np.ascontiguousarray(col[emit])
        del col
    return out


def _trailing(obj, names) -> dict:
    """{name: trailing shape} of the columns ``names`` of ``obj`` that start at zero (what
    `place_rows` makes where the rows land)."""
    return {name: tuple(getattr(obj, name).shape[1:]) for name in names if name in STARTS_ZERO}


def stable_bounds(job, b, f, own: slice) -> np.ndarray:
    """The Gershgorin bound omega^2 [1/s^2] of each block ``own`` of ``b``, from all its
    interfaces in ``f`` and a contact at 1 % overlap (as `model.build_model`)."""
    mat, con = job.material, job.contact
    omega2 = stable_time_step_bound(f.ia, f.ib, f.rho_a, f.rho_b, f.tangent, f.width, f.kn, f.ks,
                                    mat.springs_per_interface, b.mass, b.inertia)[own]
    t, l0 = job.specimen.thickness, con.reference_length
    k_contact = t * (con.a1 / l0 + 2.0 * con.a2 * 0.01 * b.area[own] / l0 ** 3) * 2.0 * b.radius[own]
    if con.friction_model == "spring":
        k_contact = k_contact * (1.0 + con.tangential_stiffness_ratio)
    return omega2 + 2.0 * 2.0 * k_contact * (1.0 / b.mass[own] + b.radius[own] ** 2 / b.inertia[own])


def _assembly(ptr, verts, pairs, edges, bounds) -> Assembly:
    if len(ptr) == 1:  # no cell on this rank
        a = Assembly.__new__(Assembly)
        a.vert_ptr, a.verts, a.pairs, a.edges, a.bounds = ptr, verts, pairs, edges, bounds
        a.fixed, a.seeds = np.zeros(0, np.int8), None
        a.area, a.centroid, a.polar_moment = np.zeros(0), np.zeros((0, 2)), np.zeros(0)
        return a
    return Assembly.from_csr(ptr, verts, pairs, edges, bounds=bounds)


def _errors(job, dt_crit: float, longest_paste: float, gauge_counts: tuple, bounds: tuple) -> list[str]:
    """What `pdem.run.validate.check_model` refuses that needs the specimen, from the global values."""
    return (time_step_limit_errors(job, dt_crit) + fracture_energy_bound_errors(job, longest_paste)
            + lateral_gauge_errors(job, gauge_counts, bounds))
