"""Exact, order-independent sums (the reductions that keep results rank-count independent)."""

import math
from fractions import Fraction

import numpy as np
import pytest

from pdem.parallel.reduce import exact_partials, exact_sums


def _exact(values):
    """The correctly rounded sum, by exact rational arithmetic."""
    return float(sum((Fraction(float(v)) for v in values), Fraction(0)))


def ill_conditioned(rng, n):
    """Values over 600 orders of magnitude that cancel down to a small remainder."""
    big = rng.standard_normal(n) * 10.0 ** rng.integers(-300, 300, n)
    small = rng.standard_normal(n // 10) * 10.0 ** rng.integers(-20, 0, n // 10)
    data = np.concatenate([big, -big, small, [1e308, -1e308, 1.0, 2.0 ** -1074]])
    return data[rng.permutation(len(data))]


def _chunked_sum(data, cuts):
    parts = [exact_partials(np.ascontiguousarray(c)) for c in np.split(data, cuts)]
    return math.fsum(np.concatenate(parts))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_chunked_partials_give_the_same_sum_bitwise(seed):
    rng = np.random.default_rng(seed)
    data = ill_conditioned(rng, 2000)
    exact = _exact(data)
    whole = _chunked_sum(data, [])
    assert whole == exact
    for n_chunks in (2, 3, 7, 64, 500):
        cuts = np.sort(rng.choice(np.arange(len(data) + 1), n_chunks - 1))  # some chunks empty
        got = _chunked_sum(data, cuts)
        assert got.hex() == whole.hex()
    # any order, too
    assert _chunked_sum(data[::-1], [17, 900]).hex() == whole.hex()


def test_naive_summation_would_fail_here():
    data = np.array([1e16, 1.0, -1e16, 1.0] * 50)
    assert sum(data.tolist()) != 100.0  # left-to-right summation loses the ones
    assert _chunked_sum(data, [3, 101]) == 100.0
    assert exact_sums(None, [data])[0] == 100.0


def test_partials_are_an_exact_representation():
    rng = np.random.default_rng(7)
    data = ill_conditioned(rng, 300)
    p = exact_partials(data)
    assert sum(map(Fraction, p), Fraction(0)) == sum(map(Fraction, data), Fraction(0))
    # non-overlapping, in increasing magnitude
    mags = np.abs(p[p != 0])
    assert np.all(np.diff(mags) > 0)


def test_values_across_the_whole_exponent_range():
    # full-mantissa values 53 binary orders apart cannot merge: one partial each
    data = np.array([(1.0 + 2.0 ** -52) * 2.0 ** (53 * k) for k in range(-19, 20)] + [5e-324, -1.7e308])
    data = data[np.random.default_rng(3).permutation(len(data))]
    p = exact_partials(data)
    assert len(p) > 20
    assert sum(map(Fraction, p), Fraction(0)) == sum(map(Fraction, data), Fraction(0))
    assert math.fsum(p) == _exact(data)
    assert _chunked_sum(data, [5, 6, 30]) == _exact(data)


def test_exact_sums_of_several_columns():
    rng = np.random.default_rng(11)
    cols = [ill_conditioned(rng, 200), np.zeros(0), rng.standard_normal(1000), np.array([0.1] * 10)]
    got = exact_sums(None, cols)
    assert got == [_exact(c) for c in cols]
    assert got[1] == 0.0 and got[3] == _exact([0.1] * 10)
