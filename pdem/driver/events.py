"""Crack events: a step's spring failures turned into rows of the event table (schema
`state.EVENT_KEYS`), on the rank that owns block A of the interface."""

from __future__ import annotations

import math

import numpy as np

from ..fields import CRACKED_SHEAR, EVENT_CRACK, EVENT_SHEAR, EVENT_SPRING, EVENT_TENSION
from ..kernels.springs import collect_failures
from ..state import EVENT_KEYS


def record_failures(events: dict, blocks, ifaces, new_failed, new_shear, nsp: int, n_new: int, step: int,
                    t: float) -> list:
    """Append this step's ``n_new`` spring failures (bit masks ``new_failed``, ``new_shear``) to
    ``events`` (lists by key), and a kind-1 row per interface that has cracked through.
    Returns the local indices of those interfaces, sorted."""
    b, f = blocks, ifaces
    it = np.empty(n_new, dtype=np.int64)
    sp = np.empty(n_new, dtype=np.int64)
    sh = np.empty(n_new, dtype=np.int64)
    xy = np.empty((n_new, 2))
    cnt = collect_failures(new_failed, new_shear, f.ia, f.rho_a, f.tangent, f.width, nsp, b.position, b.angle,
                           it, sp, sh, xy)
    assert cnt == n_new
    ev = events
    all_mask = (1 << nsp) - 1
    cracked = sorted(set(int(k) for k in it if f.failed[k] == all_mask))
    no = b.n_owned
    for j in range(cnt):
        if f.ia[it[j]] >= no:
            continue
        mode = EVENT_SHEAR if sh[j] else EVENT_TENSION
        for key, val in zip(EVENT_KEYS, (step, t, int(f.interface_id[it[j]]), int(sp[j]), xy[j, 0], xy[j, 1],
                                         mode, EVENT_SPRING)):
            ev[key].append(val)
    for k in cracked:
        a = f.ia[k]
        if a >= no:
            continue
        c, s = math.cos(b.angle[a]), math.sin(b.angle[a])
        x = b.position[a, 0] + c * f.rho_a[k, 0] - s * f.rho_a[k, 1]
        y = b.position[a, 1] + s * f.rho_a[k, 0] + c * f.rho_a[k, 1]
        mode = EVENT_SHEAR if f.interface_mode[k] == CRACKED_SHEAR else EVENT_TENSION
        for key, val in zip(EVENT_KEYS, (step, t, int(f.interface_id[k]), -1, x, y, mode, EVENT_CRACK)):
            ev[key].append(val)
    return cracked
