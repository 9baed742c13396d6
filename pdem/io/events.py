"""checkpoint-events.bin: the crack events up to the last checkpoint, beside checkpoint.h5.

The events of a run go to results.h5, which is complete only when the run ends (it is
written as ``results.h5.part``, and a kill leaves no readable copy of it). So that a run
killed outright still resumes with every event, each checkpoint write first appends the
events recorded since the previous one to this file, and checkpoint.h5 holds only their
count (attribute ``events_count``) and one SHA-256 per appended batch (``/events/batch_end``,
``/events/batch_sha256``). The file only grows; its first ``events_count`` rows are those
of the checkpoint, and rows past them (of a later, interrupted write) are cut off when the
run goes on. A restart checks those rows against the batches' digests (every rank a
near-equal share of whole batches, read in pieces) and every rank keeps a near-equal slab
of them (`read`), from which the run's events continue (and so results.h5's).

Layout: `MAGIC` (16 bytes), then rows of `RECORD` (the fields of `pdem.fields.EVENT_FIELDS`,
little-endian, packed: 50 bytes per event), in the canonical order of results.h5's events
(by step, interface, kind, spring).

A run that writes its first checkpoint into a folder starts the folder's file anew (from
the events it restored, if it was restarted from another folder's checkpoint), written as
``checkpoint-events.bin.part`` and renamed; later checkpoints append to it. Rank 0 does all
writing: `append` is collective; the new events are sorted across the ranks
(`pdem.parallel.sort.sort_rows`, each rank then holding a contiguous slab of the batch in
canonical order) and stream to rank 0 in rank order as NumPy pieces of at most 64 MiB,
which rank 0 digests and writes one by one, so no rank holds the batch. One rank writes
because the batch's digest is one SHA-256 over its bytes in order, which only a rank that
sees them all can compute; the rows it sees it writes at once.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..fields import EVENT_ORDER, EVENT_RECORD
from ..parallel import comm as mpi
from ..parallel.rows import even_bounds, pieces_to_root
from ..parallel.sort import lex_order, sort_rows
from .outdir import EVENTS, part_name, remove_quietly

MAGIC = b"pdem-events-v1\n\0"
RECORD = EVENT_RECORD  # one event, little-endian and packed (50 bytes)
COPY_ROWS = 1 << 20  # rows per read when a file is copied or checked


@dataclass
class EventLog:
    """Where a run's events stand in its checkpoint-events.bin (the same on every rank,
    but ``logged``, a row index into this rank's own `state.events.EventBuffer`)."""

    path: str | None = None  # the file that holds the run's first `rows` events
    rows: int = 0
    batch_end: list = field(default_factory=list)  # row count after each appended batch
    batch_sha256: list = field(default_factory=list)  # bytes(32) per batch
    logged: int = 0  # rows of this rank's buffer (snap.events) already in the file


def log_path(checkpoint_path: str) -> str:
    return os.path.join(os.path.dirname(os.path.abspath(checkpoint_path)), EVENTS)


def canonical(rows: np.ndarray) -> np.ndarray:
    """Rows in results.h5's order: step, interface, kind, spring (`fields.EVENT_ORDER`)."""
    return rows[lex_order(rows, EVENT_ORDER)]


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


def append(comm, events, log: EventLog, path: str):
    """Append the events recorded since the last call (every rank's, from row ``log.logged``
    of its `state.events.EventBuffer` ``events``) to the file ``path`` and update ``log``
    (collective). The new rows are sorted across the ranks (`parallel.sort.sort_rows`) and
    stream to rank 0 in rank order, which is their canonical order; rank 0 digests and writes
    them piece by piece. An OSError (disk full) on rank 0 cuts the file back to what it held
    and is raised there; the other ranks raise one naming the file too."""
    mine, _, n_new = sort_rows(comm, np.ascontiguousarray(events.rows(log.logged)), EVENT_ORDER)
    log.logged = len(events)
    failed = None
    digest = hashlib.sha256()
    root = mpi.rank(comm) == 0
    size = len(MAGIC) + log.rows * RECORD.itemsize
    fh = None
    started = False
    if root:
        try:
            _start_file(log, path)
            started = True
            fh = open(path, "r+b") if n_new else None
        except OSError as exc:
            failed = (exc.errno or 0, exc.strerror or str(exc))
    # every rank's rows arrive on rank 0 even after a failure there (the others are sending)
    for at, piece in pieces_to_root(comm, mine):
        data = piece.tobytes()
        digest.update(data)
        if fh is not None and failed is None:
            try:
                fh.seek(size + at * RECORD.itemsize)
                fh.write(data)
            except OSError as exc:
                failed = (exc.errno or 0, exc.strerror or str(exc))
    if fh is not None:
        try:
            if failed is None:
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:
            failed = (exc.errno or 0, exc.strerror or str(exc))
        finally:
            try:
                fh.close()
            except OSError as exc:
                failed = failed or (exc.errno or 0, exc.strerror or str(exc))
    if failed and started:
        try:
            os.truncate(path, size)
        except OSError:
            pass
    failed = mpi.bcast(comm, failed)
    if failed:
        raise OSError(failed[0], failed[1], path)
    digest = mpi.bcast(comm, digest.digest() if root else b"")
    log.path = path
    if n_new:
        log.rows += n_new
        log.batch_end.append(log.rows)
        log.batch_sha256.append(digest)


def slab(count: int, rank: int = 0, size: int = 1) -> tuple:
    """(first, end) of rank ``rank``'s share of ``count`` events (near-equal contiguous ranges)."""
    b = even_bounds(count, size)
    return int(b[rank]), int(b[rank + 1])


def read(path: str, count: int, batch_end, batch_sha256, checkpoint: str, rank: int = 0,
         size: int = 1) -> np.ndarray:
    """Rank ``rank``'s share (`slab`, of ``size`` ranks; by default all) of the first
    ``count`` rows of the events file ``path``, after checking this rank's share of the
    batches (a near-equal number of whole batches each, read in pieces of `COPY_ROWS` rows)
    against their digests; `InputError` (one line, the same on every rank for a missing or
    short file) if the file is missing, short or does not match. Reads no more than its
    batches and its slab, and holds no more than its slab and one piece."""
    if count == 0:
        return np.zeros(0, dtype=RECORD)
    width = RECORD.itemsize
    try:
        with open(path, "rb") as fh:
            if fh.read(len(MAGIC)) != MAGIC:
                raise InputError(f"{path}: not a pdem events file (it holds the crack events of {checkpoint})")
            have = (os.fstat(fh.fileno()).st_size - len(MAGIC)) // width
            if have < count:
                raise InputError(f"{path}: {have} crack events, {checkpoint} needs {count} (truncated?)")
            ends = [int(e) for e in batch_end]
            first, last = slab(len(ends), rank, size)
            for end, digest, start in zip(ends[first:last], batch_sha256[first:last], ([0] + ends)[first:last]):
                h = hashlib.sha256()
                fh.seek(len(MAGIC) + start * width)
                for at in range(start, end, COPY_ROWS):
                    h.update(fh.read(min(COPY_ROWS, end - at) * width))
                if h.digest() != bytes(digest):
                    raise InputError(f"{path}: corrupted events file (events {start} to {end - 1} do not match the "
                                     f"sha256 {checkpoint} holds for them)")
            lo, hi = slab(count, rank, size)
            fh.seek(len(MAGIC) + lo * width)
            data = np.fromfile(fh, dtype=RECORD, count=hi - lo)
    except FileNotFoundError:
        raise InputError(f"{path}: missing; it holds the {count} crack events up to {checkpoint} "
                         "(copy it beside the checkpoint)") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot be read ({exc.strerror})") from None
    return data
