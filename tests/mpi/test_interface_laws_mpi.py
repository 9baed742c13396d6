"""The yield and softening interface laws on P ranks: bitwise the one-strip run, and a
restart (checkpoint at mid-run, resumed on P ranks) continues exactly."""

import os
import tempfile

import numpy as np
import pytest

mpi4py = pytest.importorskip("mpi4py")
from mpi4py import MPI  # noqa: E402

from pdem.config import default_job  # noqa: E402
from pdem.io.checkpoint_write import write_checkpoint  # noqa: E402
from pdem.run.simulation import Simulation  # noqa: E402

COMM = MPI.COMM_WORLD
# the laws' per-spring state travels in the halo and the checkpoint that test_parallel.py
# and test_checkpoint_mpi.py run at 3 ranks too
pytestmark = pytest.mark.ranks(2)
SMALL = ["specimen.n_blocks=120", "specimen.width=0.06", "specimen.height=0.12", "loading.stop_fraction=0",
         "loading.max_strain=0.001", "loading.strain_rate=4", "loading.ramp_time=1e-5",  # 2600 steps
         "material.tensile_strength=1.5e6", "material.cohesion=3e6", "material.fracture_energy=20",
         "material.shear_fracture_energy=100", "material.strength_spread=0.2", "output.checkpoint_every=0"]
HALF = 1500  # steps before the checkpoint


def _events(sim):
    ev, _ = sim.gathered_events(0, root_only=False)
    return ev


@pytest.fixture(scope="module", params=["yield", "softening"])
def runs(request):
    job = default_job(SMALL + [f"material.interface_law='{request.param}'"])
    ser = Simulation(job, comm=None)
    ser.run()
    par = Simulation(job, comm=COMM)
    par.run()
    first = Simulation(default_job(SMALL + [f"material.interface_law='{request.param}'",
                                            f"solver.max_steps={HALF}"]), comm=COMM)
    first.run()
    folder = COMM.bcast(tempfile.mkdtemp(prefix="pdem-law-") if COMM.rank == 0 else None, root=0)
    path = os.path.join(folder, "checkpoint.h5")
    write_checkpoint(first.snapshot(), path)
    again = Simulation(job, comm=COMM, checkpoint=path)
    again.run()
    return request.param, ser, par, again


def test_p_ranks_match_one_strip_and_a_restart(runs):
    law, ser, par, again = runs
    shas = [s.state_sha256() for s in (ser, par, again)]  # collective, before any assertion
    events = [_events(s) for s in (ser, par, again)]
    assert ser.step_count > HALF
    assert shas[0] == shas[1] == shas[2], law
    for other in (par, again):
        for key, values in ser.history.items():
            assert np.array_equal(np.asarray(values), np.asarray(other.history[key])), (law, key)
    assert len(events[0]["step"]) > 0 and ser.record.last["failed_springs"] > 0
    for ev in events[1:]:
        for k in events[0]:
            assert np.array_equal(events[0][k], ev[k]), (law, k)
