"""The bytes a run keeps per block (`Simulation.memory`): the budget of 1,088 B per block.

1 KiB until the per-interface strengths and yield mask (interface laws, strength spread) and
the tangential-spring displacements (contact.friction_model) were added: about 30 B per
block over it under the defaults (1,054 B at this specimen), which allocate them although
brittle springs and velocity friction do not need them; allocating them only when used
would bring it back under 1 KiB.

The figures themselves are measured by `scaling/` at 10^4 to 10^6 blocks; this test keeps
the budget from creeping back: an array added per block or per interface shows here."""

import numpy as np

from pdem.config import default_job
from pdem.simulation import Simulation

BLOCKS = 3000


def _sim():
    over = [f"specimen.n_blocks={BLOCKS}", "specimen.width=0.33", "specimen.height=0.66"]
    return Simulation(default_job(over))


def test_a_run_keeps_at_most_its_budget_per_block():
    sim = _sim()
    for _ in range(5):
        sim.step(tally=False)  # as `run` steps between history samples
    parts = sim.memory()
    n = sim.n_global
    per_block = {k: v / n for k, v in parts.items()}
    assert per_block["tallies"] == 0.0
    assert sum(per_block.values()) <= 1088.0, per_block
    # every interface array, and the per-interface work arrays, counted
    f = sim.model.ifaces
    assert parts["interfaces"] == sum(v.nbytes for v in vars(f).values() if isinstance(v, np.ndarray))
    assert parts["work"] >= sim.pair_force.nbytes + sim.pair_ta.nbytes + sim.pair_tb.nbytes


def test_tallies_exist_only_after_a_step_that_filled_them():
    sim = _sim()
    sim.step(tally=True)
    mem = sim.memory()
    no, k = sim.model.blocks.n_owned, sim.model.ifaces.n
    assert mem["tallies"] == 8 * (k + 2 * no + no + 4 * no)
    sim.step(tally=False)
    assert sim.memory()["tallies"] == 0
