"""Exact, order-independent sums (the reductions that keep results rank-count independent)."""

import math
from fractions import Fraction

import numpy as np
import pytest

from pdem.parallel import reduce
from pdem.parallel.reduce import N_LIMBS, exact_sums, local_sums, to_float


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
    """As on len(cuts) + 1 ranks: each chunk's fixed-point sum, added as integers (MPI_SUM)."""
    rows = [local_sums([c])[0] for c in np.split(data, cuts)]
    return to_float(np.sum(rows, axis=0))


def _value(row):
    """The exact rational value of a fixed-point row."""
    return sum(Fraction(int(v)) * Fraction(2) ** (32 * i - 1074) for i, v in enumerate(row[:N_LIMBS]))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_chunked_sums_are_the_same_bitwise(seed):
    rng = np.random.default_rng(seed)
    data = ill_conditioned(rng, 2000)
    exact = _exact(data)
    whole = _chunked_sum(data, [])
    assert whole == exact == math.fsum(data)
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


def test_the_fixed_point_row_is_exact():
    rng = np.random.default_rng(7)
    data = ill_conditioned(rng, 300)
    row = local_sums([data])[0]
    assert _value(row) == sum(map(Fraction, data), Fraction(0))
    # normalised: every limb but the last in [0, 2^32)
    assert np.all((row[:N_LIMBS - 1] >= 0) & (row[:N_LIMBS - 1] < 2 ** 32))


def test_values_across_the_whole_exponent_range():
    # full-mantissa values 53 binary orders apart, subnormals, the largest double
    data = np.array([(1.0 + 2.0 ** -52) * 2.0 ** (53 * k) for k in range(-19, 20)]
                    + [5e-324, -3e-310, 2.2250738585072014e-308, -1.7976931348623157e308])
    data = data[np.random.default_rng(3).permutation(len(data))]
    assert _value(local_sums([data])[0]) == sum(map(Fraction, data), Fraction(0))
    assert exact_sums(None, [data])[0] == _exact(data) == math.fsum(data)
    assert _chunked_sum(data, [5, 6, 30]) == _exact(data)
    for x in (5e-324, -5e-324, 1.7976931348623157e308, -2.0 ** -1022, 0.1):
        assert exact_sums(None, [np.array([x])])[0].hex() == x.hex()


def test_ties_round_half_to_even():
    one_ulp = 2.0 ** -52
    assert exact_sums(None, [np.array([1.0, one_ulp / 2])])[0] == 1.0  # tie: to the even 1.0
    assert exact_sums(None, [np.array([1.0 + one_ulp, one_ulp / 2])])[0] == 1.0 + 2 * one_ulp
    assert exact_sums(None, [np.array([1.0, one_ulp / 2, 2.0 ** -80])])[0] == 1.0 + one_ulp  # past the tie


def test_carries_over_many_values_and_chunks(monkeypatch):
    # 2^20 copies of a value whose limbs are all ones: every limb overflows 32 bits
    x = float.fromhex("0x1.fffffffffffffp-1000")
    data = np.full(1 << 20, x)
    data[::3] = -data[::3]  # negative limbs too
    exact = sum((Fraction(float(v)) for v in data[:12]), Fraction(0)) * (len(data) // 12) + sum(
        (Fraction(float(v)) for v in data[len(data) // 12 * 12:]), Fraction(0))
    got = local_sums([data])[0]
    assert _value(got) == exact
    monkeypatch.setattr(reduce, "MAX_VALUES", 1000)  # normalised every 1,000 values
    assert np.array_equal(local_sums([data])[0], got)
    assert to_float(got) == float(exact)


def test_non_finite_values_and_overflow():
    inf, nan = math.inf, math.nan
    got = exact_sums(None, [np.array([inf, 1.0]), np.array([-inf, -inf]), np.array([nan, 1.0]),
                            np.array([inf, -inf]), np.array([1e308, 1e308, -1e308])])
    assert got[0] == inf and got[1] == -inf and math.isnan(got[2]) and math.isnan(got[3])
    assert got[4] == 1e308  # an intermediate sum past the largest double is still exact
    with pytest.raises(OverflowError):
        exact_sums(None, [np.array([1e308, 1e308])])


def test_exact_sums_of_several_columns():
    rng = np.random.default_rng(11)
    cols = [ill_conditioned(rng, 200), np.zeros(0), rng.standard_normal(1000), np.array([0.1] * 10),
            np.array([-0.0, 0.0]), np.arange(12, dtype=np.int64)]
    got = exact_sums(None, cols)
    assert got == [_exact(c) for c in cols]
    assert got[1] == 0.0 and got[3] == _exact([0.1] * 10) and got[5] == 66.0
    assert math.copysign(1.0, got[4]) == 1.0
