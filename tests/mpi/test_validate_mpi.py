"""`pdem validate` of a tiled specimen under MPI (pdem/run/tiled_check.py): run under
``mpirun -n P python -m pytest tests/mpi`` (P = 2, 3, ...).

Each rank builds its tiles of the run's set-up, a batch at a time; the figures must be
those of the whole build on one process and the time step that of the run, on any P, and
an error must reach every rank. Collectives come before any rank-local assertion.
"""

import pytest

mpi4py = pytest.importorskip("mpi4py")
from mpi4py import MPI  # noqa: E402

from pdem import api  # noqa: E402
from pdem.config import build_job  # noqa: E402
from pdem.run.tiled_check import check_tiled  # noqa: E402
from pdem.errors import InputError  # noqa: E402
from pdem.run.simulation import Simulation  # noqa: E402
from pdem.run.validate import check_model, figures  # noqa: E402

COMM = MPI.COMM_WORLD


def job(**sections):
    data = {"specimen": {"generator": "tiled", "width": 0.2, "height": 0.1, "n_blocks": 4000},
            "loading": {"test": "compression", "platens": "fixed"}, "material": {"strength_spread": 0.2}}
    for key, value in sections.items():
        data.setdefault(key, {}).update(value) if isinstance(value, dict) else data.__setitem__(key, value)
    return build_job(data, source="v.toml")


@pytest.mark.parametrize("sections", [
    {},
    {"specimen": {"width": 0.1, "height": 0.25, "n_blocks": 3000}, "contact": {"friction_model": "spring"},
     "groups": [{"name": "pin", "near": [0.05, 0.0], "count": 3, "fixed": True}]},
])
def test_distributed_figures_are_those_of_one_process_and_of_the_run(sections):
    j = job(**sections)
    par = [check_tiled(j, COMM, ranks=1, batch=k) for k in (None, 1)]
    run = Simulation(j, comm=COMM).model
    whole = figures(check_model(j))
    assert par == [whole, whole]
    assert (run.dt, run.dt_critical, run.mean_size) == (whole.dt, whole.dt_critical, whole.mean_size)


def test_a_rank_without_tiles_takes_part():
    j = job(specimen={"width": 0.02, "height": 0.02, "n_blocks": 60})  # one tile
    assert check_tiled(j, COMM, ranks=1) == figures(check_model(j))


@pytest.mark.parametrize("sections, ranks", [
    ({"solver": {"time_step": 1e-3}}, None),
    ({}, 1000),
    ({"groups": [{"name": "a", "region": [0.0, 0.0, 0.05, 0.05], "fixed": True},
                 {"name": "b", "near": [0.05, 0.05], "count": 4, "fixed": True}]}, None),
])
def test_an_error_is_raised_on_every_rank_with_the_whole_build_message(sections, ranks):
    j = job(**sections)
    try:
        check_model(j, ranks=COMM.size if ranks is None else ranks)
        expected = None
    except InputError as exc:
        expected = exc.messages
    try:
        api.validate(j, comm=COMM, ranks=ranks, batch_tiles=2)
        got = None
    except InputError as exc:
        got = exc.messages
    everyone = COMM.allgather(got)
    assert expected is not None and all(g == expected for g in everyone)
