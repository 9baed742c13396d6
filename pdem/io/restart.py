"""A restart from checkpoint.h5 on any rank count, each rank reading a slab (collective).

`load_checkpoint` does what a restart needs before the first step, with no O(N) message
and no specimen built again:

1. every rank reads the header (attributes and small datasets, `checkpoint.read_header`),
   then the rows of its share of whole chunks (`rows.chunk_bounds`: blocks with their
   vertices and contacts, interfaces) and checks each chunk's digest;
2. the strips of the new rank count: the weight of a block (1 + 0.5 per interface) is
   counted from the interface slabs (`rows.count_ids`), and `cuts.distributed_cuts` places
   the cuts the one-rank planner (`strips.plan_strips`) would place on the whole assembly;
3. each block row goes to its owner, and as a ghost to the neighbours within the halo;
   each interface and contact row to the owners of its two blocks, whom the rank that read
   the block's row names (`rows.owners_of`); all of it as NumPy ``Alltoallv``;
4. the model is made from those rows and the specimen's constants the checkpoint stored
   (`model.restored_model`): the time step, damping and platen speed follow the job (the
   `Simulation` checks the time step against the stored stable limit);
5. rank 0 reads the crack events up to the checkpoint from checkpoint-events.bin.

A problem found on any rank (a corrupted chunk, an unreadable file, strips narrower than
the halo) is raised on every rank as the same one-line `InputError`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..fields import BLOCK_ARRAYS, BLOCK_DTYPES
from ..gauges import CmodGauge
from ..groups import GroupInfo
from ..model import Model, restored_model
from ..parallel import comm as mpi
from ..parallel.cuts import distributed_cuts
from ..parallel.rows import chunk_bounds, count_ids, owners_of, route_each
from ..parallel.strips import Strips, choose_axis
from ..state import Blocks, ifaces_from_records
from . import events as event_log
from .checkpoint import READ_ERRORS, check_compatible, read_header, read_slab


@dataclass
class Restored:
    """What a `Simulation` continues from: this rank's part of a checkpoint."""

    path: str
    attrs: dict
    history: dict
    model: Model  # its blocks (owned, then ghosts) and interfaces are this rank's
    contacts: tuple  # (key, amax, fnmax, ut) of the touching pairs of this rank's blocks, by key
    n_blocks: int
    axis: int
    cuts: np.ndarray
    halo: float
    events: np.ndarray | None  # rank 0: the crack events up to the checkpoint (`events.RECORD` rows)
    log: event_log.EventLog = field(default_factory=event_log.EventLog)


def _agreed(comm, fn):
    """``fn()`` on every rank; an error on any is raised on all, as the first rank's line."""
    msg, out = "", None
    try:
        out = fn()
    except InputError as exc:
        msg = str(exc)
    except READ_ERRORS as exc:
        msg = f"not a readable checkpoint ({type(exc).__name__}: {exc})"
    msg = mpi.first_message(comm, msg)
    if msg:
        raise InputError(msg)
    return out


def _groups(job, attrs: dict, path: str) -> tuple:
    """The GroupInfo of the job's [[groups]], with the block count and mass of the checkpoint's."""
    saved = json.loads(attrs["groups"])
    names = [g.name for g in job.groups]
    if names != [g[0] for g in saved] or [g.kind for g in job.groups] != [g[1] for g in saved]:
        raise InputError(f"{path}: the job's [[groups]] ({', '.join(names) or 'none'}) differ from the checkpoint's "
                         f"({', '.join(g[0] for g in saved) or 'none'}); a restart continues the same specimen")
    out = []
    for g, (_, _, count, mass) in zip(job.groups, saved):
        velocity = tuple(float(v) for v in g.velocity) if g.kind == "velocity" else (0.0, 0.0)
        force = tuple(float(v) for v in g.force) if g.kind == "force" else (0.0, 0.0)
        out.append(GroupInfo(g.name, g.kind, int(count), float(mass), velocity, force))
    return tuple(out)


def _cmod_gauge(job, attrs: dict, path: str):
    """The CMOD gauge the checkpoint's run measured with (`gauges.CmodGauge`), when the job has
    one: the gauge is the specimen's (chosen from the assembly), so the job's points must be
    those it was set up with."""
    if not job.output.cmod_points:
        return None
    saved = json.loads(attrs["cmod_gauge"]) if attrs.get("cmod_gauge") else None
    points = np.array(job.output.cmod_points, dtype=float)
    if saved is None or points.tolist() != saved["points"]:
        raise InputError(f"{path}: the job's [output] cmod_points = {points.tolist()} differ from the checkpoint's "
                         f"gauge ({saved['points'] if saved else 'none'}); a restart keeps the gauge it was run with")
    return CmodGauge(tuple(int(g) for g in saved["block_id"]), np.array(saved["points"], dtype=float),
                     np.array(saved["offset"], dtype=float))


def _ghost_targets(strips: Strips, coord: np.ndarray, owner: np.ndarray):
    """(block index, rank) pairs: the neighbours whose strip lies within the halo of each
    centroid (`Strips.ghost_targets`, for many blocks)."""
    idx, dest = [], []
    edges = np.concatenate([[-np.inf], strips.cuts, [np.inf]])  # strip q is [edges[q], edges[q + 1])
    for side in (-1, 1):
        q = owner + side
        qc = np.clip(q, 0, strips.size - 1)
        ok = (q >= 0) & (q < strips.size) & (edges[qc] - strips.halo <= coord) & (coord < edges[qc + 1] + strips.halo)
        idx.append(np.nonzero(ok)[0])
        dest.append(q[ok])
    return np.concatenate(idx), np.concatenate(dest)


class _Rows:
    """Rows ``idx`` of an array, taken only when they are sent (`rows.route_each` indexes
    what it is given by the order of the destinations): one copy, in that order."""

    def __init__(self, a: np.ndarray, idx: np.ndarray):
        self.a, self.idx = a, idx
        self.dtype, self.shape = a.dtype, (len(idx),) + a.shape[1:]

    def __len__(self):
        return len(self.idx)

    def __getitem__(self, order):
        return self.a[self.idx[order]]

    def __array__(self, dtype=None, copy=None):
        out = self.a[self.idx]
        return out if dtype is None else out.astype(dtype, copy=False)


def _segments(ptr: np.ndarray, sel: np.ndarray) -> np.ndarray:
    """The indices ptr[i] .. ptr[i + 1] - 1 of every i of ``sel``, in that order."""
    counts = (ptr[1:] - ptr[:-1])[sel]
    first = np.repeat(ptr[:-1][sel], counts)
    within = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
    return (first + within).astype(np.int64)


def _blocks(rows: dict, xy: dict) -> Blocks:
    """Blocks from routed rows (columns; ``ghost``: 0 owned, 1 ghost) and their vertex rows
    (``gid``, ``ghost``, ``xy``, in the order of each block's vertices): owned first, then
    ghosts, each sorted by gid."""
    order = np.lexsort((rows["block_id"], rows["ghost"]))
    arrs = {k: np.ascontiguousarray(rows[k][order], dtype=BLOCK_DTYPES[k]) for k in BLOCK_ARRAYS}
    counts = rows["shape_count"][order]
    ptr = np.zeros(len(order) + 1, dtype=np.int64)
    np.cumsum(counts, out=ptr[1:])
    n_owned = int(np.count_nonzero(rows["ghost"] == 0))
    vorder = np.lexsort((xy["gid"], xy["ghost"]))  # stable: a block's vertices keep their order
    return Blocks(**arrs, shape_ptr=ptr, shape_xy=np.ascontiguousarray(xy["xy"][vorder]), n_owned=n_owned,
                  n_ghost=len(order) - n_owned)


def load_checkpoint(path: str, comm, job) -> Restored:
    """This rank's part of the checkpoint ``path`` for a run of ``job`` on ``comm``
    (collective; see the module's docstring)."""
    import h5py
    comm = mpi.normalise(comm)
    rank, size = mpi.rank(comm), mpi.size(comm)
    head = _agreed(comm, lambda: read_header(path))
    check_compatible(head, job, path)
    a = head["attrs"]
    missing = [key for key in ("step_count", "time", "peak_stress", "strain_at_peak", "step_at_peak", "e0",
                               "e0_set", "next_frame_strain", "framed_first_crack", "framed_peak_step",
                               "control_speed") if key not in a]
    if missing:
        raise InputError(f"checkpoint: no {', '.join(missing)} (not a checkpoint of this pdem)")
    groups = _groups(job, a, path)
    n, k, chunk = int(a["n_blocks"]), int(a["n_interfaces"]), int(a["chunk_rows"])
    bb, fb = chunk_bounds(n, chunk, size), chunk_bounds(k, chunk, size)
    lo, hi = int(bb[rank]), int(bb[rank + 1])

    def read():
        with h5py.File(path, "r") as h5:
            return read_slab(h5, head, lo, hi, int(fb[rank]), int(fb[rank + 1]), path)
    blocks, xy, ifaces, contacts = _agreed(comm, read)

    # the strips of this rank count, from the slabs
    x0, y0, x1, y1 = (float(v) for v in a["bounds"])
    axis = choose_axis(x1 - x0, y1 - y0, job.parallel.axis)
    coord = blocks["position"][:, axis]
    ends = np.concatenate([ifaces["block_a"], ifaces["block_b"][ifaces["block_b"] >= 0]])
    degree = count_ids(comm, bb, ends)
    cuts = distributed_cuts(comm, coord, blocks["block_id"], 2 + degree, size)
    ext = mpi.allreduce_max(comm, np.array([-coord.min() if len(coord) else -np.inf,
                                            coord.max() if len(coord) else -np.inf,
                                            blocks["radius"].max() if len(coord) else 0.0]))
    halo = 2.0 * float(ext[2]) + job.contact.skin * float(a["mean_size"])
    strips = Strips(comm, axis, cuts, halo)
    strips.check_widths(job.source, float(-ext[0]), float(ext[1]))

    if size == 1:  # every row is this rank's, in id order already
        vptr = np.concatenate([[0], np.cumsum(blocks["shape_count"])]).astype(np.int64)
        b = Blocks(**{key: np.ascontiguousarray(blocks[key], dtype=BLOCK_DTYPES[key]) for key in BLOCK_ARRAYS},
                   shape_ptr=vptr, shape_xy=np.ascontiguousarray(xy, dtype=np.float64), n_owned=n)
        f = ifaces_from_records([ifaces], b.block_id)
        order = np.argsort(contacts["key"], kind="stable")
        history = tuple(np.ascontiguousarray(contacts[key][order]) for key in ("key", "amax", "fnmax", "ut"))
        return _finish(path, job, comm, head, b, f, history, groups, axis, cuts, halo)

    # blocks to their owners (and as ghosts to the neighbours), interfaces and contacts to
    # the owners of both their blocks
    owner = strips.owner_of(coord)
    gi, gq = _ghost_targets(strips, coord, owner)
    sel = np.concatenate([np.arange(hi - lo), gi])
    dest = np.concatenate([owner, gq])
    ghost = np.concatenate([np.zeros(hi - lo, np.int8), np.ones(len(gi), np.int8)])
    got = route_each(comm, dest, {"ghost": ghost, **{key: _Rows(val, sel) for key, val in blocks.items()}})
    vptr = np.concatenate([[0], np.cumsum(blocks["shape_count"])]).astype(np.int64)
    vsel = _segments(vptr, sel)
    vrep = np.repeat(np.arange(len(sel)), blocks["shape_count"][sel])
    vgot = route_each(comm, dest[vrep], {"gid": blocks["block_id"][sel][vrep], "ghost": ghost[vrep],
                                         "xy": _Rows(xy, vsel)})
    del blocks, xy
    b = _blocks(got, vgot)
    del got, vgot

    def to_owners(columns, ga, gb):
        """Each row to the owners of blocks ga and gb (gb < 0: none)."""
        oa = owners_of(comm, bb, ga, owner)
        ob = np.full(len(gb), -1, dtype=np.int64)
        has = gb >= 0
        ob[has] = owners_of(comm, bb, gb[has], owner)
        twice = np.nonzero((ob >= 0) & (ob != oa))[0]
        rows = np.concatenate([np.arange(len(ga)), twice])
        return route_each(comm, np.concatenate([oa, ob[twice]]), {key: _Rows(val, rows) for key, val in columns.items()})

    frows = to_owners(ifaces, ifaces["block_a"], ifaces["block_b"])
    del ifaces
    f = ifaces_from_records([frows], b.block_id)
    del frows
    crows = to_owners(contacts, contacts["key"] // n, contacts["key"] % n)
    order = np.argsort(crows["key"], kind="stable")
    history = tuple(np.ascontiguousarray(crows[key][order]) for key in ("key", "amax", "fnmax", "ut"))
    return _finish(path, job, comm, head, b, f, history, groups, axis, cuts, halo)


def _finish(path, job, comm, head, b, f, history, groups, axis, cuts, halo) -> Restored:
    """The model of this rank's rows, and (rank 0) the crack events up to the checkpoint."""
    a = head["attrs"]
    rank = mpi.rank(comm)
    model = restored_model(job, b, f, a["bounds"], float(a["mean_size"]), float(a["dt_critical"]), groups,
                           _cmod_gauge(job, a, path))
    model.platens.level[:] = head["platens"]["level"]
    model.platens.velocity[:] = head["platens"]["velocity"]

    # the crack events up to the checkpoint (rank 0 holds the run's restored events)
    ev = head["events"]
    count = int(a["events_count"])
    source = event_log.log_path(path)
    events = _agreed(comm, lambda: event_log.read(source, count, ev["batch_end"], ev["batch_sha256"], path)
                     if rank == 0 else None)
    log = event_log.EventLog(path=source, rows=count, batch_end=[int(e) for e in ev["batch_end"]],
                             batch_sha256=[bytes(d) for d in ev["batch_sha256"]], logged=count if rank == 0 else 0)
    return Restored(path, a, head["history"], model, history, int(a["n_blocks"]), axis, cuts, halo, events, log)
