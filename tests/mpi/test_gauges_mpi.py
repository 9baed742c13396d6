"""A group-loaded notched beam under MPI: run under ``mpirun -n P python -m pytest tests/mpi``.

The load, deflection and CMOD columns (pdem/state/gauges.py) of a run on P strips equal those of
the one-strip run bitwise; on two ranks the two gauge blocks are on different ranks (the
cut between the two strips along x passes the notch at mid-span). Collectives come before any rank-local
assertion.
"""

import numpy as np
import pytest

mpi4py = pytest.importorskip("mpi4py")
from mpi4py import MPI  # noqa: E402

from pdem.config import build_job  # noqa: E402
from pdem.run.simulation import Simulation  # noqa: E402

COMM = MPI.COMM_WORLD
# the gauge's two blocks on two ranks: the case the test sets up at 2
pytestmark = pytest.mark.ranks(2)
BEAM = {
    "specimen": {"outline": "notched-beam", "width": 0.12, "height": 0.03, "notch_width": 0.003,
                 "notch_depth": 0.01, "n_blocks": 150},
    "loading": {"test": "none", "ramp_time": 2e-5, "stop_fraction": 0.0},
    "solver": {"max_steps": 1500, "damping": "local"},
    "parallel": {"axis": "x", "rebalance_threshold": 0.0},
    "output": {"cmod_points": [[0.056, 0.0], [0.064, 0.0]], "history_every": 20},
    "groups": [
        {"name": "left", "near": [0.005, 0.0], "count": 2, "fixed": True},
        {"name": "right", "near": [0.115, 0.0], "count": 2, "fixed": True, "components": "y"},
        {"name": "load", "near": [0.06, 0.03], "count": 2, "velocity": [0.0, -0.2], "components": "y"},
    ],
}


def test_load_deflection_and_cmod_bitwise_on_any_rank_count():
    job = build_job(BEAM, source="beam-mpi")
    runs = []
    for comm in (None, COMM):
        sim = Simulation(job, comm=comm)
        sim.run()
        runs.append(sim)
    ser, par = runs
    b = par.model.blocks
    gauge = par.model.cmod_gauge.block_id
    owners = COMM.allgather([gid for gid in gauge if gid in set(b.block_id[:b.n_owned].tolist())])
    held_by = [next(r for r, mine in enumerate(owners) if gid in mine) for gid in gauge]
    same = ser.state_sha256() == par.state_sha256()  # collective
    assert same
    if COMM.size == 2:
        assert held_by[0] != held_by[1]  # the gauge spans the two ranks
    for key in ("load", "deflection", "cmod"):
        assert np.array_equal(np.asarray(ser.history[key]), np.asarray(par.history[key])), key
    assert max(par.history["load"]) > 0 and par.history["cmod"][-1] > 0
    assert par.record.peak_load == ser.record.peak_load
    assert par.record.step_at_peak_load == ser.record.step_at_peak_load
