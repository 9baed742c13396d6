"""The strip decomposition as the driver runs it: the first cut, each rank's local blocks
(owned, then ghosts) and interfaces, their derived and scratch arrays (localisation), the
migration of blocks to their owners at a Verlet rebuild, the re-cutting of the strips for
load balance, and the check that every block is still inside the domain.

Each function returns what it makes (the local blocks and interfaces, the `Strips`, the `Local`
arrays, new cuts); the `Simulation` keeps them. The strips' protocol itself (ownership,
ghosts, exchange, redistribution) is pdem/parallel/strips.py.
"""

from __future__ import annotations

import mmap
from dataclasses import dataclass

import numpy as np

from ..errors import InputError, SimulationError
from ..state.model import interface_adjacency
from ..parallel import comm as mpi
from ..parallel.cuts import distributed_cuts
from ..parallel.strips import Strips, plan_strips
from ..fields import CRACKED
from ..state.arrays import BOTTOM, IFACE_ARRAYS, TOP, blocks_from_records, ifaces_from_records, take_blocks, take_ifaces


@dataclass
class Local:
    """This rank's derived and scratch arrays of its local blocks (n: owned, then ghosts) and
    interfaces (k), made by `localize` at the decomposition and after each migration.

    n_if_inner : the interfaces 0 .. n_if_inner - 1 have both blocks owned (or a platen), the
        rest a ghost: the interior run is computed while the ghost exchange is in flight;
    pair_force (k, 2) [N], pair_ta, pair_tb (k,) [N m] : each interface's force on block A and
        its torques on A and B, the step's slots the integrator gathers in canonical order;
    new_failed, new_shear (k,) uint16 : bit masks of the springs that failed in this step (N <= 16);
    crack_hint (k,) int8 : the separating edges of the crack contacts (speed only);
    moved (n,) [m] : each block's displacement since the last Verlet rebuild;
    cracked (c,) int64 : the cracked interfaces (their crack contacts), grown as cracks form;
    bonded (n,) int8 : 1 for a block bonded to a platen;
    adj : each owned block's interfaces in canonical order (`state.model.interface_adjacency`);
    platen_iface : the canonical platen bonds of the bottom and of the top platen."""

    n_if_inner: int
    pair_force: np.ndarray
    pair_ta: np.ndarray
    pair_tb: np.ndarray
    new_failed: np.ndarray
    new_shear: np.ndarray
    crack_hint: np.ndarray
    moved: np.ndarray
    cracked: np.ndarray
    bonded: np.ndarray
    adj: tuple
    platen_iface: list


def decompose(comm, model, job, plan=None) -> tuple:
    """Cut the strips and keep this rank's blocks (owned, then ghosts) and interfaces.
    Returns (blocks, interfaces, `Strips`); ``plan``: (axis, cuts, halo) of a restart or a
    distributed set-up, whose model holds this rank's blocks already."""
    b, f = model.blocks, model.ifaces
    size, rank = mpi.size(comm), mpi.rank(comm)
    if plan is not None:
        strips = Strips(comm, *plan)
        if size > 1:
            strips.plan_exchange(b)
        return b, f, strips
    plan = plan_strips(model, job, size)
    axis = plan.axis
    strips = Strips(comm, axis, plan.cuts, plan.halo)
    strips.check_widths(job.source, float(plan.coord.min()), float(plan.coord.max()))
    if size > 1:
        owner = strips.owner_of(b.position[:, axis])
        mine = np.nonzero(owner == rank)[0]
        ghost = [i for i in range(b.n) if owner[i] != rank
                 and rank in strips.ghost_targets(b.position[i, axis], int(owner[i]))]
        nb = blocks_from_records([take_blocks(b, mine)], [take_blocks(b, ghost)])
        is_owned = np.zeros(b.n, bool)
        is_owned[mine] = True
        keep = is_owned[f.ia] | ((f.ib >= 0) & is_owned[np.maximum(f.ib, 0)])
        nf = ifaces_from_records([take_ifaces(f, np.nonzero(keep)[0])], nb.block_id)
        strips.plan_exchange(nb)
        return nb, nf, strips
    return b, f, strips


def localize(blocks, ifaces, n_global: int) -> Local:
    """The `Local` arrays of this rank's blocks and interfaces.

    The interfaces are put in two runs, in place: interior ones (both blocks owned, or a
    platen bond) first, those with a ghost after. A new candidate list must follow
    (`Simulation.rebuild_candidates`), which also binds the kernels' arguments."""
    b, f = blocks, ifaces
    no = b.n_owned
    inner = (f.ia < no) & (f.ib < no)
    if not np.all(inner[:np.count_nonzero(inner)]):
        permute_rows(f, IFACE_ARRAYS + ("ia", "ib"), np.concatenate([np.nonzero(inner)[0], np.nonzero(~inner)[0]]))
    n, k = b.n, f.n
    bonded = np.zeros(n, dtype=np.int8)
    bonded[f.ia[f.ib < 0]] = 1
    canon = f.ia < b.n_owned
    return Local(
        n_if_inner=int(np.count_nonzero(inner)),
        pair_force=np.zeros((k, 2)), pair_ta=np.zeros(k), pair_tb=np.zeros(k),
        new_failed=np.zeros(k, dtype=np.uint16), new_shear=np.zeros(k, dtype=np.uint16),
        crack_hint=np.zeros(k, dtype=np.int8), moved=np.zeros(n),
        cracked=np.nonzero(f.interface_mode >= CRACKED)[0].astype(np.int64), bonded=bonded,
        adj=interface_adjacency(f.ia, f.ib, f.block_a, f.block_b, b.n_owned, n_global),
        platen_iface=[np.nonzero((f.ib == -1 - p) & canon)[0] for p in (BOTTOM, TOP)])


def permute_rows(obj, names, perm: np.ndarray) -> None:
    """Put the rows of the columns ``names`` of ``obj`` in the order ``perm``, in place, a
    column at a time through one scratch buffer (the largest column's size): no new arrays,
    so the heap does not grow by a copy of each. A column of zeros is left as it is (in any
    order the same; a fresh specimen's state, whose untouched pages stay untouched,
    `memory.zeros`). A column that is a view, read-only or not contiguous is replaced by a
    copy instead."""
    cols = [getattr(obj, name) for name in names]
    row = max((a.nbytes // max(len(a), 1) for a in cols), default=0)
    scratch = np.empty((len(perm), row), dtype=np.uint8)  # a row per row of the columns
    for name, a in zip(names, cols):
        if a.flags.c_contiguous and not a.reshape(-1).view(np.uint8).any():  # (every bit zero: -0.0 is not)
            continue
        owns = a.base is None or isinstance(a.base, mmap.mmap)  # (`memory.zeros` is an array on its own mapping)
        if owns and a.flags.c_contiguous and a.flags.writeable and a.nbytes and len(a) == len(perm):
            tmp = scratch.reshape(-1)[:a.nbytes].view(a.dtype).reshape(a.shape)
            np.take(a, perm, axis=0, out=tmp, mode="clip")  # (mode "raise" would copy through a buffer)
            a[...] = tmp
        else:
            setattr(obj, name, np.ascontiguousarray(a[perm]))


def migrate(strips, blocks, ifaces, contacts) -> tuple:
    """Move blocks to their owners (several ranks; collective). Returns the new (blocks,
    interfaces) and the history (key, amax, fnmax, ut) of the touching contacts now on this
    rank, for the new candidate list; `localize` must follow."""
    b, f, c = blocks, ifaces, contacts
    touch = c.amax > 0
    own = touch & (c.ia < b.n_owned)
    ga, gb = b.block_id[c.ia[own]], b.block_id[c.ib[own]]
    recs = (c.key[own], c.amax[own], c.fnmax[own], c.ut[own], ga, gb)
    nb, nf, hist = strips.redistribute(b, f, recs)
    return nb, nf, hist[:4]


@dataclass(frozen=True)
class Balance:
    """What `rebalance` found: the ranks' compute-time imbalance (max / mean) since the last
    check, the compute time [s] counted up to now, and the new strip cuts [m] (None: kept)."""

    imbalance: float
    busy: float
    cuts: np.ndarray | None


def rebalance(comm, strips, blocks, busy: float, busy_before: float, threshold: float, source: str) -> Balance:
    """New strip cuts (the blocks move at the next rebuild) when the ranks' compute time since
    the last check (``busy`` - ``busy_before`` [s]) is imbalanced beyond ``threshold``
    (collective); ``source``: the job file, for the strip-width message."""
    spent = busy - busy_before
    b = blocks
    no = b.n_owned
    allt = mpi.allgather(comm, (spent, no))
    times = np.array([t for t, _ in allt])
    imbalance = float(times.max() / max(times.mean(), 1e-300))
    if imbalance <= threshold:
        return Balance(imbalance, busy, None)
    ax = strips.axis
    # each block weighs its rank's cost per block, in integer units (2^20 for the costliest
    # rank) so that the cuts come from the distributed bisection (`parallel.cuts`), with
    # no gather of the coordinates
    per_block = np.array([t / max(n, 1) for t, n in allt])
    unit = float(per_block.max())
    w2 = max(1, int(round(per_block[mpi.rank(comm)] / unit * (1 << 20)))) if unit > 0 else 1
    coord = b.position[:no, ax]
    cuts = distributed_cuts(comm, coord, b.block_id[:no], np.full(no, w2, dtype=np.int64), mpi.size(comm))
    ext = mpi.allreduce_max(comm, np.array([-coord.min() if no else -np.inf, coord.max() if no else -np.inf]))
    old = strips.cuts
    strips.cuts = cuts
    try:
        strips.check_widths(source, float(-ext[0]), float(ext[1]))
    except InputError:
        return Balance(imbalance, busy, None)
    finally:
        strips.cuts = old
    return Balance(imbalance, busy, cuts)


def check_domain(comm, blocks, domain: np.ndarray, step: int, margin: float):
    """Stop (on every rank) when an owned block has left ``domain`` (x0, y0, x1, y1) (collective);
    ``margin`` is [solver] domain_margin, for the message."""
    b = blocks
    p = b.position[:b.n_owned]
    lo, hi = domain[:2], domain[2:]
    out = np.nonzero(~((p >= lo) & (p <= hi)).all(axis=1))[0]
    if mpi.allreduce_max(comm, np.array([float(len(out))]))[0] == 0:
        return
    msg = ", ".join(f"{int(b.block_id[i])} at ({p[i, 0]:.3g}, {p[i, 1]:.3g}) m" for i in out[:5])
    msgs = mpi.allgather(comm, msg)
    raise SimulationError(
        f"step {step}: block(s) {'; '.join(x for x in msgs if x)} left the domain "
        f"[{lo[0]:.3g}, {hi[0]:.3g}] x [{lo[1]:.3g}, {hi[1]:.3g}] m ([solver] domain_margin = "
        f"{margin}): the run is blowing up or a fragment was thrown off")
