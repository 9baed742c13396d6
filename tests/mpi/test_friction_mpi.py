"""Sticking friction (contact.friction_model = "spring") under MPI: run under ``mpirun -n P python
-m pytest tests/mpi``. The tangential springs' displacements live with their contacts (candidate
pairs, crack contacts, platen contacts), so they migrate and are checkpointed with them: a
frictional compression through cracking gives the same state and history on P strips as on one,
and through a checkpoint and restart. Collectives come before any rank-local assertion."""

import numpy as np
import pytest

mpi4py = pytest.importorskip("mpi4py")
from mpi4py import MPI  # noqa: E402

from pdem.config import default_job  # noqa: E402
from pdem.io.checkpoint_write import write_checkpoint  # noqa: E402
from pdem.run.simulation import Simulation  # noqa: E402

COMM = MPI.COMM_WORLD
# the tangential springs travel with their contacts, in the halo and migration that
# test_parallel.py runs at 3 ranks too
pytestmark = pytest.mark.ranks(2)
JOB = ["specimen.n_blocks=240", "specimen.width=0.09", "specimen.height=0.18", "loading.platens='frictional'",
       "contact.friction_model='spring'", "loading.stop_fraction=0", "loading.max_strain=0.0011"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """(one strip, P strips, P strips stopped at 1500 steps, checkpointed and resumed)."""
    job = default_job(JOB)
    ser = Simulation(job)
    ser.run()
    par = Simulation(job, comm=COMM)
    par.run()
    first = Simulation(default_job(JOB + ["solver.max_steps=1500"]), comm=COMM)
    first.run()
    path = COMM.bcast(str(tmp_path_factory.mktemp("ck") / "checkpoint.h5") if COMM.rank == 0 else None)
    write_checkpoint(first.snapshot(), path)
    second = Simulation(job, comm=COMM, checkpoint=path)
    second.run()
    return ser, par, second


def test_spring_friction_bitwise_on_any_rank_count_and_through_a_restart(runs):
    ser, par, resumed = runs
    shas = [s.state_sha256() for s in runs]
    stuck = COMM.allreduce(int(np.count_nonzero(par.model.blocks.platen_ut[:par.model.blocks.n_owned])))
    assert shas[0] == shas[1] == shas[2]
    for key, values in ser.history.items():
        assert np.array_equal(np.asarray(values), np.asarray(par.history[key])), key
        assert np.array_equal(np.asarray(values), np.asarray(resumed.history[key])), key
    s = par.record.last
    assert s["cracked_interfaces"] > 20 and stuck > 0
    assert abs(s["shear_top"]) + abs(s["shear_bottom"]) > 0
