"""The thin layer over MPI that the rest of pdem calls.

Every function takes ``comm``, an mpi4py communicator or None; None and a communicator of
one rank are the same case (`normalise`), in which each collective returns what one rank
would get without calling MPI. Every rank must call every collective here, also a rank
with nothing to contribute (docs/parallel.md). mpi4py is imported only when a
communicator of several ranks is used, so ``import pdem`` does no MPI work.

The object collectives (`allgather`, `gather`, `bcast`) pickle; they are meant for small
messages (a line of text, a few numbers per rank). Arrays of O(N/P) rows go through the
buffer-based functions of this package (`reduce`, `rows`, `strips`).
"""

from __future__ import annotations

import numpy as np


def normalise(comm):
    """The communicator, or None for one rank."""
    return comm if (comm is not None and comm.size > 1) else None


def rank(comm) -> int:
    return 0 if comm is None else comm.rank


def size(comm) -> int:
    return 1 if comm is None else comm.size


def world():
    """MPI_COMM_WORLD, or None when mpi4py is not installed."""
    try:
        from mpi4py import MPI
    except ImportError:  # pragma: no cover - mpi4py is a dependency, but stay usable without it
        return None
    return MPI.COMM_WORLD


def allgather(comm, obj) -> list:
    """[obj of rank 0, obj of rank 1, ...] on every rank."""
    return [obj] if size(comm) == 1 else comm.allgather(obj)


def gather(comm, obj, root: int = 0):
    """The list of every rank's obj on ``root``, None elsewhere."""
    return [obj] if size(comm) == 1 else comm.gather(obj, root=root)


def bcast(comm, obj, root: int = 0):
    """``root``'s obj on every rank."""
    return obj if size(comm) == 1 else comm.bcast(obj, root=root)


def barrier(comm):
    if size(comm) > 1:
        comm.Barrier()


def first_message(comm, msg: str) -> str:
    """The first non-empty line among the ranks' ``msg`` (rank order), or "" (collective)."""
    return next((m for m in allgather(comm, msg) if m), "")


def allreduce_max(comm, values: np.ndarray) -> np.ndarray:
    """Element-wise maximum over ranks of a small float array (one collective)."""
    if size(comm) == 1:
        return values
    from mpi4py import MPI
    out = np.empty_like(values)
    comm.Allreduce(values, out, op=MPI.MAX)
    return out


def allreduce_sum(comm, values: np.ndarray) -> np.ndarray:
    """Element-wise sum over ranks of an integer array (exact; one collective)."""
    if size(comm) == 1:
        return values
    from mpi4py import MPI
    out = np.empty_like(values)
    comm.Allreduce(values, out, op=MPI.SUM)
    return out


def alltoall(comm, sends: list) -> list:
    """Object all-to-all: ``sends[r]`` goes to rank r; returns what each rank sent here."""
    return list(sends) if size(comm) == 1 else comm.alltoall(sends)


def exscan(comm, value: int) -> int:
    """Sum of an integer over the ranks before this one (0 on rank 0)."""
    if size(comm) == 1:
        return 0
    got = comm.exscan(int(value))
    return 0 if got is None else int(got)


def total(comm, value: int) -> int:
    """Sum of an integer over all ranks."""
    return int(value) if size(comm) == 1 else int(comm.allreduce(int(value)))


def abort(comm, status: int):
    """End every rank of ``comm`` with ``status`` (no-op on one rank: the caller exits)."""
    if size(comm) > 1:
        comm.Abort(status)
