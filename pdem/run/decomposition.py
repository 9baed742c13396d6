"""The strip decomposition as the driver runs it: the first cut, each rank's local blocks
(owned, then ghosts) and interfaces, their derived and scratch arrays (localisation), the
migration of blocks to their owners at a Verlet rebuild, the re-cutting of the strips for
load balance, and the check that every block is still inside the domain.

The functions take the `Simulation` whose model and strips they change; the strips'
protocol itself (ownership, ghosts, exchange, redistribution) is pdem/parallel/strips.py.
"""

from __future__ import annotations

import mmap

import numpy as np

from ..errors import InputError, SimulationError
from ..state.model import interface_adjacency
from ..parallel import comm as mpi
from ..parallel.cuts import distributed_cuts
from ..parallel.strips import Strips, plan_strips
from ..fields import CRACKED
from ..state.arrays import BOTTOM, IFACE_ARRAYS, TOP, blocks_from_records, ifaces_from_records, take_blocks, take_ifaces


def decompose(sim, plan=None):
    """Cut the strips and keep this rank's blocks (owned, then ghosts) and interfaces; then
    localise. Sets ``sim.strips``. ``plan``: (axis, cuts, halo) of a restart, whose model
    holds this rank's blocks already (`pdem.io.restart`)."""
    m, job = sim.model, sim.job
    b, f = m.blocks, m.ifaces
    if plan is not None:
        sim.strips = Strips(sim.comm, *plan)
        if sim.size > 1:
            sim.strips.plan_exchange(b)
        localize(sim)
        return
    plan = plan_strips(m, job, sim.size)
    axis = plan.axis
    sim.strips = Strips(sim.comm, axis, plan.cuts, plan.halo)
    sim.strips.check_widths(job.source, float(plan.coord.min()), float(plan.coord.max()))
    if sim.size > 1:
        owner = sim.strips.owner_of(b.position[:, axis])
        mine = np.nonzero(owner == sim.rank)[0]
        ghost = [i for i in range(b.n) if owner[i] != sim.rank
                 and sim.rank in sim.strips.ghost_targets(b.position[i, axis], int(owner[i]))]
        nb = blocks_from_records([take_blocks(b, mine)], [take_blocks(b, ghost)])
        is_owned = np.zeros(b.n, bool)
        is_owned[mine] = True
        keep = is_owned[f.ia] | ((f.ib >= 0) & is_owned[np.maximum(f.ib, 0)])
        nf = ifaces_from_records([take_ifaces(f, np.nonzero(keep)[0])], nb.block_id)
        m.blocks, m.ifaces = nb, nf
        sim.strips.plan_exchange(nb)
    localize(sim)


def localize(sim):
    """Derived and scratch arrays of the local blocks and interfaces (set on ``sim``).

    Interfaces are put in two runs: interior ones (both blocks owned, or a platen bond)
    first, those with a ghost after, so the interior run can be computed while the ghost
    update is in flight. A new candidate list must follow (`Simulation.rebuild_candidates`),
    which also binds the kernels' arguments."""
    b, f = sim.model.blocks, sim.model.ifaces
    no = b.n_owned
    inner = (f.ia < no) & (f.ib < no)
    if not np.all(inner[:np.count_nonzero(inner)]):
        permute_rows(f, IFACE_ARRAYS + ("ia", "ib"), np.concatenate([np.nonzero(inner)[0], np.nonzero(~inner)[0]]))
    sim.n_if_inner = int(np.count_nonzero(inner))
    n, k = b.n, f.n
    sim.pair_force = np.zeros((k, 2))
    sim.pair_ta = np.zeros(k)
    sim.pair_tb = np.zeros(k)
    sim.new_failed = np.zeros(k, dtype=np.uint16)  # bit masks of this step's failures (N <= 16)
    sim.new_shear = np.zeros(k, dtype=np.uint16)
    sim.crack_hint = np.zeros(k, dtype=np.int8)  # separating edges of the crack contacts (speed only)
    sim.moved = np.zeros(n)
    sim.cracked = np.nonzero(f.interface_mode >= CRACKED)[0].astype(np.int64)
    sim.bonded = np.zeros(n, dtype=np.int8)
    sim.bonded[f.ia[f.ib < 0]] = 1
    sim.adj = interface_adjacency(f.ia, f.ib, f.block_a, f.block_b, b.n_owned, sim.n_global)
    canon = f.ia < b.n_owned
    sim.platen_iface = [np.nonzero((f.ib == -1 - p) & canon)[0] for p in (BOTTOM, TOP)]
    sim.set_tallies(sim.step_count == 0, zero=True)  # before the first step no force acts yet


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


def migrate(sim) -> tuple:
    """Move blocks to their owners (several ranks; collective) and localise. Returns the
    history (key, amax, fnmax, ut) of the touching contacts now on this rank, for the new list."""
    b, f, c = sim.model.blocks, sim.model.ifaces, sim.contacts
    touch = c.amax > 0
    own = touch & (c.ia < b.n_owned)
    ga, gb = b.block_id[c.ia[own]], b.block_id[c.ib[own]]
    recs = (c.key[own], c.amax[own], c.fnmax[own], c.ut[own], ga, gb)
    nb, nf, hist = sim.strips.redistribute(b, f, recs)
    sim.model.blocks, sim.model.ifaces = nb, nf
    localize(sim)
    return hist[:4]


def maybe_rebalance(sim):
    """Re-cut the strips (the blocks move at the next rebuild) when the ranks' compute time since
    the last check is imbalanced beyond the threshold (collective). Sets ``sim.imbalance``."""
    par = sim.job.parallel
    busy = sum(sim.timers[p] for p in ("interfaces", "contacts", "integration"))
    spent = busy - sim.busy_at_balance
    sim.busy_at_balance = busy
    b = sim.model.blocks
    no = b.n_owned
    allt = mpi.allgather(sim.comm, (spent, no))
    times = np.array([t for t, _ in allt])
    sim.imbalance = float(times.max() / max(times.mean(), 1e-300))
    if sim.imbalance <= par.rebalance_threshold:
        return
    ax = sim.strips.axis
    # each block weighs its rank's cost per block, in integer units (2^20 for the costliest
    # rank) so that the cuts come from the distributed bisection (`parallel.cuts`), with
    # no gather of the coordinates
    per_block = np.array([t / max(n, 1) for t, n in allt])
    unit = float(per_block.max())
    w2 = max(1, int(round(per_block[sim.rank] / unit * (1 << 20)))) if unit > 0 else 1
    coord = b.position[:no, ax]
    cuts = distributed_cuts(sim.comm, coord, b.block_id[:no], np.full(no, w2, dtype=np.int64), sim.size)
    ext = mpi.allreduce_max(sim.comm, np.array([-coord.min() if no else -np.inf, coord.max() if no else -np.inf]))
    old = sim.strips.cuts
    sim.strips.cuts = cuts
    try:
        sim.strips.check_widths(sim.job.source, float(-ext[0]), float(ext[1]))
    except InputError:
        sim.strips.cuts = old
        return
    sim.rebalances += 1
    sim.rebuild_pending = True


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
