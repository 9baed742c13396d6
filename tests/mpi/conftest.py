"""The MPI tests' session: the numba cache warmed by rank 0 before any rank compiles."""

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
