"""The MPI tests' session: the numba cache warmed by rank 0 before any rank compiles, and
the tests run at the rank counts they name.

``@pytest.mark.ranks(2)`` (or ``pytestmark = pytest.mark.ranks(2)`` for a module): under
``mpirun -n P``, the test runs only when P is one of the counts given, and is deselected
otherwise (on every rank alike). A test without the mark runs at every P. `make test` runs
this folder at P = 2 and P = 3 (oversubscribed on two cores): what a third rank adds (a
middle strip with a neighbour on each side, an odd split of the rows, two ranks that own
nothing) is run at 3; a test whose result depends only on there being more than one rank
is marked ``ranks(2)``.
"""

from __future__ import annotations

try:
    from mpi4py import MPI
except ImportError:  # the modules skip themselves
    MPI = None


def pytest_sessionstart(session):
    if MPI is None:
        return
    comm = MPI.COMM_WORLD
    if comm.size > 1:
        if comm.rank == 0:
            from warm_kernels import warm_or_say_why
            warm_or_say_why()
        comm.Barrier()


def pytest_collection_modifyitems(config, items):
    if MPI is None:
        return
    size = MPI.COMM_WORLD.size
    keep, drop = [], []
    for item in items:
        mark = item.get_closest_marker("ranks")
        (keep if mark is None or size in mark.args else drop).append(item)
    if drop:
        config.hook.pytest_deselected(items=drop)
        items[:] = keep
