"""`decomposition.permute_rows`: interfaces reordered in place through one scratch buffer,
the same as the fancy indexing it replaces."""

import types

import numpy as np

from pdem.run.decomposition import permute_rows


def test_permute_rows_is_fancy_indexing_in_place():
    rng = np.random.default_rng(7)
    k = 37
    cols = {"a": rng.random((k, 4, 2)), "b": rng.integers(0, 9, k).astype(np.int32),
            "c": rng.random(k) > 0.5, "d": rng.random((k, 3))}
    view = rng.random((k, 6))[:, ::2]  # not contiguous: replaced by a copy
    frozen = rng.random(k)
    frozen.flags.writeable = False  # read-only: replaced by a copy
    before = frozen.copy()
    obj = types.SimpleNamespace(**{n: v.copy() for n, v in cols.items()}, e=view, f=frozen)
    held = obj.a  # an array the caller still holds sees the new order
    perm = rng.permutation(k)
    permute_rows(obj, ("a", "b", "c", "d", "e", "f"), perm)
    for n, v in cols.items():
        assert np.array_equal(getattr(obj, n), v[perm]) and getattr(obj, n).dtype == v.dtype
    assert obj.a is held
    assert np.array_equal(obj.e, view[perm]) and obj.e.flags.c_contiguous
    assert np.array_equal(obj.f, frozen[perm]) and np.array_equal(frozen, before)  # the original is untouched


def test_a_column_of_zeros_is_left_as_it_is():
    rng = np.random.default_rng(3)
    k = 50
    zero = np.zeros((k, 2))
    negative = np.zeros(k)
    negative[4] = -0.0  # every bit counts: -0.0 is moved
    obj = types.SimpleNamespace(z=zero, n=negative.copy(), r=rng.random(k))
    perm = rng.permutation(k)
    r = obj.r.copy()
    permute_rows(obj, ("z", "n", "r"), perm)
    assert obj.z is zero and not zero.any()
    assert np.array_equal(obj.r, r[perm])
    assert np.signbit(obj.n).nonzero()[0].tolist() == [int(np.nonzero(perm == 4)[0][0])]
