"""The tiled set-up under MPI (``specimen.generator = "tiled"``, pdem/run/setup.py): run
under ``mpirun -n P python -m pytest tests/mpi`` (P = 2, 3, ...).

Every rank builds only its share of the specimen; the specimen, and the run on it, must be
bit for bit those of one rank (``comm=None``, on every rank). Collectives come before any
rank-local assertion.
"""

import numpy as np
import pytest

mpi4py = pytest.importorskip("mpi4py")
from mpi4py import MPI  # noqa: E402

from pdem.run.simulation import Simulation  # noqa: E402
from setup_helpers import job_of, run  # noqa: E402

COMM = MPI.COMM_WORLD


def job(**sections):
    return job_of({"generator": "tiled", "width": 0.2, "height": 0.1, "n_blocks": 2500}, "setup-mpi", **sections)


def test_tiled_specimen_and_run_are_the_same_on_any_rank_count():
    j = job()
    ser, par = run(j, None, 400), run(j, COMM, 400)
    same = ser.state_sha256() == par.state_sha256()  # collective
    owned = COMM.allreduce(par.model.blocks.n_owned)
    assert same
    assert owned == ser.n_global == 2500
    assert par.model.dt_critical == ser.model.dt_critical and par.model.mean_size == ser.model.mean_size
    for key, values in ser.history.items():
        assert np.array_equal(np.asarray(values), np.asarray(par.history[key])), key
    assert ser.record.last["stress"] > 0


def test_tiled_groups_select_the_same_blocks_on_any_rank_count():
    groups = [{"name": "pin", "near": [0.1, 0.0], "count": 3, "fixed": True},
              {"name": "push", "region": [0.0, 0.04, 0.02, 0.06], "force": [1.0e4, 0.0]}]
    j = job(loading={"test": "none", "ramp_time": 1e-5}, groups=groups)
    ser, par = run(j, None, 200), run(j, COMM, 200)
    same = ser.state_sha256() == par.state_sha256()
    counts = [COMM.allreduce(int(np.count_nonzero(par.model.blocks.group[:par.model.blocks.n_owned] == g)))
              for g in (0, 1)]
    assert same
    assert counts == [ser.model.groups[0].count, ser.model.groups[1].count] and counts[0] == 3
    assert [g.mass for g in par.model.groups] == [g.mass for g in ser.model.groups]


def test_a_margin_too_narrow_for_a_cell_falls_back_to_the_whole_ring(monkeypatch):
    import pdem.run.setup as setup
    j = job(loading={"test": "none", "ramp_time": 1e-5})
    wide = Simulation(j, comm=COMM)
    monkeypatch.setattr(setup, "MARGIN_SPACINGS", 0.3)  # too narrow for any cell at a strip's edge
    narrow = Simulation(j, comm=COMM)
    same = wide.state_sha256() == narrow.state_sha256()
    assert same
    assert narrow.model.dt_critical == wide.model.dt_critical


def test_the_zero_state_made_where_the_rows_land_runs_as_one_rank(monkeypatch):
    """The fields that start at zero (`fields.STARTS_ZERO`) are not sent: each rank makes them
    where its rows land, here every one a mapping of its own (`memory.zeros` from one byte
    up), and the run is bit for bit one rank's (whose zeros are ordinary arrays)."""
    import mmap

    from pdem import fields, memory
    j = job(contact={"friction_model": "spring"})
    ser = run(j, None, 300)
    monkeypatch.setattr(memory, "ZERO_PAGES_BYTES", 1)
    par = Simulation(j, comm=COMM)
    mapped = [name for obj in (par.model.blocks, par.model.ifaces) for name in fields.STARTS_ZERO
              if hasattr(obj, name) and getattr(obj, name).size and isinstance(getattr(obj, name).base, mmap.mmap)]
    for _ in range(300):
        par.step()
    same = ser.state_sha256() == par.state_sha256()  # collective
    assert same
    assert {"velocity", "failed", "fracture_energy", "contact_ut"} <= set(mapped)
