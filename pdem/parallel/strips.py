"""Strip decomposition: ownership, redistribution at rebuilds, and the per-step halo exchange.

The specimen is cut into P strips along one axis (default: its longest dimension). At a
rebuild (the same step on every rank: the driver, `pdem.run.simulation`, asks for one when
some block has moved more than 0.4 skin since the last, and makes it at the start of the
next step), the owner of every block is the strip that holds its centroid, and
`redistribute` moves each block, with its accumulators, to its owner; it also sends a
copy to every rank whose strip lies within the halo width H = 2 r_max + skin of the
centroid (a ghost there). An interface travels with the blocks it joins: its canonical
copy (on the owner of its lower-gid block A) goes to the owners of A and B; the same for
the history of touching contacts. Between rebuilds a block moves 0.4 skin plus at most
one step's motion, less than skin / 2 (the remaining 0.1 skin is the margin for that
step), so every pair that can interact has both blocks on each rank that owns one of
them.

Pairs that cross a strip boundary are computed on both ranks from bitwise-identical
copies (each rank applies only the force on its own block): no reverse message, and a
spring that fails on one rank fails on the other at the same step.

Every step, `start_exchange` / `finish_exchange` send each neighbour the current state of the blocks that
are ghosts there, in one packed buffer (x, y, angle, cos, sin, vx, vy, angular_velocity, moved),
ordered by gid on both sides.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..kernels.halo import pack_ghosts, unpack_ghosts
from ..fields import BLOCK_ARRAYS, IFACE_ARRAYS
from ..state.arrays import ifaces_from_records
from .moves import send_blocks, send_to_owners
from ..state.arrays import local_index

TAG_GHOSTS = 11
GHOST_WIDTH = 9


def choose_axis(width: float, height: float, axis: str) -> int:
    if axis == "x":
        return 0
    if axis == "y":
        return 1
    return 0 if width >= height else 1


def balanced_cuts(coord: np.ndarray, weight: np.ndarray, n: int) -> np.ndarray:
    """n-1 cut positions that give each strip about the same total weight."""
    if n == 1 or len(coord) == 0:
        return np.zeros(0)
    order = np.argsort(coord, kind="stable")
    c = coord[order]
    w = np.cumsum(weight[order])
    targets = w[-1] * np.arange(1, n) / n
    idx = np.searchsorted(w, targets)
    idx = np.clip(idx, 0, len(c) - 2)
    return 0.5 * (c[idx] + c[idx + 1])


def narrowest_if_too_narrow(cuts: np.ndarray, halo: float, lo: float, hi: float) -> float | None:
    """None when every strip is at least ``halo`` wide, else the narrowest strip width [m].

    ``cuts``: the n-1 cut positions of n strips (none: one strip, always wide enough);
    ``lo``, ``hi``: the extent of the block centroids along the axis. Ghosts come from
    the two neighbouring strips only, so a strip narrower than the halo would miss some."""
    if len(cuts) == 0:
        return None
    widths = np.diff(np.concatenate([[lo], cuts, [hi]]))
    return float(widths.min()) if widths.min() < halo else None


@dataclass(frozen=True)
class StripPlan:
    """Where the strips of a model go on n ranks (before any block moves).

    ``axis``: 0 (x) or 1 (y); ``halo``: the ghost width 2 r_max + skin [m]; ``coord``:
    (n_blocks,) centroid coordinates along the axis [m]; ``weight``: (n_blocks,) the
    estimated cost of each block; ``cuts``: (n_ranks - 1,) cut positions [m]."""

    axis: int
    halo: float
    coord: np.ndarray
    weight: np.ndarray
    cuts: np.ndarray

    def narrowest_if_too_narrow(self) -> float | None:
        """None when the strips fit the halo, else the narrowest strip width [m]."""
        return narrowest_if_too_narrow(self.cuts, self.halo, float(self.coord.min()), float(self.coord.max()))


def block_weights(blocks, ifaces) -> np.ndarray:
    """The estimated cost of each block: 1 + 0.5 per interface it has (its degree)."""
    n = blocks.n
    deg = np.bincount(ifaces.ia, minlength=n) + np.bincount(ifaces.ib[ifaces.ib >= 0], minlength=n)
    return 1.0 + 0.5 * deg


def plan_strips(model, job, n_ranks: int) -> StripPlan:
    """The strips of ``model`` (all its blocks) on ``n_ranks`` ranks: the axis (the job's,
    or the longest dimension), the halo width and cuts balanced by `block_weights`."""
    b = model.blocks
    axis = choose_axis(model.width, model.height, job.parallel.axis)
    halo = 2.0 * float(b.radius.max()) + job.contact.skin * model.mean_size
    coord = b.position[:, axis]
    weight = block_weights(b, model.ifaces)
    return StripPlan(axis, halo, coord, weight, balanced_cuts(coord, weight, n_ranks))


class Strips:
    """Cut positions along one axis; strip r is [cuts[r-1], cuts[r]) (unbounded at the ends)."""

    def __init__(self, comm, axis: int, cuts: np.ndarray, halo: float):
        self.comm = comm
        self.size = 1 if comm is None else comm.size
        self.rank = 0 if comm is None else comm.rank
        self.axis = axis
        self.cuts = np.asarray(cuts, dtype=float)
        self.halo = halo
        self.send_idx = {}
        self.recv_slices = {}
        self.bytes_per_step = 0

    def owner_of(self, coord: np.ndarray) -> np.ndarray:
        return np.searchsorted(self.cuts, coord, side="right").astype(np.int64)

    def lo_hi(self, r: int):
        lo = -np.inf if r == 0 else self.cuts[r - 1]
        hi = np.inf if r == self.size - 1 else self.cuts[r]
        return lo, hi

    def check_widths(self, source: str, lo: float, hi: float):
        """Refuse strips narrower than the halo (ghosts come from the two neighbours only).

        ``lo``, ``hi``: the extent of the block centroids along the axis."""
        if self.size == 1:
            return
        narrowest = narrowest_if_too_narrow(self.cuts, self.halo, lo, hi)
        if narrowest is not None:
            usable = max(1, int((hi - lo) / self.halo))
            raise InputError(f"{source}: {self.size} strips are too narrow for the halo width {self.halo:.3g} m "
                             f"(narrowest strip {narrowest:.3g} m); use at most {usable} ranks for this specimen")

    def ghost_targets(self, coord: float, owner: int):
        """Ranks (other than the owner) whose strip lies within the halo of a centroid."""
        out = []
        for q in (owner - 1, owner + 1):
            if 0 <= q < self.size:
                lo, hi = self.lo_hi(q)
                if lo - self.halo <= coord < hi + self.halo:
                    out.append(q)
        return out

    # ------------------------------------------------------------------ rebuild
    def redistribute(self, blocks, ifaces, contact_records):
        """New (blocks, ifaces, contact history) after moving everything to its owner.

        ``contact_records`` = (keys, *history, gid_a, gid_b) of touching candidate pairs whose
        block A is owned here (history: amax, fnmax, ut); the history comes back in that
        layout. Collective: NumPy rows to the new owners (`pdem.parallel.moves`), no pickles.
        """
        b, f = blocks, ifaces
        no = b.n_owned
        owner = self.owner_of(b.position[:, self.axis])  # for owned and ghost blocks
        # 1. owned blocks -> owner (as owned) and neighbours within the halo (as ghosts)
        columns = {name: getattr(b, name)[:no] for name in BLOCK_ARRAYS}
        columns["shape_count"] = np.diff(b.shape_ptr)[:no]
        nb = send_blocks(self.comm, self, columns, b.shape_xy[:b.shape_ptr[no]], b.position[:no, self.axis],
                         owner[:no])
        # 2. canonical interfaces (A owned here) -> owners of A and B
        canon = np.nonzero(f.ia < no)[0]
        qa = owner[f.ia[canon]]
        ib = f.ib[canon]
        qb = np.where(ib >= 0, owner[np.maximum(ib, 0)], -1)
        frows = send_to_owners(self.comm, {name: getattr(f, name)[canon] for name in IFACE_ARRAYS}, qa, qb)
        nf = ifaces_from_records([frows], nb.block_id)
        # 3. contact history -> owners of A and B (keys encode gids; owners from local positions)
        keys, ga, gb = contact_records[0], contact_records[-2], contact_records[-1]
        if len(keys):
            ca, cb = owner[local_index(b.block_id, ga)], owner[local_index(b.block_id, gb)]
        else:
            ca = cb = np.zeros(0, dtype=np.int64)
        crows = send_to_owners(self.comm, {f"c{i}": r for i, r in enumerate(contact_records)}, ca, cb)
        hist = tuple(crows[f"c{i}"] for i in range(len(contact_records)))
        if len(hist[0]):
            _, first = np.unique(hist[0], return_index=True)
            hist = tuple(h[first] for h in hist)
        self.plan_exchange(nb)
        return nb, nf, hist

    def plan_exchange(self, b):
        """Who gets which of my owned blocks as ghosts, and where each neighbour's ghosts land."""
        ax = self.axis
        no = b.n_owned
        self.send_idx = {}
        for i in range(no):
            for g in self.ghost_targets(b.position[i, ax], self.rank):
                self.send_idx.setdefault(g, []).append(i)
        self.send_idx = {q: np.array(v, dtype=np.int64) for q, v in self.send_idx.items()}
        owner = self.owner_of(b.position[no:, ax])
        self.recv_slices = {}
        for q in np.unique(owner):
            idx = no + np.nonzero(owner == q)[0]
            self.recv_slices[int(q)] = idx  # ghosts are sorted by gid, as the sender's list
        peers = sorted(set(self.send_idx) | set(self.recv_slices))
        self.peers = peers
        self.send_buf = {q: np.empty((len(self.send_idx.get(q, [])), GHOST_WIDTH)) for q in peers}
        self.recv_buf = {q: np.empty((len(self.recv_slices.get(q, [])), GHOST_WIDTH)) for q in peers}
        self.bytes_per_step = sum(v.nbytes for v in self.send_buf.values())

    # ------------------------------------------------------------------ every step
    def start_exchange(self, b, rot, moved):
        """Post the receives and sends of this step's ghost update; returns the requests."""
        if self.size == 1 or not self.peers:
            return None
        from mpi4py import MPI
        reqs = []
        for q in self.peers:
            buf = self.recv_buf[q]
            reqs.append(self.comm.Irecv([buf, MPI.DOUBLE], source=q, tag=TAG_GHOSTS))
        for q in self.peers:
            idx = self.send_idx.get(q)
            buf = self.send_buf[q]
            if idx is not None and len(idx):
                pack_ghosts(buf, idx, b.position, b.angle, rot, b.velocity, b.angular_velocity, moved)
            reqs.append(self.comm.Isend([buf, MPI.DOUBLE], dest=q, tag=TAG_GHOSTS))
        return reqs

    def finish_exchange(self, reqs, b, rot, moved):
        """Wait for the ghost update and write it into the ghost slots."""
        if reqs is None:
            return
        from mpi4py import MPI
        MPI.Request.Waitall(reqs)
        for q in self.peers:
            idx = self.recv_slices.get(q)
            if idx is not None and len(idx):
                unpack_ghosts(self.recv_buf[q], idx, b.position, b.angle, rot, b.velocity, b.angular_velocity, moved)
