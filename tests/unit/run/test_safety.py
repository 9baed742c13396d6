"""Numerical safety: a run that goes wrong stops at once with the offending blocks named."""

import numpy as np
import pytest

from pdem.config import default_job
from pdem.errors import SimulationError
from pdem.run.simulation import Simulation

SMALL = ["specimen.n_blocks=60", "specimen.width=0.05", "specimen.height=0.1", "solver.max_steps=400"]


def make():
    sim = Simulation(default_job(SMALL))
    for _ in range(5):
        sim.step()
    return sim


def test_non_finite_state_names_the_block():
    sim = make()
    b = sim.model.blocks
    i = 7
    b.velocity[i, 0] = np.nan
    with pytest.raises(SimulationError, match=rf"block\(s\) {int(b.block_id[i])} is no longer finite"):
        sim.step()


def test_block_leaving_the_domain_names_it():
    sim = make()
    b = sim.model.blocks
    i = 11
    b.position[i] += (10.0, 0.0)  # 100 specimen heights to the side
    b.velocity[i] = 0.0
    with pytest.raises(SimulationError, match=rf"block\(s\) {int(b.block_id[i])} at .* left the domain"):
        for _ in range(3):  # detected at the rebuild the move triggers
            sim.step()


def test_domain_margin_is_respected():
    sim = Simulation(default_job(SMALL + ["solver.domain_margin=0.5"]))
    x0, y0, x1, y1 = sim.model.asm.bounds
    h = max(x1 - x0, y1 - y0)
    assert np.allclose(sim.domain, [x0 - 0.5 * h, y0 - 0.5 * h, x1 + 0.5 * h, y1 + 0.5 * h])
    sim.check_domain()  # the specimen itself is inside


def test_runaway_kinetic_energy_names_the_fastest_block():
    sim = make()
    b = sim.model.blocks
    i = 3
    b.velocity[i] = (30.0, 0.0)
    with pytest.raises(SimulationError, match=rf"runs away .*fastest block {int(b.block_id[i])}"):
        sim.sampled(dict(sim.sample(), step=500))
