"""`pdem validate` of a tiled specimen (``specimen.generator = "tiled"``) in bounded memory:
the checks and figures of the whole build (`validate.check_model`, which builds it with
`setup.tiled_setup` on one process), from the specimen built a batch of tiles at a time.

Each rank takes the tiles of the distributed set-up (`TileGrid.rank_tiles`; one process:
all of them) and builds them in batches of contiguous tiles, each batch as a rank of the
set-up builds its range: the seeds of the batch and of the ring around it, the cells of
its blocks and of their neighbours (`setup._cells`), its blocks and their interfaces. A
block's cell, mass and interfaces have the same bits in any batch, so every value below
is the set-up's, whatever the batch size and the rank count. A batch is dropped once it
has added to the running values:

- the exact sum of the block areas (the mean block size), the block and interface counts;
- the maxima of the blocks' Gershgorin bounds (the stable time step), of the bounding
  radii (the halo width) and of the paste gap of a breakable interface;
- the blocks on the bonded platen faces and in the lateral gauge; the groups' counts, the
  first block already in an earlier group, the ``count`` nearest blocks of a ``near`` group;
- per block, its centroid coordinate along the strip axis and its weight in half units
  (10 bytes): the strips the usable rank count is found from (`validate.usable_ranks`;
  under MPI, `parallel.cuts.distributed_cuts` on each rank's share gives the same cuts).

The edges on the platen faces and in the lateral gauge are found within 1e-7 mean sizes
of a face: the batches use the mean size of the rectangle, and if a vertex lies so close
to that tolerance that the exact mean size would class it otherwise (never seen), the
blocks are built once more with the exact one.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from ..fields import GAUGE_LEFT, GAUGE_RIGHT
from ..state.model import lateral_gauge, run_constants
from ..parallel import comm as mpi
from ..parallel.cuts import distributed_cuts
from ..parallel.reduce import local_sums, to_float
from ..parallel.strips import balanced_cuts, choose_axis, narrowest_if_too_narrow
from ..specimen.outlines import block_count
from ..specimen.tiles import TileGrid
from ..state.arrays import BOTTOM, TOP, build_blocks, build_interfaces
from .validate import Figures, usable_ranks
from .setup import _assembly, _cells, _errors, stable_bounds

BATCH_BLOCKS = 1 << 17  # blocks a batch holds by default (whole tile columns when they fit)
_NO_BLOCK = np.iinfo(np.int64).max


def batch_tiles(grid: TileGrid, blocks: int = BATCH_BLOCKS) -> int:
    """The default tiles a batch: whole columns of tiles across the strip axis (the ring
    around a batch then costs least), as many as hold about ``blocks`` blocks, or part of one
    column."""
    column = grid.ny if grid.axis == 0 else grid.nx
    per_tile = max(1.0, grid.n / grid.n_tiles)
    columns = int(blocks // (per_tile * column))
    return column * columns if columns >= 1 else max(1, int(blocks // per_tile))


class _Groups:
    """The groups' running selections (`setup._groups`, on the blocks of every batch)."""

    def __init__(self, job):
        self.groups = job.groups
        k = len(self.groups)
        self.count = np.zeros(k, dtype=np.int64)
        self.taken = np.full((k, 2), (_NO_BLOCK, -1), dtype=np.int64)  # (smallest gid, its earlier group)
        self.near = {i: (np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 2)))
                     for i, g in enumerate(self.groups) if not g.region and not g.cell_data}
        self.lo, self.hi = np.full(2, np.inf), np.full(2, -np.inf)

    def add(self, pos: np.ndarray, gid: np.ndarray):
        if len(gid) == 0:
            return
        self.lo, self.hi = np.minimum(self.lo, pos.min(axis=0)), np.maximum(self.hi, pos.max(axis=0))
        grp = np.full(len(gid), -1, dtype=np.int64)  # the region groups' marks (the near ones come at the end)
        for i, g in enumerate(self.groups):
            if g.cell_data:
                continue
            if g.region:
                sel = np.nonzero(_inside(pos, g.region))[0]
                self.count[i] += len(sel)
                taken = sel[grp[sel] >= 0]
                if len(taken) and gid[taken[0]] < self.taken[i, 0]:
                    self.taken[i] = (gid[taken[0]], grp[taken[0]])
                grp[sel] = i
            else:
                d = np.hypot(pos[:, 0] - g.near[0], pos[:, 1] - g.near[1])
                dd, gg, pp = self.near[i]
                dd, gg, pp = np.concatenate([dd, d]), np.concatenate([gg, gid]), np.vstack([pp, pos])
                best = np.lexsort((gg, dd))[:g.count]
                self.near[i] = (dd[best], gg[best], pp[best])

    def errors(self, job, comm) -> str:
        """The first group's error, as `setup._groups` raises it ("" for none; collective)."""
        count = mpi.allreduce_sum(comm, self.count)
        lo, hi = mpi.allreduce_min(comm, self.lo), mpi.allreduce_max(comm, self.hi)
        taken = mpi.allgather(comm, self.taken)
        chosen = {}
        for i, (dd, gg, pp) in self.near.items():  # the count nearest of all ranks
            cand = mpi.allgather(comm, (dd, gg, pp))
            dd, gg = np.concatenate([c[0] for c in cand]), np.concatenate([c[1] for c in cand])
            best = np.lexsort((gg, dd))[:self.groups[i].count]
            chosen[i] = (gg[best], np.vstack([c[2] for c in cand])[best])
            count[i] = len(best)
        for i, g in enumerate(self.groups):
            where = f"{job.source}: groups[{i}]"
            if g.cell_data:
                return (f"{where}.cell_data = {g.cell_data!r}: a generated specimen has no cell data "
                        "(cell_data groups select cells of an imported mesh, specimen.file)")
            what = f"region = {list(g.region)}" if g.region else f"near = {list(g.near)}"
            if count[i] == 0:
                return (f"{where}.{what}: selects no block (block centroids lie in [{lo[0]:.4g}, {hi[0]:.4g}] x "
                        f"[{lo[1]:.4g}, {hi[1]:.4g}] m)")
            found = [tuple(int(v) for v in t[i]) for t in taken]
            for j in range(i):  # blocks of a near group in an earlier group, or of this one in an earlier near one
                if g.region and j in chosen:
                    gids = chosen[j][0][_inside(chosen[j][1], g.region)]
                elif i in chosen and self.groups[j].region:
                    gids = chosen[i][0][_inside(chosen[i][1], self.groups[j].region)]
                elif i in chosen and j in chosen:
                    gids = np.intersect1d(chosen[i][0], chosen[j][0])
                else:
                    continue
                found += [(int(v), j) for v in gids]
            block, j = min(found)
            if block != _NO_BLOCK:
                return (f"{where}.{what}: block {block} is already in groups[{j}] ({self.groups[j].name!r}); "
                        "a block belongs to one group at most")
        return ""


def _inside(pos: np.ndarray, region) -> np.ndarray:
    x0, y0, x1, y1 = region
    return (pos[:, 0] >= x0) & (pos[:, 0] <= x1) & (pos[:, 1] >= y0) & (pos[:, 1] <= y1)


class _Scan:
    """The running values of the batches of one rank (see the module's docstring)."""

    def __init__(self, job, n_mine: int):
        self.area = np.zeros(local_sums([np.zeros(0)]).shape, dtype=np.int64)
        self.n_bb = 0
        self.n_platen = np.zeros(2, dtype=np.int64)  # bonds to the bottom and the top platen
        self.on_face = np.zeros(2, dtype=np.int64)  # block edges on the bottom and the top face
        self.gauge = np.zeros(2, dtype=np.int64)
        self.top = np.zeros(3)  # max omega^2, longest breakable paste gap, largest radius
        self.gap = math.inf  # how near a vertex's distance to a face comes to the tolerance
        self.coord = np.empty(n_mine)
        self.weight2 = np.empty(n_mine, dtype=np.int16)
        self.groups = _Groups(job)


def _scan_batch(job, grid: TileGrid, tiles: list, band: float, tol: float, s: _Scan, first: int):
    """Build the blocks of ``tiles`` (their ids from ``first`` on, on this rank) and add them
    to ``s``."""
    load = job.loading
    w, h = grid.width, grid.height
    lo, hi = int(grid.offsets[tiles[0]]), int(grid.offsets[tiles[-1] + 1])
    if hi == lo:
        return
    gid, (want, ptr, verts, pairs, edges) = _cells(grid, tiles, lo, hi, band)
    wgid = gid[want]
    s0, s1 = int(np.searchsorted(wgid, lo)), int(np.searchsorted(wgid, hi))
    own = slice(s0, s1)
    asm = _assembly(ptr, verts, pairs, edges, (0.0, 0.0, w, h))
    s.area += local_sums([asm.area[own]])
    v = asm.verts
    d = np.concatenate([np.abs(v[:, 0]), np.abs(v[:, 0] - w), np.abs(v[:, 1]), np.abs(v[:, 1] - h)])
    s.gap = min(s.gap, float(np.abs(d - tol).min()))
    platen_edges = []
    if load.test != "none" and load.platens in ("fixed", "glued"):
        for k, level, outward in ((BOTTOM, 0.0, (0.0, -1.0)), (TOP, h, (0.0, 1.0))):
            cells, p, q = asm.boundary_edges(level, tol)
            keep = (cells >= s0) & (cells < s1)
            s.on_face[k] += int(np.count_nonzero(keep))
            platen_edges.append((k, cells[keep], p[keep], q[keep], outward))
    b = build_blocks(asm, job)
    b.block_id[:] = wgid
    gauge = lateral_gauge(asm, load.lateral_band, tol)[own]
    s.gauge += (np.count_nonzero(gauge == GAUGE_LEFT), np.count_nonzero(gauge == GAUGE_RIGHT))
    s.groups.add(b.position[own], wgid[own])
    f = build_interfaces(asm, job, platen_edges)
    omega2 = stable_bounds(job, b, f, own)
    ia, ib = f.ia.astype(np.int64), f.ib.astype(np.int64)
    s.n_bb += int(np.count_nonzero((ib >= 0) & (ia >= s0) & (ia < s1)))
    s.n_platen += (np.count_nonzero(ib == -1 - BOTTOM), np.count_nonzero(ib == -1 - TOP))
    longest = float(f.length[f.breakable.astype(bool)].max()) if f.breakable.any() else 0.0
    s.top = np.maximum(s.top, (omega2.max(), longest, b.radius[own].max()))
    degree = np.bincount(ia, minlength=b.n) + np.bincount(ib[ib >= 0], minlength=b.n)
    s.coord[lo - first:hi - first] = b.position[own, grid.axis]
    s.weight2[lo - first:hi - first] = 2 + degree[own]


def _first_tolerance(width: float, height: float, n: int) -> float:
    """The tolerance of the faces [m] at the mean size of the rectangle (checked after the scan)."""
    return 1e-7 * math.sqrt(width * height / n)


def check_tiled(job, comm=None, ranks: int | None = None, batch: int | None = None) -> Figures:
    """The figures and checks of `validate.check_model` on the job's tiled specimen, built
    ``batch`` tiles at a time (default `batch_tiles`) on each rank of ``comm`` (collective;
    None: one process). ``ranks``: the rank count whose strips are checked (default: the
    size of ``comm``). Raises `InputError` on every rank, with the message of the whole build."""
    comm = mpi.normalise(comm)
    rank, size = mpi.rank(comm), mpi.size(comm)
    spec = job.specimen
    n = block_count(spec)
    w, h = float(spec.width), float(spec.height)
    axis = choose_axis(w, h, job.parallel.axis)
    grid = TileGrid(w, h, n, axis, spec.seed, spec.seeding)
    tb = grid.rank_tiles(size)
    first, last = int(grid.offsets[tb[rank]]), int(grid.offsets[tb[rank + 1]])
    k = batch or batch_tiles(grid)
    band = min(6.0 * grid.spacing, max(w, h))
    tol = _first_tolerance(w, h, n)
    while True:
        s = _Scan(job, last - first)
        for t0 in range(int(tb[rank]), int(tb[rank + 1]), k):
            _scan_batch(job, grid, list(range(t0, min(t0 + k, int(tb[rank + 1])))), band, tol, s, first)
        area = to_float(mpi.allreduce_sum(comm, s.area)[0])
        mean_size = math.sqrt(area / n)
        exact = 1e-7 * mean_size
        gap = float(mpi.allreduce_min(comm, np.array([s.gap]))[0])
        if exact == tol or abs(exact - tol) < gap:
            break
        tol = exact  # a vertex that the exact tolerance may class otherwise: once more with it

    # the set-up's errors, in its order: platen faces, groups, time step, energy, gauge
    counts = mpi.allreduce_sum(comm, np.concatenate([s.on_face, s.gauge, s.n_platen, [s.n_bb]]))
    if job.loading.test != "none" and job.loading.platens in ("fixed", "glued"):
        for k, level in ((BOTTOM, 0.0), (TOP, h)):
            if counts[k] == 0:
                raise InputError(f"{job.source}: [loading] platens = {job.loading.platens!r}: no block edge lies "
                                 f"on the {'bottom' if k == BOTTOM else 'top'} face y = {level:g}")
    message = s.groups.errors(job, comm)
    if message:
        raise InputError(message)
    top = mpi.allreduce_max(comm, s.top)
    dt_crit = 2.0 / math.sqrt(top[0]) if top[0] > 0 else math.inf
    errors = _errors(job, dt_crit, float(top[1]), (int(counts[2]), int(counts[3])), (0.0, 0.0, w, h))
    if errors:
        raise InputError(errors)
    dt, alpha, local, _, _ = run_constants(job, dt_crit, h, w)

    # the strips: usable rank count, and those of the run's rank count
    halo = 2.0 * float(top[2]) + job.contact.skin * mean_size
    ext = mpi.allreduce_max(comm, np.array([-s.coord.min() if len(s.coord) else -np.inf,
                                            s.coord.max() if len(s.coord) else -np.inf]))
    c_lo, c_hi = float(-ext[0]), float(ext[1])
    gid = np.arange(first, last, dtype=np.int64)

    def cuts(m):
        if comm is None:
            return balanced_cuts(s.coord, 0.5 * s.weight2, m)
        return distributed_cuts(comm, s.coord, gid, s.weight2, m)

    if comm is None:
        usable = usable_ranks(s.coord, 0.5 * s.weight2, halo)
    else:
        usable = max(1, int((c_hi - c_lo) / halo))
        while usable > 1 and narrowest_if_too_narrow(cuts(usable), halo, c_lo, c_hi) is not None:
            usable -= 1
    ranks = size if ranks is None else ranks
    name = "xy"[axis]
    if ranks > 1:
        narrowest = narrowest_if_too_narrow(cuts(ranks), halo, c_lo, c_hi)
        if narrowest is not None:
            raise InputError(f"{job.source}: ranks = {ranks}: the strips along {name} would be narrower than the "
                             f"halo width {halo:.3g} m (narrowest {narrowest:.3g} m); use at most {usable} "
                             f"rank{'s' if usable > 1 else ''} for this specimen")
    n_ifaces = int(counts[4] + counts[5] + counts[6])
    return Figures(n, n_ifaces, float(dt), float(dt_crit), float(alpha), float(local), usable, name, halo, mean_size)
