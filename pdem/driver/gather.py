"""Gathers of the owned blocks and of the events, in canonical (global-id) order, and the
state digest that compares runs on different rank counts (collective)."""

from __future__ import annotations

import hashlib

import numpy as np

from ..parallel import comm as mpi
from ..state import EVENT_KEYS, EVENT_TYPES


def gather_arrays(comm, parts: tuple, root_only: bool):
    """The arrays ``parts`` of every rank, concatenated in rank order (None off rank 0 with ``root_only``)."""
    if comm is None:
        return parts
    allp = mpi.gather(comm, parts) if root_only else mpi.allgather(comm, parts)
    if allp is None:
        return None
    return tuple(np.concatenate([p[i] for p in allp]) for i in range(len(parts)))


def gathered_state(comm, blocks, root_only=False):
    """(gid, position, angle, velocity, angular_velocity) of all blocks, sorted by gid.

    Collective; with ``root_only`` only rank 0 gets the arrays (others get None)."""
    b = blocks
    no = b.n_owned
    parts = gather_arrays(comm, (b.block_id[:no], b.position[:no], b.angle[:no], b.velocity[:no],
                                 b.angular_velocity[:no]), root_only)
    if parts is None:
        return None
    order = np.argsort(parts[0], kind="stable")
    return tuple(p[order] for p in parts)


def gathered_events(comm, events: dict, start: int, root_only=True):
    """Events recorded since index ``start`` of this rank's lists, from all ranks, in
    canonical order (step, interface, kind, spring). Returns (dict, new start)."""
    ev = events
    n = len(ev["step"])
    parts = tuple(np.asarray(ev[k][start:n], dtype=EVENT_TYPES[k]) for k in EVENT_KEYS)
    parts = gather_arrays(comm, parts, root_only)
    if parts is None:
        return None, n
    order = np.lexsort((parts[3], parts[7], parts[2], parts[0]))
    return {k: p[order] for k, p in zip(EVENT_KEYS, parts)}, n


def state_sha256(comm, blocks) -> str:
    """SHA-256 of every block's position, angle and velocities in gid order (collective)."""
    gid, pos, ang, vel, om = gathered_state(comm, blocks)
    rows = np.column_stack([pos[:, 0], pos[:, 1], ang, vel[:, 0], vel[:, 1], om]).astype("<f8")
    return hashlib.sha256(np.ascontiguousarray(rows).tobytes()).hexdigest()
