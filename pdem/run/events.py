"""Crack events: a step's spring failures turned into rows of the event table
(`fields.EVENT_RECORD`, held in the rank's `state.events.EventBuffer`), on the rank that owns
block A of the interface."""

from __future__ import annotations

import math

import numpy as np

from ..fields import CRACKED_SHEAR, EVENT_CRACK, EVENT_SHEAR, EVENT_SPRING, EVENT_TENSION
from ..kernels.springs import collect_failures


def record_failures(events, blocks, ifaces, new_failed, new_shear, nsp: int, n_new: int, step: int,
                    t: float) -> np.ndarray:
    """Add this step's ``n_new`` spring failures (bit masks ``new_failed``, ``new_shear``,
    cleared here) to ``events`` (a `state.events.EventBuffer`): a kind-0 row per spring and a
    kind-1 row per interface that has cracked through, for the interfaces whose block A
    this rank owns. Returns the local indices of the cracked interfaces (owned or not),
    sorted."""
    b, f = blocks, ifaces
    it = np.empty(n_new, dtype=np.int64)
    sp = np.empty(n_new, dtype=np.int64)
    sh = np.empty(n_new, dtype=np.int64)
    xy = np.empty((n_new, 2))
    cnt = collect_failures(new_failed, new_shear, f.ia, f.rho_a, f.tangent, f.width, nsp, b.position, b.angle,
                           it, sp, sh, xy)
    assert cnt == n_new
    cracked = np.unique(it[f.failed[it] == (1 << nsp) - 1])
    no = b.n_owned
    own = f.ia[it] < no
    rows = events.add(int(np.count_nonzero(own)))
    rows["step"] = step
    rows["time"] = t
    rows["interface"] = f.interface_id[it[own]]
    rows["spring"] = sp[own]
    rows["x"] = xy[own, 0]
    rows["y"] = xy[own, 1]
    rows["mode"] = np.where(sh[own] != 0, EVENT_SHEAR, EVENT_TENSION)
    rows["kind"] = EVENT_SPRING
    mine = cracked[f.ia[cracked] < no]
    if len(mine):
        a = f.ia[mine]
        # the centre of each cracked interface, one libm cos and sin per interface (an array
        # function could round differently with the array's length, so with the rank count)
        cs = np.array([(math.cos(v), math.sin(v)) for v in b.angle[a]])
        rho = f.rho_a[mine]
        rows = events.add(len(mine))
        rows["step"] = step
        rows["time"] = t
        rows["interface"] = f.interface_id[mine]
        rows["spring"] = -1
        rows["x"] = b.position[a, 0] + cs[:, 0] * rho[:, 0] - cs[:, 1] * rho[:, 1]
        rows["y"] = b.position[a, 1] + cs[:, 1] * rho[:, 0] + cs[:, 0] * rho[:, 1]
        rows["mode"] = np.where(f.interface_mode[mine] == CRACKED_SHEAR, EVENT_SHEAR, EVENT_TENSION)
        rows["kind"] = EVENT_CRACK
    return cracked
