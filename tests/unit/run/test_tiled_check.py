"""`pdem validate` of a tiled specimen, a batch of tiles at a time (pdem/run/tiled_check.py):
the figures and the errors of the whole build (`validate.check_model`), whatever the batch."""

import pytest

from pdem import api
from pdem.config import build_job
from pdem.run.tiled_check import batch_tiles, check_tiled
from pdem.errors import InputError
from pdem.specimen.tiles import TileGrid
from pdem.run.validate import check_model, figures


def job(**sections):
    data = {"specimen": {"generator": "tiled", "width": 0.2, "height": 0.1, "n_blocks": 4000},
            "loading": {"test": "compression", "platens": "fixed"}, "material": {"strength_spread": 0.2}}
    for key, value in sections.items():
        data.setdefault(key, {}).update(value) if isinstance(value, dict) else data.__setitem__(key, value)
    return build_job(data, source="t.toml")


def whole_error(j, ranks=1):
    with pytest.raises(InputError) as exc:
        check_model(j, ranks=ranks)
    return exc.value.messages


@pytest.mark.parametrize("sections", [
    {},
    {"specimen": {"width": 0.1, "height": 0.25, "n_blocks": 3000, "seeding": "uniform"},
     "contact": {"friction_model": "spring"}, "solver": {"damping": "local"}},
    {"loading": {"test": "none"},
     "material": {"interface_law": "softening", "fracture_energy": 100.0, "shear_fracture_energy": 200.0}},
])
def test_streamed_figures_are_those_of_the_whole_build(sections):
    j = job(**sections)
    whole = figures(check_model(j))
    for k in (None, 1, 2, 5):
        assert check_tiled(j, batch=k) == whole, k
    assert api.validate(j) == whole


def test_the_default_batch_is_whole_columns_of_tiles():
    grid = TileGrid(1.0, 1.0, 10 ** 7, 0, 1)
    k = batch_tiles(grid)
    assert k % grid.ny == 0 and k * grid.n / grid.n_tiles <= 1 << 17
    assert batch_tiles(TileGrid(1.0, 1.0, 10 ** 7, 0, 1), 1000) == 1


@pytest.mark.parametrize("sections, ranks", [
    ({"solver": {"time_step": 1e-3}}, 1),
    ({}, 1000),
    ({"groups": [{"name": "a", "region": [0.0, 0.0, 0.05, 0.05], "fixed": True},
                 {"name": "b", "near": [0.05, 0.05], "count": 4, "fixed": True}]}, 1),
    ({"groups": [{"name": "a", "near": [0.1, 0.05], "count": 4, "fixed": True},
                 {"name": "b", "region": [0.09, 0.04, 0.11, 0.06], "fixed": True}]}, 1),
    ({"groups": [{"name": "a", "region": [0.0, 0.0, 0.05, 0.05], "fixed": True},
                 {"name": "b", "region": [0.04, 0.0, 0.1, 0.1], "fixed": True}]}, 1),
    ({"groups": [{"name": "a", "near": [0.1, 0.05], "count": 4, "fixed": True},
                 {"name": "b", "near": [0.1, 0.05], "count": 2, "fixed": True}]}, 1),
    ({"groups": [{"name": "a", "region": [0.3, 0.0, 0.4, 0.1], "fixed": True}]}, 1),
    ({"material": {"interface_law": "softening", "fracture_energy": 1e-9, "shear_fracture_energy": 200.0}}, 1),
    ({"loading": {"control": "lateral", "lateral_band": 1e-4}}, 1),
])
def test_streamed_errors_are_those_of_the_whole_build(sections, ranks):
    j = job(**sections)
    expected = whole_error(j, ranks)
    for k in (None, 3):
        with pytest.raises(InputError) as exc:
            check_tiled(j, ranks=ranks, batch=k)
        assert exc.value.messages == expected


def test_groups_that_pass_give_the_figures_of_the_whole_build():
    j = job(groups=[{"name": "a", "near": [0.1, 0.05], "count": 4, "fixed": True},
                    {"name": "b", "region": [0.0, 0.0, 0.02, 0.1], "fixed": True}])
    assert check_tiled(j, batch=2) == figures(check_model(j))


def test_a_vertex_near_the_face_tolerance_builds_once_more_with_the_exact_one(monkeypatch):
    import pdem.run.tiled_check as tc
    scan, first, tolerances = tc._scan_batch, tc._first_tolerance, []

    def near_tolerance(job, grid, tiles, band, tol, s, start):
        scan(job, grid, tiles, band, tol, s, start)
        tolerances.append(tol)
        if len(set(tolerances)) == 1:
            s.gap = 0.0  # as if a vertex lay at the estimated tolerance
    monkeypatch.setattr(tc, "_scan_batch", near_tolerance)
    monkeypatch.setattr(tc, "_first_tolerance", lambda w, h, n: first(w, h, n) * (1.0 + 1e-9))
    j = job()
    assert check_tiled(j, batch=3) == figures(check_model(j))
    assert len(set(tolerances)) == 2 and tolerances[-1] == 1e-7 * figures(check_model(j)).mean_size


def test_the_figures_are_the_time_step_of_the_run(tmp_path):
    j = job(solver={"max_steps": 20}, specimen={"n_blocks": 1500})
    s = api.run(j, out_dir=str(tmp_path / "run"), overwrite=True).summary
    f = check_tiled(j, batch=1)
    assert (s["time_step_s"], s["critical_time_step_s"], s["n_blocks"], s["n_interfaces"]) == \
        (f.dt, f.dt_critical, f.n_blocks, f.n_interfaces)
