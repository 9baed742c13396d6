"""The tiled set-up on one rank (pdem/run/setup.py): a specimen like the whole generator's,
the checks `pdem validate` makes on the specimen a run builds, and the job files it refuses."""

import numpy as np
import pytest

from pdem.config import build_job
from pdem.errors import InputError
from pdem.run.simulation import Simulation
from pdem.run.validate import check_model


def job(**spec):
    return build_job({"specimen": {"generator": "tiled", "width": 0.2, "height": 0.3, "n_blocks": 3000, **spec}},
                     source="setup")


def test_tiled_specimen_fills_the_rectangle_like_the_whole_one():
    tiled = Simulation(job()).model
    whole = Simulation(job(generator="whole")).model
    b, f = tiled.blocks, tiled.ifaces
    assert b.n_owned == 3000 and np.array_equal(b.block_id, np.arange(3000))
    assert np.array_equal(f.interface_id, np.arange(f.n))
    assert b.area.sum() == pytest.approx(0.2 * 0.3, rel=1e-12)
    assert tiled.mean_size == pytest.approx(whole.mean_size, rel=1e-12)
    # the same kind of cells: interfaces per block and the spread of the block areas
    assert f.n / b.n == pytest.approx(whole.ifaces.n / whole.blocks.n, rel=0.02)
    assert np.std(b.area) / np.mean(b.area) == pytest.approx(
        np.std(whole.blocks.area) / np.mean(whole.blocks.area), rel=0.1)
    assert tiled.dt_critical == pytest.approx(whole.dt_critical, rel=0.3)
    assert not np.array_equal(b.position, whole.blocks.position)


def test_validate_checks_the_specimen_the_run_builds():
    j = job()
    assert check_model(j, ranks=2).model.dt_critical == Simulation(j).model.dt_critical


def test_a_too_large_time_step_is_refused_on_the_tiled_specimen():
    j = build_job({"specimen": {"generator": "tiled", "n_blocks": 400}, "solver": {"time_step": 1e-3}},
                  source="big-dt.toml")
    with pytest.raises(InputError, match=r"big-dt.toml: \[solver\] time_step = 0.001: above the stable limit"):
        Simulation(j)


@pytest.mark.parametrize("spec, out, what", [
    ({"tessellation": "delaunay-dual"}, {}, "tessellation = 'delaunay-dual'"),
    ({"outline": "disc"}, {}, "outline = 'disc'"),
    ({}, {"cmod_points": [[0.05, 0.0], [0.06, 0.0]]}, "output.cmod_points"),
])
def test_tiled_set_up_refuses_what_it_does_not_build(spec, out, what):
    with pytest.raises(InputError) as exc:
        build_job({"specimen": {"generator": "tiled", **spec}, "output": out}, source="t.toml")
    assert "[specimen] generator = 'tiled'" in str(exc.value) and what in str(exc.value)
