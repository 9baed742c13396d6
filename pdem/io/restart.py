"""A restart from checkpoint.h5 on any rank count, each rank reading a slab (collective).

`load_checkpoint` does what a restart needs before the first step, with no O(N) message
and no specimen built again:

1. every rank reads the header (attributes and small datasets, `checkpoint.read_header`),
   then the rows of its share of whole chunks (`rows.chunk_bounds`: blocks with their
   vertices and contacts, interfaces) and checks each chunk's digest;
2. the strips of the new rank count are cut and every row goes to the rank that owns it
   now (`pdem.parallel.placement.place_rows`: distributed cuts, NumPy ``Alltoallv``);
3. the model is made from those rows and the specimen's constants the checkpoint stored
   (`model.restored_model`): the time step, damping and platen speed follow the job (the
   `Simulation` checks the time step against the stored stable limit);
4. every rank checks its share of the batches of checkpoint-events.bin against their
   digests and reads its slab of the crack events up to the checkpoint
   (`events.read`).

A problem found on any rank (a corrupted chunk, an unreadable file, strips narrower than
the halo) is raised on every rank as the same one-line `InputError`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from ..parallel.placement import place_rows
from ..errors import InputError
from ..state.gauges import CmodGauge
from ..state.groups import GroupInfo
from ..state.model import Model, restored_model
from ..parallel import comm as mpi
from ..parallel.rows import chunk_bounds
from . import events as event_log
from .checkpoint import READ_ERRORS, check_compatible, read_header, read_slab


@dataclass
class Restored:
    """What a `Simulation` continues from: this rank's part of a checkpoint."""

    path: str
    attrs: dict
    history: dict
    model: Model  # its blocks (owned, then ghosts) and interfaces are this rank's
    contacts: tuple  # (key, amax, fnmax, ut) of the touching pairs of this rank's blocks, by key
    n_blocks: int
    axis: int
    cuts: np.ndarray
    halo: float
    events: np.ndarray  # this rank's slab of the crack events up to the checkpoint (`events.RECORD` rows)
    log: event_log.EventLog = field(default_factory=event_log.EventLog)


def _agreed(comm, fn):
    """``fn()`` on every rank; an error on any is raised on all, as the first rank's line."""
    return mpi.agreed(comm, fn, READ_ERRORS, lambda exc: f"not a readable checkpoint ({type(exc).__name__}: {exc})")


def _groups(job, attrs: dict, path: str) -> tuple:
    """The GroupInfo of the job's [[groups]], with the block count and mass of the checkpoint's."""
    saved = json.loads(attrs["groups"])
    names = [g.name for g in job.groups]
    if names != [g[0] for g in saved] or [g.kind for g in job.groups] != [g[1] for g in saved]:
        raise InputError(f"{path}: the job's [[groups]] ({', '.join(names) or 'none'}) differ from the checkpoint's "
                         f"({', '.join(g[0] for g in saved) or 'none'}); a restart continues the same specimen")
    out = []
    for g, (_, _, count, mass) in zip(job.groups, saved):
        velocity = tuple(float(v) for v in g.velocity) if g.kind == "velocity" else (0.0, 0.0)
        force = tuple(float(v) for v in g.force) if g.kind == "force" else (0.0, 0.0)
        out.append(GroupInfo(g.name, g.kind, int(count), float(mass), velocity, force))
    return tuple(out)


def _cmod_gauge(job, attrs: dict, path: str):
    """The CMOD gauge the checkpoint's run measured with (`gauges.CmodGauge`), when the job has
    one: the gauge is the specimen's (chosen from the assembly), so the job's points must be
    those it was set up with."""
    if not job.output.cmod_points:
        return None
    saved = json.loads(attrs["cmod_gauge"]) if attrs.get("cmod_gauge") else None
    points = np.array(job.output.cmod_points, dtype=float)
    if saved is None or points.tolist() != saved["points"]:
        raise InputError(f"{path}: the job's [output] cmod_points = {points.tolist()} differ from the checkpoint's "
                         f"gauge ({saved['points'] if saved else 'none'}); a restart keeps the gauge it was run with")
    return CmodGauge(tuple(int(g) for g in saved["block_id"]), np.array(saved["points"], dtype=float),
                     np.array(saved["offset"], dtype=float))


def load_checkpoint(path: str, comm, job) -> Restored:
    """This rank's part of the checkpoint ``path`` for a run of ``job`` on ``comm``
    (collective; see the module's docstring)."""
    import h5py
    comm = mpi.normalise(comm)
    rank, size = mpi.rank(comm), mpi.size(comm)
    head = _agreed(comm, lambda: read_header(path))
    check_compatible(head, job, path)
    a = head["attrs"]
    missing = [key for key in ("step_count", "time", "peak_stress", "strain_at_peak", "step_at_peak", "e0",
                               "e0_set", "next_frame_strain", "framed_first_crack", "framed_peak_step",
                               "control_speed") if key not in a]
    if missing:
        raise InputError(f"checkpoint: no {', '.join(missing)} (not a checkpoint of this pdem)")
    groups = _groups(job, a, path)
    n, k, chunk = int(a["n_blocks"]), int(a["n_interfaces"]), int(a["chunk_rows"])
    bb, fb = chunk_bounds(n, chunk, size), chunk_bounds(k, chunk, size)
    lo, hi = int(bb[rank]), int(bb[rank + 1])

    def read():
        with h5py.File(path, "r") as h5:
            return read_slab(h5, head, lo, hi, int(fb[rank]), int(fb[rank + 1]), path)
    rows = dict(zip(("blocks", "xy", "ifaces", "contacts"), _agreed(comm, read)))
    b, f, history, axis, cuts, halo = place_rows(comm, job, bb, rows, a["bounds"], float(a["mean_size"]))
    return _finish(path, job, comm, head, b, f, history, groups, axis, cuts, halo)


def _finish(path, job, comm, head, b, f, history, groups, axis, cuts, halo) -> Restored:
    """The model of this rank's rows, and its slab of the crack events up to the checkpoint."""
    a = head["attrs"]
    rank = mpi.rank(comm)
    model = restored_model(job, b, f, a["bounds"], float(a["mean_size"]), float(a["dt_critical"]), groups,
                           _cmod_gauge(job, a, path))
    model.platens.level[:] = head["platens"]["level"]
    model.platens.velocity[:] = head["platens"]["velocity"]

    # the crack events up to the checkpoint: every rank checks its share of the batches and
    # holds its slab of the rows (already in the file: logged)
    ev = head["events"]
    count = int(a["events_count"])
    source = event_log.log_path(path)
    events = _agreed(comm, lambda: event_log.read(source, count, ev["batch_end"], ev["batch_sha256"], path, rank,
                                                  mpi.size(comm)))
    log = event_log.EventLog(path=source, rows=count, batch_end=[int(e) for e in ev["batch_end"]],
                             batch_sha256=[bytes(d) for d in ev["batch_sha256"]], logged=len(events))
    return Restored(path, a, head["history"], model, history, int(a["n_blocks"]), axis, cuts, halo, events, log)
