"""The one place where numba's compile options are set.

Every kernel is compiled with on-disk caching (a second run pays no JIT), without
fastmath (results are bitwise reproducible), and with numpy's error model (a division by
zero gives inf/nan that the driver's checks catch, never an exception inside a kernel).
"""

import numba

OPTIONS = dict(cache=True, nogil=True, fastmath=False, error_model="numpy", boundscheck=False)


def kernel(fn):
    """Compile ``fn`` as a pdem kernel."""
    return numba.njit(**OPTIONS)(fn)
