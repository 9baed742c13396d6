"""[[groups]] under MPI: run under ``mpirun -n P python -m pytest tests/mpi`` (P = 2, 3, ...).

The same job on one strip (``comm=None``, on every rank) and on P strips must agree bitwise,
history columns of the groups included; the group arrays travel with migrating blocks.
Collectives (state_sha256, allgather) come before any rank-local assertion.
"""

import numpy as np
import pytest

mpi4py = pytest.importorskip("mpi4py")
from mpi4py import MPI  # noqa: E402

from pdem.config import build_job  # noqa: E402
from pdem.run.simulation import Simulation  # noqa: E402

COMM = MPI.COMM_WORLD
# the group columns travel with their blocks, in the migration that test_parallel.py runs
# across three strips
pytestmark = pytest.mark.ranks(2)
BEAM = {
    "specimen": {"outline": "notched-beam", "width": 0.12, "height": 0.03, "notch_width": 0.003,
                 "notch_depth": 0.01, "n_blocks": 220},
    "loading": {"test": "none", "ramp_time": 2e-5},
    "parallel": {"axis": "x"},
    "groups": [
        {"name": "left", "near": [0.005, 0.0], "count": 2, "fixed": True},
        {"name": "right", "near": [0.115, 0.0], "count": 2, "fixed": True},
        {"name": "load", "near": [0.06, 0.03], "count": 2, "velocity": [0.0, -0.5]},
        {"name": "push", "region": [0.0, 0.015, 0.01, 0.03], "force": [2.0e5, 0.0]},
    ],
}


def run_pair(data, steps):
    job = build_job(data, source="groups-mpi")
    out = []
    for comm in (None, COMM):
        sim = Simulation(job, comm=comm)
        for _ in range(steps):
            sim.step()
            if sim.step_count % 50 == 0:
                sim.sampled(sim.sample())
        out.append(sim)
    return out


def test_groups_bitwise_on_any_rank_count():
    ser, par = run_pair(BEAM, 2500)
    same = ser.state_sha256() == par.state_sha256()  # collective
    assert same
    names = [k for k in ser.history if k.startswith("group_")]
    assert "group_load_fy" in names and "group_work" in names
    for key, values in ser.history.items():
        assert np.array_equal(np.asarray(values), np.asarray(par.history[key])), key
    s = par.record.last
    assert s["group_load_fy"] < 0 and s["group_load_uy"] < 0  # the loading blocks push the beam down
    assert s["failed_springs"] > 0  # loaded past the first failures


def test_group_arrays_travel_with_migrating_blocks():
    """Every block in a velocity group moving two widths along the strip axis."""
    width, steps = 0.2, 1200
    probe = Simulation(build_job({"specimen": {"width": width, "height": 0.06, "n_blocks": 200},
                                  "loading": {"test": "none"}}, source="probe"))
    v = 2.0 * width / (steps * probe.model.dt)
    data = {"specimen": {"width": width, "height": 0.06, "n_blocks": 200},
            "loading": {"test": "none", "ramp_time": 0.0}, "solver": {"damping": 0.0, "domain_margin": 3.0},
            "parallel": {"axis": "x", "rebalance_threshold": 0.0},
            "groups": [{"name": "all", "region": [-1.0, 0.03, 1.0, 1.0], "velocity": [v, 0.0]},
                       {"name": "rest", "region": [-1.0, -1.0, 1.0, 0.03], "velocity": [v, 0.0]}]}
    ser, par = run_pair(data, steps)
    same = ser.state_sha256() == par.state_sha256()
    b = par.model.blocks
    no = b.n_owned
    mine = COMM.allgather((b.block_id[:no].copy(), b.group[:no].copy(), b.prescribed[:no].copy(),
                           b.initial_position[:no].copy()))
    assert same
    gid = np.concatenate([m[0] for m in mine])
    order = np.argsort(gid)
    sb = ser.model.blocks
    assert np.array_equal(gid[order], sb.block_id)
    for j, name in ((1, "group"), (2, "prescribed"), (3, "initial_position")):
        assert np.array_equal(np.concatenate([m[j] for m in mine])[order], getattr(sb, name)), name
    assert par.rebuilds > 1
