"""Adaptive platen control under MPI: run under ``mpirun -n P python -m pytest tests/mpi`` (P = 2, 3, ...).

The controller reads only exactly reduced energies, so the P-strip run takes the same speeds
as the one-strip run (``comm=None``, on every rank), and the runs agree bitwise through
cracking. Collectives (state_sha256, allgather) come before any rank-local assertion.
"""

import numpy as np
import pytest

mpi4py = pytest.importorskip("mpi4py")
from mpi4py import MPI  # noqa: E402

from pdem.config import default_job  # noqa: E402
from pdem.run.simulation import Simulation  # noqa: E402

COMM = MPI.COMM_WORLD
# the controller reads exactly reduced energies (any split of the sum gives the same bits,
# tests/unit/parallel/test_reduce.py); the strips of 3 ranks are test_parallel.py's
pytestmark = pytest.mark.ranks(2)
SMALL = ["specimen.n_blocks=240", "specimen.width=0.09", "specimen.height=0.18", "loading.ramp_time=2e-5"]
ADAPTIVE = ["loading.control='adaptive'", "loading.target_ratio=3e-3", "loading.control_every=30",
            "loading.stop_fraction=0", "loading.max_strain=0.0008"]


@pytest.fixture(scope="module")
def adaptive_pair():
    job = default_job(SMALL + ADAPTIVE)
    out = []
    for comm in (None, COMM):
        sim = Simulation(job, comm=comm)
        sim.run()
        out.append(sim)
    return out


def test_adaptive_bitwise_on_any_rank_count(adaptive_pair):
    ser, par = adaptive_pair
    sha_ser, sha_par = ser.state_sha256(), par.state_sha256()
    speeds = COMM.allgather(par.loading.speed)
    assert par.size == COMM.size
    assert sha_ser == sha_par
    assert len(set(speeds)) == 1 and speeds[0] == ser.loading.speed
    for key, values in ser.history.items():
        assert np.array_equal(np.asarray(values), np.asarray(par.history[key])), key
    v = np.asarray(par.history["platen_speed"])
    assert len(np.unique(v[v > 0])) > 5  # the controller acted
    assert par.record.last["cracked_interfaces"] > 0
