"""Strength heterogeneity: each interface's tensile strength and cohesion (`material.strength_spread`).

One draw per interface, from a counter-based hash of (specimen.seed, interface id)
(splitmix64), so an interface has the same strength on any rank count, in any order of
construction and through a restart. The draw is a Weibull variate with mean 1 and the
given coefficient of variation; it scales both strengths of the interface, so C_s /
sigma_t (and the Mohr-Coulomb rule friction * sigma_t < C_s) is that of the material on
every interface.
"""

from __future__ import annotations

import math

import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


def splitmix64(x: np.ndarray) -> np.ndarray:
    """The splitmix64 finaliser of ``x`` + golden ratio (uint64, element-wise)."""
    with np.errstate(over="ignore"):
        z = np.asarray(x, dtype=np.uint64) + _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * _M1
        z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


def uniform(seed: int, ids: np.ndarray) -> np.ndarray:
    """Uniform numbers in (0, 1), one per id, a function of (seed, id) only."""
    key = splitmix64(np.uint64(seed))
    with np.errstate(over="ignore"):
        z = splitmix64(key ^ (np.asarray(ids, dtype=np.uint64) * _GOLDEN))
    return ((z >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0 ** -53


def weibull_shape(cv: float) -> float:
    """The Weibull modulus m whose coefficient of variation is ``cv`` (bisection on log m)."""
    def cv_of(m):
        g1 = math.lgamma(1.0 + 1.0 / m)
        g2 = math.lgamma(1.0 + 2.0 / m)
        return math.sqrt(max(math.exp(g2 - 2.0 * g1) - 1.0, 0.0))
    lo, hi = 0.05, 1e4  # cv_of decreases with m: from ~ 1e5 down to ~ 1.3e-4
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        if cv_of(mid) > cv:
            lo = mid
        else:
            hi = mid
    return math.sqrt(lo * hi)


def strength_factors(seed: int, ids: np.ndarray, cv: float) -> np.ndarray:
    """Weibull factors of mean 1 and coefficient of variation ``cv``, one per interface id."""
    ids = np.asarray(ids)
    if cv <= 0.0:
        return np.ones(len(ids))
    m = weibull_shape(cv)
    scale = 1.0 / math.exp(math.lgamma(1.0 + 1.0 / m))
    u = uniform(seed, ids)
    return scale * (-np.log1p(-u)) ** (1.0 / m)
