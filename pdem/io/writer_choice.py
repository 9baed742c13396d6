"""Which HDF5 writer a run's output uses: collective (``mpio``, h5py built with MPI, several
ranks) or serial (rank 0 writes what the others send), and the warning a serial writer on
many blocks and ranks gives. Shared by results.h5 and checkpoint.h5.
"""

from __future__ import annotations

from ..errors import InputError


def h5py_has_mpi() -> bool:
    import h5py
    return bool(h5py.get_config().mpi)


SERIAL_CHEAP_BLOCKS = 1_000_000  # up to here gathering a frame or a checkpoint to rank 0 is cheap


def serial_gather_warning(kind: str, n_ranks: int, n_blocks: int, requested: str) -> str:
    """What to tell the user of a run whose results.h5 and checkpoint.h5 are gathered to rank
    0 (``kind`` 'serial' on several ranks) when that is not cheap; '' otherwise."""
    if kind != "serial" or n_ranks == 1 or n_blocks <= SERIAL_CHEAP_BLOCKS:
        return ""
    why = "output.writer = 'serial'" if requested == "serial" else "this h5py is built without MPI"
    return (f"{why}: rank 0 gathers and writes every frame and checkpoint of the {n_blocks:,} blocks alone "
            f"(its memory and time grow with the whole specimen, not its share); for runs this large use h5py "
            "with MPI (docs/install.md) and output.writer = 'auto'")


def choose_writer(requested: str, n_ranks: int) -> str:
    """'mpio' or 'serial' for a run on ``n_ranks`` (InputError if mpio is impossible)."""
    if requested == "serial" or n_ranks == 1:
        return "serial"
    if h5py_has_mpi():
        return "mpio"
    if requested == "mpio":
        raise InputError("output.writer = 'mpio': this h5py is built without MPI (see docs/install.md); "
                         "use 'auto' or 'serial'")
    return "serial"
