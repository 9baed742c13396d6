"""Writing checkpoint.h5 (its layout: `pdem.io.checkpoint`), collectively, from a run's
`pdem.io.snapshot.Snapshot`.

The rows are routed (`pdem.parallel.rows`, NumPy ``Alltoallv``) so that every rank holds whole
chunks of rows in id order, and digests its chunks; then, with h5py built with MPI and several
ranks (``output.writer`` 'auto' or 'mpio'), every rank writes its slabs into the file opened
with the ``mpio`` driver; otherwise (the serial fallback) rank 0 writes its own slabs and then
every other rank's, which arrive in pieces of at most 64 MiB (`pdem.parallel.comm.send_rows`).
Both give the same file. It is written as ``checkpoint.h5.part``, fsync'ed and renamed, so a
kill at any moment leaves the previous checkpoint readable; a write that fails (disk full) on
any rank is agreed by all, removes the ``.part`` file and raises an OSError naming it, and the
previous checkpoint stays; a checkpoint the disk has no room for is refused before it is
started (`_check_space`).

Test hook: with ``PDEM_TEST_PAUSE_IN_CHECKPOINT=<seconds>`` in the environment, rank 0
sleeps that long after ``checkpoint.h5.part`` is complete and before the rename, so a test
can kill the run inside a checkpoint write (tests/cli/test_faults.py). Unset, it costs
nothing.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import re
import time

import numpy as np

from .. import __version__
from ..fields import features_of
from ..kernels.runs import take_runs
from ..parallel import comm as mpi
from ..parallel.rows import (chunk_bounds, exclusive_prefix, gather_rows, pack, piece_router, pieces, range_total,
                             recv_rows, route_each, send_rows, slab_rank)
from . import events as event_log
from .checkpoint import (DIGEST, FORMAT, block_columns, chunk_digests, chunk_rows_for, cmod_json,
                         contact_columns, header_sha256, iface_columns)
from .outdir import part_name, remove_quietly
from .frame_columns import canonical_rows
from .writer_choice import choose_writer


SPACE_MARGIN = 128 << 10  # bytes a checkpoint needs beyond its datasets' and 1/64 of them (HDF5's metadata:


# 40 kB for a 160 kB checkpoint)
_ABANDONED = []  # HDF5 handles of writes that failed: closing them would write again


def _routed(comm, bounds, ids, columns: dict):
    """``columns`` (rows keyed by ``ids``) on the ranks whose range of ``bounds`` holds
    their id, sorted by id (stable: a block's vertices keep their order), each column
    contiguous (`rows.route_each`: a column at a time)."""
    ids = np.asarray(ids, dtype=np.int64)
    if mpi.size(comm) == 1:
        if len(ids) < 2 or np.all(ids[1:] >= ids[:-1]):
            return ids, columns
        order = np.argsort(ids, kind="stable")
        return ids[order], {key: val[order] for key, val in columns.items()}
    got = route_each(comm, slab_rank(bounds, ids), {"_id": ids, **columns})
    order = np.argsort(got["_id"], kind="stable")
    return got.pop("_id")[order], {key: got.pop(key)[order] for key in columns}


class _Taken:
    """A `Router` of the rows ``sel`` of columns, called with the whole columns."""

    def __init__(self, router, sel):
        self.router, self.sel = router, sel

    def __call__(self, column):
        return self.router(column[self.sel])


def _column_table(sink, dss: dict, router, columns: dict, spec: dict, start: int, hashers: list, cut,
                  extra=None):
    """Write ``columns`` (rows of this rank, any order) routed by ``router`` at row ``start``
    of the datasets ``dss``, a column at a time, and add them to the digest of each chunk in
    ``hashers`` as `chunk_sha256` takes it (``cut``: the chunks' row limits in the routed
    rows; ``extra``: (the routed vertices, their limits per chunk), taken after the columns)."""
    for name in sorted(columns):
        a = np.ascontiguousarray(router(columns[name]))
        sink.put({name: dss[name]} if name in dss else {}, {name: a}, {name: spec[name]}, start)
        head = f"{name}:{a.dtype.str}{a.shape[1:]};".encode()
        for j, h in enumerate(hashers):
            h.update(head)
            h.update(a[cut[j]:cut[j + 1]].tobytes())
        del a
    if extra is not None:
        xy, xcut = extra
        for j, h in enumerate(hashers):
            h.update(b"shape_xy;")
            h.update(np.ascontiguousarray(xy[xcut[j]:xcut[j + 1]], dtype=np.float64).tobytes())


def _digests(hashers: list) -> np.ndarray:
    return np.array([np.frombuffer(h.digest(), dtype=np.uint8) for h in hashers], dtype=np.uint8).reshape(-1, 32)


def _owned_blocks(snap, features: dict):
    """This rank's owned blocks (views of the state) and their vertices."""
    b = snap.model.blocks
    no = b.n_owned
    counts = np.diff(b.shape_ptr[:no + 1])
    blocks = {name: np.asarray(getattr(b, name)[:no], dt).reshape((no,) + tr)
              for name, (dt, tr) in block_columns(features).items() if name != "shape_count"}
    blocks["shape_count"] = counts.astype(np.int64)
    return blocks, b.shape_xy[:b.shape_ptr[no]]


def _interface_columns(snap, features: dict) -> dict:
    """Every interface's columns of the checkpoint (views of the state, no copies) and the
    indices of this rank's canonical ones."""
    f = snap.model.ifaces
    nf = len(f.interface_id)
    return ({name: np.asarray(getattr(f, name), dt).reshape((nf,) + tr)
             for name, (dt, tr) in iface_columns(features).items()}, canonical_rows(snap))


def _touching_contacts(snap) -> dict:
    """The history of the touching candidate pairs whose block A is owned here."""
    c = snap.contacts
    own = (c.amax > 0) & (c.ia < snap.model.blocks.n_owned)
    return {"key": c.key[own], "amax": c.amax[own], "fnmax": c.fnmax[own], "ut": c.ut[own]}


def _errno(exc: BaseException) -> int:
    """The system error of a failed write (HDF5 reports it in its message), -1 if unknown."""
    if getattr(exc, "errno", None):
        return int(exc.errno)
    found = re.search(r"errno = (\d+)", str(exc))
    return int(found.group(1)) if found else -1


class _Sink:
    """The open ``.part`` file of a checkpoint: on every rank (mpio) or on rank 0 (serial).
    Every method is collective; a failed write is remembered, later writes are skipped, and
    `finish` makes every rank know it."""

    def __init__(self, comm, part: str, collective: bool):
        import h5py
        self.comm, self.part, self.collective = comm, part, collective
        self.rank = mpi.rank(comm)
        self.io = collective or self.rank == 0
        self.h5 = None
        self.error = 0
        if self.io:
            try:
                self.h5 = (h5py.File(part, "w", driver="mpio", comm=comm) if collective else h5py.File(part, "w"))
            except OSError as exc:
                self.error = _errno(exc)
        if mpi.allreduce_max(comm, np.array([float(self.error != 0)]))[0] > 0:
            self._fail()

    def attrs(self, attrs: dict):
        if self.io and not self.error:
            for key, val in attrs.items():
                self.h5.attrs[key] = val

    def _write(self, ds, start: int, data: np.ndarray):
        if self.error or data.size == 0:
            return
        try:
            ds[start:start + len(data)] = data
        except OSError as exc:
            self.error = _errno(exc)

    def table(self, group: str, columns: dict, spec: dict, start: int, n_total: int):
        """Datasets ``group/<name>`` of ``n_total`` rows; this rank's rows go at ``start``."""
        self.put(self.create(group, spec, n_total), columns, spec, start)

    def create(self, group: str, spec: dict, n_total: int) -> dict:
        """The datasets ``group/<name>`` of ``n_total`` rows (on the ranks with the file open)."""
        dss = {}
        if self.io:
            for name, (dt, tr) in spec.items():
                dss[name] = self.h5.create_dataset(f"{group}/{name}", shape=(n_total,) + tuple(tr), dtype=dt)
        return dss

    def put(self, dss: dict, columns: dict, spec: dict, start: int):
        """This rank's rows ``columns`` at row ``start`` of the datasets ``dss`` (`create`)."""
        if self.collective or mpi.size(self.comm) == 1:
            for name, ds in dss.items():
                self._write(ds, start, np.asarray(columns[name], dtype=spec[name][0]))
            return
        starts = mpi.gather(self.comm, int(start))
        if self.rank != 0:
            send_rows(self.comm, pack(columns))
            return
        for name, ds in dss.items():
            self._write(ds, start, np.asarray(columns[name], dtype=spec[name][0]))
        rowtype = pack({k: np.zeros((0,) + tuple(tr), dtype=dt) for k, (dt, tr) in spec.items()}).dtype
        for q in range(1, self.comm.size):
            for k, piece in recv_rows(self.comm, q, rowtype):
                for name, ds in dss.items():
                    self._write(ds, starts[q] + k, piece[name])

    def root(self, path: str, data):
        """A small dataset that rank 0 writes (every rank creates it in mpio)."""
        data = np.asarray(data)
        if self.io:
            ds = self.h5.create_dataset(path, shape=data.shape, dtype=data.dtype)
            if self.rank == 0:
                self._write(ds, 0, data)

    def _fail(self):
        """After a failed write on some rank: no rank closes the file (HDF5 would write
        again); rank 0 removes it; every rank raises an OSError naming it."""
        code = int(mpi.allreduce_max(self.comm, np.array([float(self.error)]))[0])
        if self.h5 is not None:
            _ABANDONED.append(self.h5)
            self.h5 = None
        if self.rank == 0:
            try:
                os.truncate(self.part, 0)
            except OSError:
                pass
            remove_quietly(self.part)
        mpi.barrier(self.comm)
        raise OSError(code if code > 0 else None, os.strerror(code) if code > 0 else "write failed", self.part)

    def finish(self, path: str):
        """Agree on failure, close, fsync and rename (rank 0) into ``path``."""
        if mpi.allreduce_max(self.comm, np.array([float(self.error != 0)]))[0] > 0:
            self._fail()
        if self.h5 is not None:
            self.h5.close()
            self.h5 = None
        if self.rank == 0:
            fd = os.open(self.part, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            _test_pause()
            os.replace(self.part, path)
        mpi.barrier(self.comm)


def _row_bytes(spec: dict) -> int:
    return sum(np.dtype(dt).itemsize * int(np.prod(tr, dtype=np.int64)) for dt, tr in spec.values())


def _check_space(comm, part: str, need: int):
    """Refuse (an OSError naming ``part``, on every rank) to start a checkpoint that the disk
    cannot hold: a parallel HDF5 file that meets a full disk while it is being closed can
    leave the ranks waiting for each other, so the size is checked first (``need``: the
    datasets' bytes, and `SPACE_MARGIN` and 1/64 more for HDF5's own metadata)."""
    free = None
    if mpi.rank(comm) == 0:
        try:
            st = os.statvfs(os.path.dirname(os.path.abspath(part)))
            free = st.f_bavail * st.f_frsize
        except OSError:
            free = None  # cannot tell: do not refuse
    free = mpi.bcast(comm, free)
    if free is not None and free < need:
        raise OSError(errno.ENOSPC, f"{os.strerror(errno.ENOSPC)} (the checkpoint needs about {need} bytes, "
                      f"{free} are free)", part)


def _test_pause():
    pause = float(os.environ.get("PDEM_TEST_PAUSE_IN_CHECKPOINT") or 0)
    if pause > 0:
        time.sleep(pause)


def write_checkpoint(snap, path: str, writer: str | None = None, chunk_rows: int | None = None):
    """Write the run's state, as the `pdem.io.snapshot.Snapshot` ``snap`` holds it, to ``path``
    (collective). ``writer``: 'auto', 'mpio' or 'serial' (default: the job's ``output.writer``);
    ``chunk_rows``: rows per digest chunk (default `chunk_rows_for` the block count)."""
    comm, rank, size = snap.comm, snap.rank, snap.size
    chunk_rows = chunk_rows or chunk_rows_for(snap.n_global)
    collective = choose_writer(writer or snap.job.output.writer, size) == "mpio"
    features = features_of(snap.job)
    n = snap.n_global
    n_own, n_canon = snap.model.blocks.n_owned, int(np.count_nonzero(snap.canonical))
    n_local_verts = int(snap.model.blocks.shape_ptr[n_own])
    n_local_contacts = len(_touching_contacts(snap)["key"])
    k, n_verts, n_contacts = (int(v) for v in mpi.allreduce_sum(
        comm, np.array([n_canon, n_local_verts, n_local_contacts], dtype=np.int64)))
    bb, fb = chunk_bounds(n, chunk_rows, size), chunk_bounds(k, chunk_rows, size)
    lo, hi, ilo, ihi = (int(v) for v in (bb[rank], bb[rank + 1], fb[rank], fb[rank + 1]))
    n_chunks, k_chunks = -(-n // chunk_rows), -(-k // chunk_rows)
    # the events since the last checkpoint, into checkpoint-events.bin (this file counts them)
    log = snap.event_log
    event_log.append(comm, snap.events, log, event_log.log_path(path))
    part = part_name(path)
    need = (n * _row_bytes(block_columns(features)) + 16 * n_verts + k * _row_bytes(iface_columns(features))
            + n_contacts * _row_bytes(contact_columns(features)) + 32 * (2 * n_chunks + k_chunks)
            + 8 * len(snap.history) * len(snap.history["step"])
            + len(snap.job.to_toml()))
    _check_space(comm, part, need + need // 64 + SPACE_MARGIN)
    sink = _Sink(comm, part, collective)
    starts = np.arange(lo, hi, chunk_rows)
    # one table at a time, each routed so that every rank holds whole chunks of rows in id order,
    # a piece of whole chunks at a time (`pdem.parallel.rows.pieces`)
    blocks, verts = _owned_blocks(snap, features)
    counts = blocks["shape_count"]
    at = exclusive_prefix(comm, range_total(comm, bb, blocks["block_id"], counts))  # this rank's first vertex
    cut = np.append(starts, hi) - lo if hi > lo else np.zeros(1, np.int64)
    hashers = [hashlib.sha256() for _ in range(len(cut) - 1)]
    vcount = []  # the vertices of each of this rank's chunks
    spec = block_columns(features)
    dss = sink.create("blocks", spec, n)
    xy_spec = {"shape_xy": (np.dtype(np.float64), (2,))}
    xy_ds = sink.create("blocks", xy_spec, n_verts)
    lptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)  # the owned blocks' vertices
    for sel, pb, ends in pieces(blocks["block_id"], bb, chunk_rows):
        piece = piece_router(comm, "checkpoint: block", pb, ends, blocks["block_id"][sel])
        p0, p1 = int(pb[rank]) - lo, int(ends[rank]) - lo  # this rank's rows of the piece
        j0 = p0 // chunk_rows  # ... and its chunks
        j1 = j0 if p1 == p0 else -(-p1 // chunk_rows)
        pptr = np.concatenate([[0], np.cumsum(piece(counts[sel]))]).astype(np.int64)  # the piece's vertices
        xy = piece.runs(take_runs(verts, lptr, sel), counts[sel])
        sink.put(xy_ds, {"shape_xy": xy}, xy_spec, at)
        at += len(xy)
        xcut = pptr[cut[j0:j1 + 1] - p0]
        vcount.append(np.diff(xcut))
        _column_table(sink, dss, _Taken(piece, sel), blocks, spec, lo + p0, hashers[j0:j1], cut[j0:j1 + 1] - p0,
                      extra=(xy, xcut))
        del piece, xy, sel, pptr
    dig_b = _digests(hashers)
    vcount = np.concatenate(vcount).astype(np.int64) if hi > lo else np.zeros(0, np.int64)
    del blocks, verts, lptr, counts
    contacts = _touching_contacts(snap)
    contacts = _routed(comm, bb, contacts["key"] // n, contacts)[1]
    order = np.argsort(contacts["key"], kind="stable")
    contacts = {key: np.ascontiguousarray(val[order]) for key, val in contacts.items()}
    sink.table("contacts", contacts, contact_columns(features), exclusive_prefix(comm, len(contacts["key"])),
               n_contacts)
    ccut = np.searchsorted(contacts["key"] // n, np.append(starts, hi)) if hi > lo else np.zeros(1, np.int64)
    dig_c = chunk_digests(lo, hi, chunk_rows, contacts, cut=ccut)
    del contacts
    ifaces, canon = _interface_columns(snap, features)
    icut = np.append(np.arange(ilo, ihi, chunk_rows), ihi) - ilo if ihi > ilo else np.zeros(1, np.int64)
    hashers = [hashlib.sha256() for _ in range(len(icut) - 1)]
    spec = iface_columns(features)
    dss = sink.create("interfaces", spec, k)
    for sel, pb, ends in pieces(ifaces["interface_id"], fb, chunk_rows, take=canon):
        piece = piece_router(comm, "checkpoint: interface", pb, ends, ifaces["interface_id"],
                             sel if canon is None else canon[sel])
        p0, p1 = int(pb[rank]) - ilo, int(ends[rank]) - ilo
        j0 = p0 // chunk_rows
        j1 = j0 if p1 == p0 else -(-p1 // chunk_rows)
        _column_table(sink, dss, piece, ifaces, spec, ilo + p0, hashers[j0:j1], icut[j0:j1 + 1] - p0)
        del piece, sel
    dig_f = _digests(hashers)
    del ifaces, canon
    sink.table("digests", {"blocks": dig_b, "contacts": dig_c}, {"blocks": DIGEST, "contacts": DIGEST},
               lo // chunk_rows, n_chunks)
    sink.table("digests", {"interfaces": dig_f}, {"interfaces": DIGEST}, ilo // chunk_rows, k_chunks)
    # where each chunk's vertices and contacts start (two int64 per chunk of blocks: small)
    per_chunk = pack({"vertex_count": vcount.astype(np.int64), "contact_count": np.diff(ccut).astype(np.int64)})
    per_chunk = mpi.bcast(comm, gather_rows(comm, per_chunk))
    m = snap.model
    attrs = {"format": FORMAT, "pdem_version": __version__, "config": snap.job.to_toml(), "n_ranks": size,
             "writer": "mpio" if collective else "serial", "n_blocks": n, "n_interfaces": k,
             "n_contacts": n_contacts, "n_vertices": n_verts, "chunk_rows": chunk_rows,
             "features": json.dumps(features), "bounds": np.asarray(m.bounds, dtype=np.float64),
             "mean_size": float(m.mean_size), "dt_critical": float(m.dt_critical),
             "groups": json.dumps([[g.name, g.kind, g.count, g.mass] for g in m.groups]),
             "cmod_gauge": cmod_json(m.cmod_gauge), "events_count": log.rows}
    attrs.update(snap.scalars)
    small = {"platens/level": np.asarray(m.platens.level, dtype=np.float64),
             "platens/velocity": np.asarray(m.platens.velocity, dtype=np.float64),
             "events/batch_end": np.asarray(log.batch_end, dtype=np.int64),
             "events/batch_sha256": np.frombuffer(b"".join(log.batch_sha256), dtype=np.uint8).reshape(-1, 32),
             "digests/vertex_count": per_chunk["vertex_count"], "digests/contact_count": per_chunk["contact_count"],
             **{f"history/{key}": np.asarray(vals, dtype=np.float64) for key, vals in snap.history.items()}}
    attrs["header_sha256"] = header_sha256(attrs, small)
    sink.attrs(attrs)
    for key, val in small.items():
        sink.root(key, val)
    sink.finish(path)
