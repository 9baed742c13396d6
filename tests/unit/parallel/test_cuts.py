"""`order_keys` and `from_keys` (pdem/parallel/cuts.py): doubles mapped to integers in their
order, and back. The strip cuts found from these keys on several ranks are tested under MPI
(tests/mpi/test_rows_mpi.py)."""

import numpy as np

from pdem.parallel.cuts import from_keys, order_keys


def test_order_keys_order_the_doubles():
    x = np.array([-np.inf, -3.5, -1e-300, -0.0, 0.0, 5e-324, 1e-300, 2.0, 1.7e308])
    k = order_keys(x)
    assert np.all(np.diff(k) >= 0) and k[3] == k[4]
    assert np.array_equal(from_keys(k), x + 0.0)
