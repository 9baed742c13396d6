"""The bytes a run keeps per block (`Simulation.memory`): the budget of 1,024 B per block.

The fields that only some jobs use (the per-interface strength factors of a strength spread,
the yield mask and plastic state of the yield and softening laws, the tangential-spring
displacements of contact.friction_model = 'spring') are zero-width under the defaults
(pdem/fields.py, `FeatureDim`); while they were allocated for every job, the budget had been
raised to 1,088 B (1,054 B at this specimen).

The figures themselves are measured by `scaling/` at 10^4 to 10^6 blocks; this test keeps
the budget from creeping back: an array added per block or per interface shows here."""

import numpy as np

from pdem.config import default_job
from pdem.run.simulation import Simulation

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
    assert sum(per_block.values()) <= 1024.0, per_block
    # every interface array, and the per-interface work arrays, counted
    f = sim.model.ifaces
    assert parts["interfaces"] == sum(v.nbytes for v in vars(f).values() if isinstance(v, np.ndarray))
    assert parts["work"] >= sim.local.pair_force.nbytes + sim.local.pair_ta.nbytes + sim.local.pair_tb.nbytes


def test_tallies_exist_only_after_a_step_that_filled_them():
    sim = _sim()
    sim.step(tally=True)
    mem = sim.memory()
    no, k = sim.model.blocks.n_owned, sim.model.ifaces.n
    assert mem["tallies"] == 8 * (k + 2 * no + no + 4 * no)
    sim.step(tally=False)
    assert sim.memory()["tallies"] == 0
