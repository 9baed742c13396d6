"""Rank-count-independent reductions.

A sum of floating-point numbers depends on the order of additions. `exact_sums` makes it
independent of how the values are spread over ranks: every value is added exactly into a
fixed-point accumulator, an integer in units of 2^-1074 (the smallest double) split into
32-bit limbs held in int64 (a Kulisch accumulator: `N_LIMBS` limbs per column, room for
any sum of 2^31 doubles per rank over 2^24 ranks), and one MPI_Allreduce adds the limbs
as integers: exact, so in any order and on any reduction tree, in log2(P) rounds and with
a message of a fixed size. The total is rounded to the nearest double once (half to even),
the value `math.fsum` of all the values would give. Minima and maxima are exact already.
"""

from __future__ import annotations

import math

import numpy as np

from ..kernels.jit import kernel
from .comm import allreduce_max, allreduce_sum

LIMB_BITS = 32
N_LIMBS = 68  # 2,176 bits: 2^-1074 .. 2^1024 (2,098 bits), a sign and 77 bits of carry room
N_SLOTS = N_LIMBS + 3  # then counts of nan, +inf and -inf
SCALE_BITS = 1074  # a sum is held as an integer multiple of 2^-1074
MAX_VALUES = 1 << 31  # per column and rank: each value adds less than 2^32 to a limb


@kernel
def accumulate(values, row):
    """Add the exact value of every double in ``values`` to the fixed-point ``row`` (int64
    limbs of 32 bits, units of 2^-1074, not normalised: a limb may exceed 32 bits or be
    negative); nan, +inf and -inf are counted in the last three slots instead."""
    mask = (1 << LIMB_BITS) - 1
    bits = values.view(np.int64)
    for k in range(bits.shape[0]):
        u = bits[k]
        if u << 1 == 0:  # +0.0 or -0.0
            continue
        ex = (u >> 52) & 0x7FF
        frac = u & ((1 << 52) - 1)
        if ex == 0x7FF:
            if frac != 0:
                row[N_LIMBS] += 1
            elif u < 0:
                row[N_LIMBS + 2] += 1
            else:
                row[N_LIMBS + 1] += 1
            continue
        # |x| = a 2^(s - 1074): a 53-bit integer (52 for subnormals), s >= 0
        if ex == 0:
            a, s = frac, 0
        else:
            a, s = frac | (1 << 52), ex - 1
        q, r = s >> 5, s & 31
        lo = (a & mask) << r  # < 2^63
        hi = (a >> LIMB_BITS) << r  # < 2^53
        d0, d1, d2 = lo & mask, (lo >> LIMB_BITS) + (hi & mask), hi >> LIMB_BITS
        if u < 0:
            row[q] -= d0
            row[q + 1] -= d1
            row[q + 2] -= d2
        else:
            row[q] += d0
            row[q + 1] += d1
            row[q + 2] += d2


@kernel
def normalise(row):
    """Carry so that every limb but the last lies in [0, 2^32) (the last keeps the sign)."""
    mask = (1 << LIMB_BITS) - 1
    for i in range(N_LIMBS - 1):
        c = row[i] >> LIMB_BITS  # arithmetic shift: the floor of row[i] / 2^32
        row[i] &= mask
        row[i + 1] += c


def local_sums(columns) -> np.ndarray:
    """One rank's exact sums of several 1-D arrays: (len(columns), N_SLOTS) int64."""
    out = np.zeros((len(columns), N_SLOTS), dtype=np.int64)
    for i, c in enumerate(columns):
        c = np.ascontiguousarray(c, dtype=np.float64).reshape(-1)
        for k in range(0, len(c), MAX_VALUES):
            accumulate(c[k:k + MAX_VALUES], out[i])
            normalise(out[i])
    return out


def to_float(row: np.ndarray) -> float:
    """The double nearest to a row's exact value (half to even); nan when a nan or both
    infinities were summed, an infinity when one was; OverflowError past the largest double."""
    nan, pinf, ninf = (int(v) for v in row[N_LIMBS:N_SLOTS])
    if nan or (pinf and ninf):
        return math.nan
    if pinf or ninf:
        return math.inf if pinf else -math.inf
    limbs = row[:N_LIMBS].copy()
    normalise(limbs)
    total = (int.from_bytes(limbs[:-1].astype("<u4").tobytes(), "little")
             + (int(limbs[-1]) << (LIMB_BITS * (N_LIMBS - 1))))
    return total / (1 << SCALE_BITS) if total else 0.0  # int / int is correctly rounded


def exact_sums(comm, columns) -> list[float]:
    """Correctly rounded global sums of several 1-D arrays: one MPI_Allreduce of
    len(columns) x N_SLOTS int64 (568 B per column, whatever the rank count)."""
    return [to_float(row) for row in allreduce_sum(comm, local_sums(columns))]


global_max_array = allreduce_max
