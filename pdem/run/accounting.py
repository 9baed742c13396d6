"""What a rank's arrays take, by part: the figure a run's summary reports as
``memory.array_bytes_per_block_by_part`` beside the peak RSS of each phase (`pdem.memory`).
"""

from __future__ import annotations

import numpy as np


def nbytes(v) -> int:
    """Bytes of the NumPy arrays in ``v`` (an array, or tuples, lists and dicts of them)."""
    if isinstance(v, np.ndarray):
        return v.nbytes
    if isinstance(v, (tuple, list)):
        return sum(nbytes(x) for x in v)
    if isinstance(v, dict):
        return sum(nbytes(x) for x in v.values())
    return 0


def array_bytes(model, contacts, strips, tallies: list, work: list) -> dict:
    """Bytes of this rank's arrays, by part: ``blocks`` (owned and ghosts), ``interfaces``,
    ``contacts`` (candidate pairs, their history and force slots), ``halo`` (exchange plans
    and buffers), ``work`` (the rest of the per-step arrays: pair force slots, adjacency,
    Verlet references, ...: the list ``work``) and ``tallies`` (only after a step that filled
    them)."""
    st = strips
    return {"blocks": nbytes(list(vars(model.blocks).values())),
            "interfaces": nbytes(list(vars(model.ifaces).values())),
            "contacts": nbytes(list(vars(contacts).values())),
            "halo": nbytes([st.send_idx, getattr(st, "send_buf", {}), getattr(st, "recv_buf", {})]),
            "tallies": nbytes(tallies), "work": nbytes(work)}
