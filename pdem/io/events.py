"""checkpoint-events.bin: the crack events up to the last checkpoint, beside checkpoint.h5.

The events of a run go to results.h5, which is complete only when the run ends (it is
written as ``results.h5.part``, and a kill leaves no readable copy of it). So that a run
killed outright still resumes with every event, each checkpoint write first appends the
events recorded since the previous one to this file, and checkpoint.h5 holds only their
count (attribute ``events_count``) and one SHA-256 per appended batch (``/events/batch_end``,
``/events/batch_sha256``). The file only grows; its first ``events_count`` rows are those
of the checkpoint, and rows past them (of a later, interrupted write) are cut off when the
run goes on. A restart reads those rows on rank 0, checks them against the batches'
digests, and continues the run's events from them (and so results.h5's).

Layout: `MAGIC` (16 bytes), then rows of `RECORD` (the fields of `pdem.fields.EVENT_FIELDS`,
little-endian, packed: 50 bytes per event), in the canonical order of results.h5's events
(by step, interface, kind, spring).

A run that writes its first checkpoint into a folder starts the folder's file anew (from
the events it restored, if it was restarted from another folder's checkpoint), written as
``checkpoint-events.bin.part`` and renamed; later checkpoints append to it. Rank 0 does all
file work; `append` is collective (the new events travel to rank 0 as NumPy pieces).
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..fields import EVENT_KEYS, EVENT_TYPES
from ..parallel import comm as mpi
from ..parallel.rows import gather_rows
from .outdir import EVENTS, part_name, remove_quietly

MAGIC = b"pdem-events-v1\n\0"
RECORD = np.dtype([(k, np.dtype(EVENT_TYPES[k]).newbyteorder("<")) for k in EVENT_KEYS])
COPY_ROWS = 1 << 20  # rows per read when a file is copied or checked


@dataclass
class EventLog:
    """Where a run's events stand in its checkpoint-events.bin (the same on every rank,
    but ``logged``, an index into this rank's own event lists)."""

    path: str | None = None  # the file that holds the run's first `rows` events
    rows: int = 0
    batch_end: list = field(default_factory=list)  # row count after each appended batch
    batch_sha256: list = field(default_factory=list)  # bytes(32) per batch
    logged: int = 0  # events of this rank's lists (sim.events) already in the file


def log_path(checkpoint_path: str) -> str:
    return os.path.join(os.path.dirname(os.path.abspath(checkpoint_path)), EVENTS)


def new_rows(events: dict, start: int) -> np.ndarray:
    """This rank's events from index ``start`` of its lists, as `RECORD` rows."""
    n = len(events["step"])
    out = np.empty(n - start, dtype=RECORD)
    for k in EVENT_KEYS:
        out[k] = np.asarray(events[k][start:n], dtype=EVENT_TYPES[k])
    return out


def canonical(rows: np.ndarray) -> np.ndarray:
    """Rows in results.h5's order: step, interface, kind, spring (`driver.gather.gathered_events`)."""
    return rows[np.lexsort((rows["spring"], rows["kind"], rows["interface"], rows["step"]))]


def _same(a: str | None, b: str) -> bool:
    try:
        return a is not None and os.path.samefile(a, b)
    except OSError:
        return False


def _start_file(log: EventLog, path: str):
    """Rank 0: ``path`` holding the run's first ``log.rows`` events (copied from
    ``log.path``, or cut to them if it is that file), ready to be appended to."""
    size = len(MAGIC) + log.rows * RECORD.itemsize
    if _same(log.path, path):
        os.truncate(path, size)
        return
    tmp = part_name(path)
    try:
        with open(tmp, "wb") as out:
            out.write(MAGIC)
            if log.rows:
                with open(log.path, "rb") as src:
                    src.seek(len(MAGIC))
                    left = log.rows * RECORD.itemsize
                    while left:
                        piece = src.read(min(left, COPY_ROWS * RECORD.itemsize))
                        if not piece:
                            raise OSError(f"{log.path}: shorter than its {log.rows} events")
                        out.write(piece)
                        left -= len(piece)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, path)
    except BaseException:
        remove_quietly(tmp)
        raise


def append(comm, events: dict, log: EventLog, path: str):
    """Append the events recorded since the last call (every rank's) to the file ``path``
    and update ``log`` (collective). An OSError (disk full) on rank 0 cuts the file back
    to what it held and is raised there; the other ranks raise one naming the file too."""
    rows = gather_rows(comm, new_rows(events, log.logged))
    log.logged = len(events["step"])
    failed = None
    digest = b""
    if mpi.rank(comm) == 0:
        rows = canonical(rows)
        digest = hashlib.sha256(rows.tobytes()).digest()
        size = len(MAGIC) + log.rows * RECORD.itemsize
        started = False
        try:
            _start_file(log, path)
            started = True
            if len(rows):
                with open(path, "r+b") as fh:
                    fh.seek(size)
                    fh.write(rows.tobytes())
                    fh.flush()
                    os.fsync(fh.fileno())
        except OSError as exc:
            failed = (exc.errno or 0, exc.strerror or str(exc))
            try:
                if started:
                    os.truncate(path, size)
            except OSError:
                pass
    failed = mpi.bcast(comm, failed)
    if failed:
        raise OSError(failed[0], failed[1], path)
    n_new = mpi.bcast(comm, len(rows) if rows is not None else 0)
    digest = mpi.bcast(comm, digest)
    log.path = path
    if n_new:
        log.rows += n_new
        log.batch_end.append(log.rows)
        log.batch_sha256.append(digest)


def read(path: str, count: int, batch_end, batch_sha256, checkpoint: str) -> np.ndarray:
    """The first ``count`` rows of the events file ``path``, each batch checked against its
    digest; `InputError` (one line) if the file is missing, short or does not match."""
    if count == 0:
        return np.zeros(0, dtype=RECORD)
    try:
        with open(path, "rb") as fh:
            if fh.read(len(MAGIC)) != MAGIC:
                raise InputError(f"{path}: not a pdem events file (it holds the crack events of {checkpoint})")
            data = np.fromfile(fh, dtype=RECORD, count=count)
    except FileNotFoundError:
        raise InputError(f"{path}: missing; it holds the {count} crack events up to {checkpoint} "
                         "(copy it beside the checkpoint)") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot be read ({exc.strerror})") from None
    if len(data) < count:
        raise InputError(f"{path}: {len(data)} crack events, {checkpoint} needs {count} (truncated?)")
    start = 0
    for end, digest in zip(batch_end, batch_sha256):
        if hashlib.sha256(data[start:end].tobytes()).digest() != bytes(digest):
            raise InputError(f"{path}: corrupted events file (events {start} to {end - 1} do not match the "
                             f"sha256 {checkpoint} holds for them)")
        start = end
    return data
