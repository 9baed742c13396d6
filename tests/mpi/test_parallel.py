"""MPI contract tests: run under ``mpirun -n P python -m pytest tests/mpi`` (P = 2, 3, ...).

Every rank runs every test. The reference is the same job on one strip, computed on each
rank with ``comm=None``; the P-strip run must match it bitwise.
"""

import numpy as np
import pytest

mpi4py = pytest.importorskip("mpi4py")
from mpi4py import MPI  # noqa: E402

from pdem.config import default_job  # noqa: E402
from pdem.errors import InputError  # noqa: E402
from pdem.run.simulation import Simulation  # noqa: E402

COMM = MPI.COMM_WORLD
SMALL = ["specimen.n_blocks=240", "specimen.width=0.09", "specimen.height=0.18"]


def run_pair(overrides, steps=None, setup=None):
    """(serial simulation, parallel simulation) of the same job, both run to the end."""
    job = default_job(SMALL + overrides)
    out = []
    for comm in (None, COMM):
        sim = Simulation(job, comm=comm)
        if setup:
            setup(sim)
        if steps is None:
            sim.run()
        else:
            sim.record.history = {k: [] for k in ("step",)}
            for _ in range(steps):
                sim.step()
        out.append(sim)
    return out


@pytest.fixture(scope="module")
def cracked_pair():
    return run_pair(["loading.platens='frictional'", "loading.stop_fraction=0", "loading.max_strain=0.0011"])


def test_contract_bitwise_through_cracking(cracked_pair):
    ser, par = cracked_pair
    assert par.size == COMM.size
    assert ser.state_sha256() == par.state_sha256()
    for key, values in ser.history.items():
        assert np.array_equal(np.asarray(values), np.asarray(par.history[key])), key
    s = par.record.last
    assert s["cracked_interfaces"] > 20 and s["stress"] < 0.8 * par.record.peak_stress  # went post-peak
    assert par.rebuilds > 1


def test_events_identical(cracked_pair):
    ser, par = cracked_pair
    e1, _ = ser.gathered_events(0, root_only=False)
    e2, _ = par.gathered_events(0, root_only=False)
    assert len(e1["step"]) > 0
    for k in e1:
        assert np.array_equal(e1[k], e2[k]), k


# both strips of the docstring, one with block 0 and one without, are there at 2 ranks
@pytest.mark.ranks(2)
def test_fixed_platens_bitwise():
    """Laterally fixed ends (the blocks on the end faces bonded to the platens) on several strips:
    every strip keeps its platen bonds, whether or not it holds block 0."""
    ser, par = run_pair(["loading.platens='fixed'", "loading.stop_fraction=0", "loading.max_strain=0.0005"])
    assert ser.state_sha256() == par.state_sha256()
    for key, values in ser.history.items():
        assert np.array_equal(np.asarray(values), np.asarray(par.history[key])), key
    f = par.model.ifaces
    bonds = COMM.allgather(int(np.count_nonzero((f.ib < 0) & (f.ia < par.model.blocks.n_owned))))
    assert sum(bonds) == int(np.count_nonzero(ser.model.ifaces.ib < 0)) > 0
    assert par.record.last["stress"] > 1e6


def test_every_block_owned_once(cracked_pair):
    _, par = cracked_pair
    gids = COMM.allgather(par.model.blocks.block_id[:par.model.blocks.n_owned])
    allg = np.concatenate(gids)
    assert len(allg) == par.n_global and len(np.unique(allg)) == par.n_global


def test_bond_state_agrees_on_every_rank(cracked_pair):
    """A spring that failed on one rank has failed on every rank holding the interface."""
    _, par = cracked_pair
    f = par.model.ifaces
    copies = COMM.allgather((f.interface_id.copy(), f.failed.copy(), f.interface_mode.copy()))
    seen = {}
    crossing_failed = 0
    for gid, failed, mode in copies:
        for g, fl, md in zip(gid, failed, mode):
            if g in seen:
                assert seen[g] == (fl, md), f"interface {g} differs between ranks"
                crossing_failed += fl != 0
            else:
                seen[g] = (fl, md)
    if COMM.size > 1:
        assert crossing_failed > 0  # some failed bonds do cross a strip boundary


def test_migration_across_several_strips():
    """A bonded specimen translating along the strip axis: blocks cross several strips."""
    width, steps = 0.2, 1200
    speed = {}

    def push(sim):
        speed["v"] = 2.0 * width / (steps * sim.model.dt)  # two specimen widths over the run
        sim.model.blocks.velocity[:, 0] = speed["v"]
    over = ["loading.test='none'", "solver.damping=0.0", "parallel.axis='x'", f"specimen.width={width}",
            "specimen.height=0.06", "specimen.n_blocks=200", "solver.domain_margin=3"]
    ser, par = run_pair(over, steps=steps, setup=push)
    assert ser.state_sha256() == par.state_sha256()
    travelled = speed["v"] * par.time
    assert travelled > 1.5 * width  # every block has crossed at least one strip boundary
    b = par.model.blocks
    lo, hi = par.strips.lo_hi(par.rank)
    x = b.position[:b.n_owned, 0]
    assert np.all((x >= lo - par.skin) & (x < hi + par.skin))
    assert np.allclose(ser.model.blocks.velocity[:, 0], speed["v"])  # rigid translation: no force, no damping


def test_empty_rank_takes_part():
    """All blocks on rank 0: the other ranks own nothing and still join every collective."""
    def squeeze(sim):
        if sim.size > 1:
            sim.strips.cuts = np.full(sim.size - 1, 1e9)
            sim.rebuild()
    ser, par = run_pair(["loading.max_strain=0.0003", "parallel.rebalance_threshold=0"], setup=squeeze)
    same = ser.state_sha256() == par.state_sha256()  # collective: before any rank-local assertion
    if COMM.size > 1 and COMM.rank > 0:
        assert par.model.blocks.n_owned == 0
    assert same
    assert np.array_equal(ser.history["stress"], par.history["stress"])


def test_narrow_strips_are_refused():
    if COMM.size == 1:
        pytest.skip("needs several ranks")
    job = default_job(["specimen.n_blocks=20", "specimen.width=0.02", "specimen.height=0.02"])
    with pytest.raises(InputError, match="use at most"):
        Simulation(job, comm=COMM)


# re-cut blocks move as migrating blocks do, across 3 strips in test_migration_across_several_strips
@pytest.mark.ranks(2)
def test_recutting_changes_nothing_but_speed():
    if COMM.size == 1:
        pytest.skip("needs several ranks")
    over = ["loading.platens='frictional'", "loading.stop_fraction=0", "loading.max_strain=0.0011",
            "parallel.rebalance_threshold=1.0000001", "parallel.rebalance_interval=50"]
    ser, par = run_pair(over)
    assert par.rebalances > 0
    assert ser.state_sha256() == par.state_sha256()
    assert np.array_equal(ser.history["stress"], par.history["stress"])
