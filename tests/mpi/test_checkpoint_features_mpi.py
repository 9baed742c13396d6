"""checkpoint.h5 of the jobs beyond the defaults under MPI: run under ``mpirun -n P python -m pytest tests/mpi``.

For an interface law with its per-spring state, a strength spread, spring friction on
frictional platens and local damping; for lateral control (the gauge and the controller's
state) with zero-width fields; and for a group-loaded beam with a CMOD gauge: the checkpoint
written on P ranks is the one a single rank writes, every field of `pdem.fields` with the
width the job gives it ((n, 0) or (k, 0) where the job does not use it), and a restart
1 -> P and P -> 1 ends bitwise where the uninterrupted run ends. Collectives come before any
rank-local assertion.
"""

import os
import shutil
import tempfile

import numpy as np
import pytest

mpi4py = pytest.importorskip("mpi4py")
h5py = pytest.importorskip("h5py")
from mpi4py import MPI  # noqa: E402

from pdem.config import build_job, default_job  # noqa: E402
from pdem.fields import BLOCK_FIELDS, INTERFACE_FIELDS, features_of, trailing  # noqa: E402
from pdem.io.checkpoint_write import write_checkpoint  # noqa: E402
from pdem.run.simulation import Simulation  # noqa: E402

COMM = MPI.COMM_WORLD
# the features' fields are columns of the writer and the restart that test_checkpoint_mpi.py
# runs at 3 ranks too: here, at 2, that every field has its width and comes back bitwise
pytestmark = pytest.mark.ranks(2)
INFO = {"n_ranks", "writer"}
SMALL = ["specimen.n_blocks=120", "specimen.width=0.06", "specimen.height=0.12", "loading.stop_fraction=0",
         "loading.strain_rate=4", "loading.ramp_time=1e-5", "output.history_every=20", "output.checkpoint_every=0",
         "material.tensile_strength=1.5e6", "material.cohesion=3e6", "material.fracture_energy=20",
         "material.shear_fracture_energy=100"]
BEAM = {
    "specimen": {"outline": "notched-beam", "width": 0.12, "height": 0.03, "notch_width": 0.003,
                 "notch_depth": 0.01, "n_blocks": 150},
    "loading": {"test": "none", "ramp_time": 2e-5, "stop_fraction": 0.0},
    "solver": {"damping": "local"},
    "parallel": {"axis": "x", "rebalance_threshold": 0.0},
    "output": {"cmod_points": [[0.056, 0.0], [0.064, 0.0]], "history_every": 20, "checkpoint_every": 0},
    "groups": [
        {"name": "left", "near": [0.005, 0.0], "count": 2, "fixed": True},
        {"name": "right", "near": [0.115, 0.0], "count": 2, "fixed": True, "components": "y"},
        {"name": "load", "near": [0.06, 0.03], "count": 2, "velocity": [0.0, -0.2], "components": "y"},
    ],
}
CASES = {  # name: (the job of so many steps, steps, steps before the checkpoint)
    "yield-spread-spring-friction": (lambda steps: default_job(SMALL + [
        "material.interface_law='yield'", "material.strength_spread=0.2", "contact.friction_model='spring'",
        "loading.platens='frictional'", "solver.damping='local'", f"solver.max_steps={steps}"]), 2600, 1500),
    "softening-lateral": (lambda steps: default_job(SMALL + [
        "material.interface_law='softening'", "loading.control='lateral'", "loading.control_every=20",
        f"solver.max_steps={steps}"]), 3000, 1500),
    "beam-cmod": (lambda steps: build_job({**BEAM, "solver": {**BEAM["solver"], "max_steps": steps}},
                                          source="beam-mpi"), 1500, 700),
}


def datasets(path):
    out = {}
    with h5py.File(path, "r") as h5:
        out.update({f"@{k}": v for k, v in h5.attrs.items() if k not in INFO})
        h5.visititems(lambda name, obj: out.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
    return out


@pytest.fixture(scope="module", params=list(CASES))
def runs(request):
    """(job, uninterrupted run, checkpoint of one rank, of P ranks, restarted 1 -> P, P -> 1)."""
    make, steps, half = CASES[request.param]
    job = make(steps)
    ser = Simulation(job)
    ser.run()
    one, par = Simulation(make(half)), Simulation(make(half), comm=COMM)
    one.run()
    par.run()
    folder = COMM.bcast(tempfile.mkdtemp(prefix="pdem-ckf-") if COMM.rank == 0 else None)
    paths = {name: os.path.join(folder, name, "checkpoint.h5") for name in ("one", "par")}
    if COMM.rank == 0:
        for path in paths.values():
            os.makedirs(os.path.dirname(path))
        write_checkpoint(one.snapshot(), paths["one"])
    COMM.Barrier()
    write_checkpoint(par.snapshot(), paths["par"])
    to_p = Simulation(job, comm=COMM, checkpoint=paths["one"])
    to_p.run()
    to_1 = Simulation(job, checkpoint=paths["par"])
    to_1.run()
    yield request.param, job, ser, paths, to_p, to_1
    COMM.Barrier()
    if COMM.rank == 0:
        shutil.rmtree(folder, ignore_errors=True)


def test_the_file_does_not_depend_on_the_rank_count_and_has_every_field(runs):
    name, job, _, paths, _, _ = runs
    if COMM.rank == 0:
        one, par = datasets(paths["one"]), datasets(paths["par"])
        assert sorted(one) == sorted(par)
        for key in one:
            assert np.array_equal(one[key], par[key]), (name, key)
        feats = features_of(job)
        for group, fields in (("blocks", BLOCK_FIELDS), ("interfaces", INTERFACE_FIELDS)):
            for f in fields:
                assert one[f"{group}/{f.name}"].shape[1:] == trailing(f, feats), (name, f.name)
        assert one["contacts/ut"].shape[1:] == (int(job.contact.friction_model == "spring"),)
        for key in ("control_speed", "control_gauge", "control_time", "control_error", "control_updates"):
            assert f"@{key}" in one
        if name == "softening-lateral":
            assert one["interfaces/strength_factor"].shape[1] == 0 and one["blocks/platen_ut"].shape[1] == 0
            assert one["@control_updates"] > 10 and np.count_nonzero(one["blocks/gauge"]) > 0
        if name == "yield-spread-spring-friction":
            assert np.any(one["interfaces/yielded"] != 0) and np.any(one["interfaces/plastic_normal"] != 0)
            assert np.any(one["blocks/platen_ut"] != 0)
        if name == "beam-cmod":
            assert one["@cmod_gauge"] and one["interfaces/plastic_normal"].shape[1] == 0


def test_a_restart_1_to_p_and_p_to_1_is_bitwise(runs):
    name, _, ser, _, to_p, to_1 = runs
    shas = [s.state_sha256() for s in (ser, to_p, to_1)]  # collective (one strip: local), before any assertion
    states = COMM.allgather(tuple(to_p.loading.state.values()))
    assert len(set(shas)) == 1, name
    assert len(set(states)) == 1 and states[0] == tuple(ser.loading.state.values())
    for other in (to_p, to_1):
        assert other.step_count == ser.step_count
        assert other.loading.state == ser.loading.state
        assert (other.record.peak_load, other.record.step_at_peak_load) == (ser.record.peak_load,
                                                                          ser.record.step_at_peak_load)
        for key, values in ser.history.items():
            assert np.array_equal(np.asarray(values), np.asarray(other.history[key])), (name, key)
