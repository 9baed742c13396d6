"""material.strength_spread: per-interface Weibull strengths from a counter-based hash."""

import numpy as np
import pytest

from pdem.config import default_job
from pdem.state.model import build_model
from pdem.specimen.strength import strength_factors, uniform

SMALL = ("specimen.n_blocks=80", "specimen.width=0.05", "specimen.height=0.1")


def test_the_draw_depends_on_the_seed_and_the_id_only():
    ids = np.arange(1000)
    a = uniform(7, ids)
    np.testing.assert_array_equal(uniform(7, ids[::-1]), a[::-1])  # any order, any subset (any rank)
    np.testing.assert_array_equal(uniform(7, ids[500:]), a[500:])
    assert not np.array_equal(uniform(8, ids), a)
    assert np.all((a > 0) & (a < 1))


@pytest.mark.parametrize("cv", [0.05, 0.2, 0.5])
def test_mean_and_coefficient_of_variation(cv):
    f = strength_factors(3, np.arange(200_000), cv)
    assert f.mean() == pytest.approx(1.0, abs=0.01)
    assert f.std() / f.mean() == pytest.approx(cv, rel=0.02)
    assert np.all(f > 0)


def test_the_model_holds_the_drawn_factors_and_none_without_spread():
    job = default_job(SMALL + ("material.strength_spread=0.2",))
    f = build_model(job).ifaces
    factor = strength_factors(job.specimen.seed, f.interface_id, 0.2)
    np.testing.assert_array_equal(f.strength_factor, factor[:, None])
    # no spread: no per-interface strengths at all (the kernel takes the material's values)
    f0 = build_model(default_job(SMALL)).ifaces
    assert f0.strength_factor.shape == (f0.n, 0) and f0.strength_factor.nbytes == 0
