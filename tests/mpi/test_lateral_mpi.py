"""Lateral control under MPI: run under ``mpirun -n P python -m pytest tests/mpi`` (P = 2, 3, ...).

The gauge's blocks are chosen from the assembly and its sums are exact, so the P-strip run takes
the same platen speeds as the one-strip run (``comm=None``, on every rank), through cracking and
the platens' turn back; a checkpoint written on P ranks at mid-run and resumed on P ranks, or on
one strip, continues exactly. Collectives (state_sha256) come before any rank-local assertion.
"""

import numpy as np
import pytest

mpi4py = pytest.importorskip("mpi4py")
from mpi4py import MPI  # noqa: E402

from pdem.config import default_job  # noqa: E402
from pdem.io.checkpoint_write import write_checkpoint  # noqa: E402
from pdem.run.simulation import Simulation  # noqa: E402

COMM = MPI.COMM_WORLD
# the gauge's sums are exact reductions (any split gives the same bits); the strips of 3
# ranks are test_parallel.py's, the restart on 3 test_checkpoint_mpi.py's
pytestmark = pytest.mark.ranks(2)
JOB = ["specimen.n_blocks=120", "specimen.width=0.06", "specimen.height=0.12", "loading.ramp_time=1e-5",
       "loading.strain_rate=4", "loading.stop_fraction=0", "solver.max_steps=3000", "output.history_every=20",
       "output.checkpoint_every=0", "loading.control='lateral'", "loading.control_every=20",
       "material.interface_law='softening'", "material.fracture_energy=20", "material.shear_fracture_energy=100",
       "material.tensile_strength=1.5e6", "material.cohesion=3e6"]
HALF = 1500  # steps before the checkpoint


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """(one strip, P strips, resumed on P strips, resumed on one strip) from a checkpoint at HALF."""
    job = default_job(JOB)
    ser = Simulation(job)
    ser.run()
    par = Simulation(job, comm=COMM)
    par.run()
    first = Simulation(default_job(JOB + [f"solver.max_steps={HALF}"]), comm=COMM)
    first.run()
    path = COMM.bcast(str(tmp_path_factory.mktemp("ck") / "checkpoint.h5") if COMM.rank == 0 else None)
    write_checkpoint(first.snapshot(), path)
    again = Simulation(job, comm=COMM, checkpoint=path)
    again.run()
    alone = Simulation(job, checkpoint=path)
    alone.run()
    return ser, par, again, alone


def test_lateral_control_bitwise_on_any_rank_count_and_through_a_restart(runs):
    ser, par, again, alone = runs
    shas = [s.state_sha256() for s in runs]  # collective (one strip: local), before any assertion
    states = COMM.allgather(tuple(par.loading.state.values()))
    assert par.size == COMM.size and ser.step_count == 3000
    assert len(shas) == 4 and len(set(shas)) == 1
    assert len(set(states)) == 1 and states[0] == tuple(ser.loading.state.values())
    for other in (par, again, alone):
        assert other.loading.state == ser.loading.state
        for key, values in ser.history.items():
            assert np.array_equal(np.asarray(values), np.asarray(other.history[key])), key
    v = np.asarray(ser.history["platen_speed"])
    steps = np.asarray(ser.history["step"])
    assert v.min() < 0 and np.any(v[steps > HALF] < 0)  # the platens moved back, after the restart too
    assert len(np.unique(v[steps > HALF])) > 10  # the controller acted after it
    assert ser.record.last["fracture_energy"] > 0  # the springs have softened
