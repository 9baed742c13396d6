"""What the output of a run reads of it: a `Snapshot`, handed to the writers.

The run (`pdem.run.simulation.Simulation.snapshot`) makes one for each frame, flush and
checkpoint; `pdem.io.results` and `pdem.io.checkpoint` read it and nothing else of the run.
Its arrays are the run's own (no copies): a snapshot is read at once, while the run waits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..parallel import comm as mpi


@dataclass(frozen=True)
class Snapshot:
    """The run at one step, as the writers read it.

    comm : the communicator (None: one rank); job : the `pdem.config.Job`; model : the
    `pdem.state.model.Model` (this rank's blocks, owned first, and interfaces); contacts :
    the candidate pairs (`pdem.state.arrays.Contacts`); n_global : blocks in all;
    step : steps taken; springs_per_interface : N; history : {column: list of values};
    history_fields : the history's columns in order; events : this rank's
    `pdem.state.events.EventBuffer`; event_log : where the events stand in
    checkpoint-events.bin (`pdem.io.events.EventLog`, updated by a checkpoint); scalars :
    the run's checkpointed scalars (`Simulation.scalars`)."""

    comm: object
    job: object
    model: object
    contacts: object
    n_global: int
    step: int
    springs_per_interface: int
    history: dict
    history_fields: tuple
    events: object
    event_log: object
    scalars: dict

    @property
    def rank(self) -> int:
        return mpi.rank(self.comm)

    @property
    def size(self) -> int:
        return mpi.size(self.comm)

    @property
    def canonical(self) -> np.ndarray:
        """Mask of the interfaces this rank accounts for (block A owned here)."""
        return self.model.ifaces.ia < self.model.blocks.n_owned
