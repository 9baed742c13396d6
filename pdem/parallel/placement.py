"""Rows held by global-id ranges, placed on the ranks that own them now: the last step of a
restart (`pdem.io.restart`) and of the tiled set-up (`pdem.run.setup`).

Every rank holds the rows of a contiguous range of block ids (what it read of a checkpoint,
or the blocks of the tiles it generated) and some interface and contact rows. `place_rows`
cuts the strips of this rank count and moves every row to its owner, with no O(N) message:

1. the weight of a block (1 + 0.5 per interface) is counted from the interface rows
   (`rows.count_ids`), and `cuts.distributed_cuts` places the cuts the one-rank planner
   (`strips.plan_strips`) would place on the whole assembly;
2. each block row goes to its owner, and as a ghost to the neighbours within the halo;
3. each interface and contact row goes to the owners of its two blocks, whom the rank that
   holds the block's row names (`rows.owners_of`); all of it as NumPy ``Alltoallv``.
"""

from __future__ import annotations

import numpy as np

from .. import memory
from ..fields import BLOCK_ARRAYS, BLOCK_DTYPES
from ..state.arrays import Blocks, ifaces_from_records
from . import comm as mpi
from .cuts import distributed_cuts
from .moves import RowsView, ghost_targets, route_blocks
from .rows import count_ids, owners_of, route_each
from .strips import Strips, choose_axis


def place_rows(comm, job, bb: np.ndarray, rows: dict, bounds, mean_size: float) -> tuple:
    """This rank's blocks (owned, then ghosts), interfaces and contact history, from rows
    spread over the ranks by global id (collective; see the module's docstring).

    ``bb``: (size + 1,) the block-id ranges of the ranks' rows. ``rows``, emptied here (so
    that the rows are freed as they are sent): "blocks", the columns of this rank's range
    (`fields.BLOCK_ARRAYS` and ``shape_count``); "xy", their contact-shape vertices in
    order; "ifaces", interface rows (`fields.IFACE_ARRAYS`), any of them on any rank;
    "contacts", the touching pairs' history rows (key, amax, fnmax, ut); "zero" (a set-up's
    rows; a restart's have none), {"blocks": {name: trailing shape}, "ifaces": ...} of the
    columns left out because they start at zero (`fields.STARTS_ZERO`): they are made here as
    `memory.zeros`, not sent. ``bounds``:
    (x0, y0, x1, y1) of the specimen [m]; ``mean_size`` [m]. Returns (blocks, interfaces,
    history, axis, cuts, halo) of this rank."""
    rank, size = mpi.rank(comm), mpi.size(comm)
    lo, hi = int(bb[rank]), int(bb[rank + 1])
    n = int(bb[-1])
    blocks, xy, ifaces, contacts = (rows.pop(key) for key in ("blocks", "xy", "ifaces", "contacts"))
    zero = rows.pop("zero", {})
    zb, zf = zero.get("blocks", {}), zero.get("ifaces", {})
    # the strips of this rank count, from the slabs
    x0, y0, x1, y1 = (float(v) for v in bounds)
    axis = choose_axis(x1 - x0, y1 - y0, job.parallel.axis)
    coord = blocks["position"][:, axis]
    ends = np.concatenate([ifaces["block_a"], ifaces["block_b"][ifaces["block_b"] >= 0]])
    degree = count_ids(comm, bb, ends)
    cuts = distributed_cuts(comm, coord, blocks["block_id"], 2 + degree, size)
    ext = mpi.allreduce_max(comm, np.array([-coord.min() if len(coord) else -np.inf,
                                            coord.max() if len(coord) else -np.inf,
                                            blocks["radius"].max() if len(coord) else 0.0]))
    halo = 2.0 * float(ext[2]) + job.contact.skin * mean_size
    strips = Strips(comm, axis, cuts, halo)
    strips.check_widths(job.source, float(-ext[0]), float(ext[1]))

    if size == 1:  # every row is this rank's, in id order already
        vptr = np.concatenate([[0], np.cumsum(blocks["shape_count"])]).astype(np.int64)
        b = Blocks(**{key: memory.zeros((n,) + zb[key], BLOCK_DTYPES[key]) if key in zb
                      else np.ascontiguousarray(blocks[key], dtype=BLOCK_DTYPES[key]) for key in BLOCK_ARRAYS},
                   shape_ptr=vptr, shape_xy=np.ascontiguousarray(xy, dtype=np.float64), n_owned=n)
        f = ifaces_from_records([ifaces], b.block_id, consume=True, zero=zf)
        order = np.argsort(contacts["key"], kind="stable")
        history = tuple(np.ascontiguousarray(contacts[key][order]) for key in ("key", "amax", "fnmax", "ut"))
        return b, f, history, axis, cuts, halo

    # blocks to their owners (and as ghosts to the neighbours), interfaces and contacts to
    # the owners of both their blocks
    owner = strips.owner_of(coord)
    gi, gq = ghost_targets(strips, coord, owner)
    sel = np.concatenate([np.arange(hi - lo), gi])
    dest = np.concatenate([owner, gq])
    ghost = np.concatenate([np.zeros(hi - lo, np.int8), np.ones(len(gi), np.int8)])
    b = route_blocks(comm, dest, sel, ghost, blocks, xy, consume=True, zero=zb)  # each column freed once sent
    del blocks, xy

    def to_owners(columns, ga, gb):
        """Each row to the owners of blocks ga and gb (gb < 0: none)."""
        oa = owners_of(comm, bb, ga, owner)
        ob = np.full(len(gb), -1, dtype=np.int64)
        has = gb >= 0
        ob[has] = owners_of(comm, bb, gb[has], owner)
        twice = np.nonzero((ob >= 0) & (ob != oa))[0]
        rows = np.concatenate([np.arange(len(ga)), twice])
        return route_each(comm, np.concatenate([oa, ob[twice]]),
                          {key: RowsView(columns.pop(key), rows) for key in list(columns)}, consume=True)

    frows = to_owners(ifaces, ifaces["block_a"], ifaces["block_b"])
    del ifaces
    f = ifaces_from_records([frows], b.block_id, consume=True, zero=zf)
    del frows
    crows = to_owners(contacts, contacts["key"] // n, contacts["key"] % n)  # (the keys are copies)
    order = np.argsort(crows["key"], kind="stable")
    history = tuple(np.ascontiguousarray(crows[key][order]) for key in ("key", "amax", "fnmax", "ut"))
    return b, f, history, axis, cuts, halo
