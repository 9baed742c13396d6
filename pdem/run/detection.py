"""Level 1 of contact detection: the candidate pairs (Verlet list) of blocks without an
interface, rebuilt from a cell grid with a skin, their contact history carried over by key.

The kernels (pdem/kernels/contacts.py) find the pairs and their gaps, leaving out pairs of
two ghosts (other ranks own them) and pairs joined by an interface (handled through it; a
binary search of the sorted interface keys, so no array of every neighbour pair is made);
this module turns them into a `Contacts` struct-of-arrays: in key order, interior pairs
first, and the contact adjacency of the owned blocks sorted by partner gid (the canonical
force order).
"""

from __future__ import annotations

import numpy as np

from ..kernels.contacts import build_candidates, candidate_gaps
from ..state.arrays import Contacts


def empty_history(stick: bool) -> tuple:
    """(key, amax, fnmax, ut) of no contact; ``stick``: friction_model = 'spring' (ut (0, 1), else (0, 0))."""
    return np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0), np.zeros((0, int(stick)))


def rebuild_contacts(blocks, ifaces, history: tuple, skin: float, n_global: int, work: np.ndarray,
                     stick: bool) -> Contacts:
    """The candidate pairs of the local ``blocks`` within ``skin`` [m] of each other.

    ``history`` is (key, amax, fnmax, ut) of the pairs known so far (any order); a pair found
    again keeps its A_max, Fn_max and tangential spring displacement. ``work`` is the kernels'
    scratch (4, MAXV, 2); ``stick``: friction_model = 'spring', whose pairs keep a tangential
    displacement ut (m, 1) (without it ut is (m, 0))."""
    b, f = blocks, ifaces
    # pairs joined by an interface are handled through it (springs, then its crack contact),
    # and pairs of two ghosts belong to other ranks: the kernel leaves both out
    bonded_pair = f.block_b >= 0
    bonded = np.sort(f.block_a[bonded_pair].astype(np.int64) * n_global + f.block_b[bonded_pair])
    del bonded_pair
    cap = max(64, 2 * b.n)
    while True:
        out_a = np.empty(cap, dtype=np.int32)
        out_b = np.empty(cap, dtype=np.int32)
        m = build_candidates(b.n, b.n_owned, b.position, b.radius, b.block_id, skin, n_global, bonded, out_a, out_b)
        if m >= 0:
            break
        cap = -m
    del bonded
    key = b.block_id[out_a[:m]] * n_global + b.block_id[out_b[:m]]
    order = np.argsort(key, kind="stable")
    ca, cb, key = out_a[order], out_b[order], key[order]
    del out_a, out_b, order
    # carry contact history over from the previous list
    old_key, old_amax, old_fnmax, old_ut = history
    amax = np.zeros(m)
    fnmax = np.zeros(m)
    ut = np.zeros((m, int(stick)))
    if len(old_key):
        okeys = np.argsort(old_key, kind="stable")
        sorted_old = old_key[okeys]
        p = np.minimum(np.searchsorted(sorted_old, key), len(sorted_old) - 1)
        same = sorted_old[p] == key
        amax[same] = old_amax[okeys[p[same]]]
        fnmax[same] = old_fnmax[okeys[p[same]]]
        if stick:
            ut[same] = old_ut[okeys[p[same]]]
    # interior pairs (both blocks owned) first, as for the interfaces
    inner = (ca < b.n_owned) & (cb < b.n_owned)
    perm = np.concatenate([np.nonzero(inner)[0], np.nonzero(~inner)[0]])
    ca, cb, key, amax, fnmax, ut = ca[perm], cb[perm], key[perm], amax[perm], fnmax[perm], ut[perm]
    gap = np.empty(m)
    candidate_gaps(ca, cb, b.position, b.rot, b.shape_ptr, b.shape_xy, gap, work)
    adj_ptr, adj_code = contact_adjacency(b, ca, cb)
    return Contacts(ia=ca, ib=cb, key=key, amax=amax, fnmax=fnmax, ut=ut, gap=gap, force=np.zeros((m, 2)),
                    ta=np.zeros(m), tb=np.zeros(m), hint=np.zeros(m, dtype=np.int8), adj_ptr=adj_ptr, adj_code=adj_code,
                    n_inner=int(np.count_nonzero((ca < b.n_owned) & (cb < b.n_owned))))


def contact_adjacency(b, ca, cb) -> tuple:
    """(ptr, code) of the owned blocks' contacts, sorted by partner gid; code = 2 pair + side."""
    m = len(ca)
    blocks = np.concatenate([ca, cb])
    pairs = np.concatenate([np.arange(m, dtype=np.int32), np.arange(m, dtype=np.int32)])
    sides = np.concatenate([np.zeros(m, np.int8), np.ones(m, np.int8)])
    partner = np.concatenate([b.block_id[cb], b.block_id[ca]])
    keep = blocks < b.n_owned
    blocks, pairs, sides, partner = blocks[keep], pairs[keep], sides[keep], partner[keep]
    order = np.lexsort((partner, blocks))
    ptr = np.zeros(b.n_owned + 1, dtype=np.int64)
    np.add.at(ptr, blocks + 1, 1)
    np.cumsum(ptr, out=ptr)
    return ptr.astype(np.int32), (2 * pairs[order] + sides[order]).astype(np.int32)
