"""Rank-count-independent reductions.

A sum of floating-point numbers depends on the order of additions. `exact_sum` makes it
independent of how the values are spread over ranks: each rank turns its values into
Shewchuk's non-overlapping partials (an exact representation of their sum), the partials
of all ranks are gathered, and `math.fsum` rounds their exact total once. Minima and
maxima are exact already.
"""

from __future__ import annotations

import math

import numpy as np

from ..kernels.jit import kernel


@kernel
def exact_partials(values):
    """Non-overlapping partials whose exact sum is the exact sum of ``values``."""
    partials = np.zeros(64)
    n = 0
    for k in range(values.shape[0]):
        x = values[k]
        i = 0
        for j in range(n):
            y = partials[j]
            if abs(x) < abs(y):
                x, y = y, x
            hi = x + y
            lo = y - (hi - x)
            if lo != 0.0:
                partials[i] = lo
                i += 1
            x = hi
        if i >= partials.shape[0]:
            grown = np.zeros(2 * partials.shape[0])
            grown[:i] = partials[:i]
            partials = grown
        partials[i] = x
        n = i + 1
    return partials[:n].copy()


def exact_sums(comm, columns) -> list[float]:
    """Correctly rounded global sums of several 1-D arrays (one collective call)."""
    local = [exact_partials(np.ascontiguousarray(c, dtype=np.float64)) for c in columns]
    if comm is None or comm.size == 1:
        gathered = [local]
    else:
        gathered = comm.allgather(local)
    return [math.fsum(np.concatenate([g[i] for g in gathered])) for i in range(len(columns))]


def global_max_array(comm, values: np.ndarray) -> np.ndarray:
    """Element-wise maximum over ranks of a small float array (one collective)."""
    if comm is None or comm.size == 1:
        return values
    from mpi4py import MPI
    out = np.empty_like(values)
    comm.Allreduce(values, out, op=MPI.MAX)
    return out
