"""What the distributed set-up's MPI tests share: a job from a base table and a run of it."""

from pdem.config import build_job
from pdem.run.simulation import Simulation

LOADED = {"loading": {"test": "compression", "platens": "fixed", "strain_rate": 20.0},
          "material": {"strength_spread": 0.2}}


def job_of(specimen: dict, source: str, **sections):
    """A compression job on ``specimen`` (fixed platens, strength spread 0.2) with ``sections``
    merged in (a table updates the section's keys, anything else replaces the entry)."""
    data = {"specimen": dict(specimen), **{k: dict(v) for k, v in LOADED.items()}}
    for key, value in sections.items():
        data.setdefault(key, {}).update(value) if isinstance(value, dict) else data.__setitem__(key, value)
    return build_job(data, source=source)


def run(j, comm, steps):
    """``steps`` steps of job ``j`` on ``comm``, a history sample every 50."""
    sim = Simulation(j, comm=comm)
    for _ in range(steps):
        sim.step()
        if sim.step_count % 50 == 0:
            sim.sampled(sim.sample())
    return sim
