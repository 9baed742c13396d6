"""checkpoint.h5: the whole state of a run, keyed by global id, to restart on any rank count.

Layout (format 8). Every table is stored in global-id order, so the file does not depend
on the rank count that wrote it:

- ``/blocks/<field>`` (n rows, by ``block_id``): every persistent block array
  (`pdem.fields.BLOCK_ARRAYS`), ``shape_count`` (n,) and ``shape_xy`` (the vertices of the
  blocks in that order);
- ``/interfaces/<field>`` (k rows, by ``interface_id``): `pdem.fields.IFACE_ARRAYS`;
- ``/contacts/key, amax, fnmax, ut`` (c rows, by key = block_a * n + block_b): the history
  of the touching candidate pairs (ut (c, 1) with friction_model = 'spring', else (c, 0));
- a field of a `pdem.fields.FeatureDim` that the job does not use is a zero-width dataset
  ((n, 0) or (k, 0)), which is neither routed nor read, only shaped;
- ``/platens/level, velocity``, ``/history/<column>``, ``/events/batch_end, batch_sha256``
  (the digests of checkpoint-events.bin, `pdem.io.events`, which holds the crack events);
- ``/digests/blocks`` (one SHA-256 per chunk of ``chunk_rows`` block rows, over their fields
  and vertices), ``/digests/interfaces`` (per chunk of interface rows), ``/digests/contacts``
  (over the contacts whose block A lies in each block chunk), ``/digests/vertex_count`` and
  ``/digests/contact_count`` (per block chunk: where a reader finds those rows);
- attributes: ``format``, ``pdem_version``, ``config`` (the effective job), the run's
  scalars (`Simulation.scalars`), the row counts, ``chunk_rows``, what a restart needs of
  the specimen instead of building it again (``bounds``, ``mean_size``, ``dt_critical``,
  ``groups``, ``cmod_gauge``), ``features`` (`pdem.fields.job_features`: the widths of the
  FeatureDim fields), ``events_count``, ``n_ranks`` and ``writer`` (for information only), and
  ``header_sha256``, a digest of every attribute but those two and of the small datasets.

Writing is collective. The rows are routed (`pdem.parallel.rows`, NumPy ``Alltoallv``) so
that every rank holds whole chunks of rows in id order, and digests its chunks; then, with
h5py built with MPI and several ranks (``output.writer`` 'auto' or 'mpio'), every rank
writes its slabs into the file opened with the ``mpio`` driver; otherwise (the serial
fallback) rank 0 writes its own slabs and then every other rank's, which arrive in pieces
of at most 64 MiB (`pdem.parallel.comm.send_rows`). Both give the same file. It is written
as ``checkpoint.h5.part``, fsync'ed and renamed, so a kill at any moment leaves the previous
checkpoint readable; a write that fails (disk full) on any rank is agreed by all, removes
the ``.part`` file and raises an OSError naming it, and the previous checkpoint stays; a
checkpoint the disk has no room for is refused before it is started (`_check_space`).

Reading (`read_header`, `read_checkpoint`; a restart reads slabs, `pdem.io.restart`) checks
the header digest and the digest of every chunk it reads: a checkpoint whose content does
not match (a corrupted file) is refused with one line, as is one of another ``format`` or
pdem version.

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
from ..errors import InputError
from ..fields import BLOCK_FIELDS, INTERFACE_FIELDS, SPRINGS, STICK, features_of, trailing
from ..parallel import comm as mpi
from ..parallel.rows import chunk_bounds, exclusive_prefix, gather_rows, pack, piece_router, pieces, range_total, \
    recv_rows, route_each, send_rows, slab_rank
from . import events as event_log
from .outdir import part_name, remove_quietly
from ..kernels.runs import take_runs
from .results import canonical_rows, choose_writer
from ..config import tomllib

FORMAT = 8  # 2: with the sha256 digest of the content; 3: the scalars of `Simulation.scalars`, all of them;
# 4: the arrays under the names of pdem/fields.py (block_id, interface_id, block_a, ...); 5: the tangential
# springs' displacements (platen_ut, contact_ut, contacts/ut) and the interface laws' state (tensile_strength,
# cohesion, yielded, plastic_normal, plastic_shear, plastic_slip); 6: the fields of a `fields.FeatureDim`
# zero-width where the job does not use them (platen_ut, contact_ut, contacts/ut (m, 1) or (m, 0), yielded,
# inelastic), strength_factor in place of tensile_strength and cohesion; 7: the lateral gauge (blocks/gauge)
# and the state of lateral control (control_gauge, control_time, control_error, control_updates); 8: written
# collectively, digests per chunk of rows (/digests), the crack events in checkpoint-events.bin, the
# specimen's constants (bounds, mean_size, dt_critical, groups, the CMOD gauge) so that a restart does not
# build the specimen again, and the job's features (the widths of the FeatureDim fields)
CHUNK_ROWS = 65536  # rows per digest chunk (and per unit of a rank's share of the rows), at most
MIN_CHUNK_ROWS = 1024  # ... and at least
MIN_CHUNKS = 64  # smaller chunks below MIN_CHUNKS x CHUNK_ROWS blocks (`chunk_rows_for`)
CONTACT_KEYS = ("key", "amax", "fnmax", "ut")  # the history of the touching candidate pairs
SAME_SECTIONS = ("specimen", "material", "contact")
INFO_ATTRS = ("n_ranks", "writer", "header_sha256")  # not in the header digest
DIGEST = (np.uint8, (32,))
SPACE_MARGIN = 128 << 10  # bytes a checkpoint needs beyond its datasets' and 1/64 of them (HDF5's metadata:
# 40 kB for a 160 kB checkpoint)
_ABANDONED = []  # HDF5 handles of writes that failed: closing them would write again


def block_columns(features: dict) -> dict:
    """name -> (dtype, trailing shape) of the /blocks datasets but shape_xy, in a job of
    ``features`` (`fields.job_features`: a `fields.FeatureDim` field the job does not use is
    (n, 0))."""
    cols = {f.name: (np.dtype(f.dtype), trailing(f, features)) for f in BLOCK_FIELDS}
    cols["shape_count"] = (np.dtype(np.int64), ())
    return cols


def iface_columns(features: dict) -> dict:
    """name -> (dtype, trailing shape) of the /interfaces datasets."""
    return {f.name: (np.dtype(f.dtype), trailing(f, features)) for f in INTERFACE_FIELDS}


def contact_columns(features: dict) -> dict:
    """name -> (dtype, trailing shape) of the /contacts datasets (ut (c, 1) with friction_model
    = 'spring', else (c, 0))."""
    f8 = np.dtype(np.float64)
    return {"key": (np.dtype(np.int64), ()), "amax": (f8, ()), "fnmax": (f8, ()),
            "ut": (f8, (int(bool(features.get(STICK))),))}


def saved_features(attrs: dict) -> dict:
    """The `fields.job_features` a checkpoint was written with (its attribute ``features``)."""
    return {key: (int(val) if key == SPRINGS else bool(val)) for key, val in json.loads(attrs["features"]).items()}


def cmod_json(gauge) -> str:
    """The CMOD gauge of a model (`gauges.CmodGauge`: blocks, points and offsets, exactly:
    JSON keeps a float's shortest repr) as the attribute ``cmod_gauge``; "" for none."""
    if gauge is None:
        return ""
    return json.dumps({"block_id": [int(g) for g in gauge.block_id], "points": np.asarray(gauge.points).tolist(),
                       "offset": np.asarray(gauge.offset).tolist()})


def chunk_sha256(columns: dict, extra: np.ndarray | None = None) -> bytes:
    """SHA-256 of one chunk of rows: every column (name order), then ``extra`` (the chunk's
    vertices), each with its name, dtype and trailing shape."""
    h = hashlib.sha256()
    for name in sorted(columns):
        a = np.ascontiguousarray(columns[name])
        h.update(f"{name}:{a.dtype.str}{a.shape[1:]};".encode())
        h.update(a.tobytes())
    if extra is not None:
        a = np.ascontiguousarray(extra, dtype=np.float64)
        h.update(b"shape_xy;")
        h.update(a.tobytes())
    return h.digest()


def _plain(val):
    """An attribute as written (Python values) or as read back (NumPy scalars), for a digest."""
    if val is None or isinstance(val, (str, bytes)):
        return val
    a = np.asarray(val)
    return a.item() if a.ndim == 0 else a.tolist()


def header_sha256(attrs: dict, small: dict) -> str:
    """Digest of the attributes (but `INFO_ATTRS`) and of the small datasets ``small``
    (path -> array): platens, history, the events' batches and the contacts per chunk."""
    h = hashlib.sha256()
    for key in sorted(k for k in attrs if k not in INFO_ATTRS):
        h.update(f"{key}={_plain(attrs[key])!r};".encode())
    for path in sorted(small):
        a = np.ascontiguousarray(small[path])
        h.update(f"{path}:{a.dtype.str}{a.shape};".encode())
        h.update(a.tobytes())
    return h.hexdigest()


# ---------------------------------------------------------------------- writing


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


def _owned_blocks(sim, features: dict):
    """This rank's owned blocks (views of the state) and their vertices."""
    b = sim.model.blocks
    no = b.n_owned
    counts = np.diff(b.shape_ptr[:no + 1])
    blocks = {name: np.asarray(getattr(b, name)[:no], dt).reshape((no,) + tr)
              for name, (dt, tr) in block_columns(features).items() if name != "shape_count"}
    blocks["shape_count"] = counts.astype(np.int64)
    return blocks, b.shape_xy[:b.shape_ptr[no]]


def _interface_columns(sim, features: dict) -> dict:
    """Every interface's columns of the checkpoint (views of the state, no copies) and the
    indices of this rank's canonical ones."""
    f = sim.model.ifaces
    nf = len(f.interface_id)
    return ({name: np.asarray(getattr(f, name), dt).reshape((nf,) + tr)
             for name, (dt, tr) in iface_columns(features).items()}, canonical_rows(sim))


def _touching_contacts(sim) -> dict:
    """The history of the touching candidate pairs whose block A is owned here."""
    c = sim.contacts
    own = (c.amax > 0) & (c.ia < sim.model.blocks.n_owned)
    return {"key": c.key[own], "amax": c.amax[own], "fnmax": c.fnmax[own], "ut": c.ut[own]}


def _chunk_digests(lo: int, hi: int, chunk: int, columns: dict, cut=None, extra=None, extra_ptr=None):
    """(chunks, 32) digests of the rows lo..hi-1 (columns hold them) in chunks of ``chunk``;
    ``cut``: row limits per chunk when they are not lo + j chunk (contacts per block chunk)."""
    starts = np.arange(lo, hi, chunk)
    out = np.zeros((len(starts), 32), dtype=np.uint8)
    for j, a in enumerate(starts):
        b = min(a + chunk, hi)
        r0, r1 = (a - lo, b - lo) if cut is None else (cut[j], cut[j + 1])
        sel = {k: v[r0:r1] for k, v in columns.items()}
        xy = None if extra is None else extra[extra_ptr[r0]:extra_ptr[r1]]
        out[j] = np.frombuffer(chunk_sha256(sel, xy), dtype=np.uint8)
    return out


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


def chunk_rows_for(n: int) -> int:
    """Rows per digest chunk of a checkpoint of n blocks: `CHUNK_ROWS`, halved (down to
    `MIN_CHUNK_ROWS`) while there are fewer than `MIN_CHUNKS` chunks of blocks. A rank holds
    whole chunks while the file is written or read (ceil(chunks / P) of them at most, so
    N/P + one chunk): with one 65,536-row chunk, one rank would hold every row of a specimen
    of up to 65,536 blocks. The size depends on n alone, so the file does not depend on the
    rank count."""
    rows = CHUNK_ROWS
    while rows > MIN_CHUNK_ROWS and -(-n // rows) < MIN_CHUNKS:
        rows //= 2
    return rows


def write_checkpoint(sim, path: str, writer: str | None = None, chunk_rows: int | None = None):
    """Write the state of ``sim`` to ``path`` (collective). ``writer``: 'auto', 'mpio' or
    'serial' (default: the job's ``output.writer``); ``chunk_rows``: rows per digest chunk
    (default `chunk_rows_for` the block count)."""
    comm, rank, size = sim.comm, sim.rank, sim.size
    chunk_rows = chunk_rows or chunk_rows_for(sim.n_global)
    collective = choose_writer(writer or sim.job.output.writer, size) == "mpio"
    features = features_of(sim.job)
    n = sim.n_global
    n_own, n_canon = sim.model.blocks.n_owned, int(np.count_nonzero(sim.canonical))
    n_local_verts = int(sim.model.blocks.shape_ptr[n_own])
    n_local_contacts = len(_touching_contacts(sim)["key"])
    k, n_verts, n_contacts = (int(v) for v in mpi.allreduce_sum(
        comm, np.array([n_canon, n_local_verts, n_local_contacts], dtype=np.int64)))
    bb, fb = chunk_bounds(n, chunk_rows, size), chunk_bounds(k, chunk_rows, size)
    lo, hi, ilo, ihi = (int(v) for v in (bb[rank], bb[rank + 1], fb[rank], fb[rank + 1]))
    n_chunks, k_chunks = -(-n // chunk_rows), -(-k // chunk_rows)
    # the events since the last checkpoint, into checkpoint-events.bin (this file counts them)
    log = sim.event_log
    event_log.append(comm, sim.events, log, event_log.log_path(path))
    part = part_name(path)
    need = (n * _row_bytes(block_columns(features)) + 16 * n_verts + k * _row_bytes(iface_columns(features))
            + n_contacts * _row_bytes(contact_columns(features)) + 32 * (2 * n_chunks + k_chunks)
            + 8 * len(sim.history) * len(sim.history["step"])
            + len(sim.job.to_toml()))
    _check_space(comm, part, need + need // 64 + SPACE_MARGIN)
    sink = _Sink(comm, part, collective)
    starts = np.arange(lo, hi, chunk_rows)
    # one table at a time, each routed so that every rank holds whole chunks of rows in id order,
    # a piece of whole chunks at a time (`pdem.parallel.rows.pieces`)
    blocks, verts = _owned_blocks(sim, features)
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
    contacts = _touching_contacts(sim)
    contacts = _routed(comm, bb, contacts["key"] // n, contacts)[1]
    order = np.argsort(contacts["key"], kind="stable")
    contacts = {key: np.ascontiguousarray(val[order]) for key, val in contacts.items()}
    sink.table("contacts", contacts, contact_columns(features), exclusive_prefix(comm, len(contacts["key"])),
               n_contacts)
    ccut = np.searchsorted(contacts["key"] // n, np.append(starts, hi)) if hi > lo else np.zeros(1, np.int64)
    dig_c = _chunk_digests(lo, hi, chunk_rows, contacts, cut=ccut)
    del contacts
    ifaces, canon = _interface_columns(sim, features)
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
    m = sim.model
    attrs = {"format": FORMAT, "pdem_version": __version__, "config": sim.job.to_toml(), "n_ranks": size,
             "writer": "mpio" if collective else "serial", "n_blocks": n, "n_interfaces": k,
             "n_contacts": n_contacts, "n_vertices": n_verts, "chunk_rows": chunk_rows,
             "features": json.dumps(features), "bounds": np.asarray(m.bounds, dtype=np.float64),
             "mean_size": float(m.mean_size), "dt_critical": float(m.dt_critical),
             "groups": json.dumps([[g.name, g.kind, g.count, g.mass] for g in m.groups]),
             "cmod_gauge": cmod_json(m.cmod_gauge), "events_count": log.rows}
    attrs.update(sim.scalars())
    small = {"platens/level": np.asarray(m.platens.level, dtype=np.float64),
             "platens/velocity": np.asarray(m.platens.velocity, dtype=np.float64),
             "events/batch_end": np.asarray(log.batch_end, dtype=np.int64),
             "events/batch_sha256": np.frombuffer(b"".join(log.batch_sha256), dtype=np.uint8).reshape(-1, 32),
             "digests/vertex_count": per_chunk["vertex_count"], "digests/contact_count": per_chunk["contact_count"],
             **{f"history/{key}": np.asarray(vals, dtype=np.float64) for key, vals in sim.history.items()}}
    attrs["header_sha256"] = header_sha256(attrs, small)
    sink.attrs(attrs)
    for key, val in small.items():
        sink.root(key, val)
    sink.finish(path)


# ---------------------------------------------------------------------- reading


def _open(path: str):
    import h5py
    try:
        return h5py.File(path, "r")
    except FileNotFoundError:
        raise InputError(f"{path}: no such checkpoint") from None
    except OSError as exc:
        raise InputError(f"{path}: not a readable checkpoint ({exc})") from None


READ_ERRORS = (OSError, KeyError, ValueError, TypeError, RuntimeError)


def _header(h5, path: str) -> dict:
    fmt = h5.attrs.get("format")
    if fmt is None:
        raise InputError(f"{path}: not a pdem checkpoint (no format)")
    if fmt != FORMAT:
        raise InputError(f"{path}: format {fmt}, this pdem reads format {FORMAT}")
    if h5.attrs.get("pdem_version") != __version__:
        raise InputError(f"{path}: written by pdem {h5.attrs.get('pdem_version')}, this is pdem {__version__}")
    attrs = dict(h5.attrs)
    small = {}
    for group in ("platens", "history", "events"):
        for key, ds in h5[group].items():
            small[f"{group}/{key}"] = ds[()]
    for key in ("vertex_count", "contact_count"):
        small[f"digests/{key}"] = h5["digests"][key][()]
    if attrs.get("header_sha256") != header_sha256(attrs, small):
        raise InputError(f"{path}: corrupted checkpoint (its attributes or small datasets do not match the "
                         "header_sha256 written with them)")
    out = {"attrs": attrs, "platens": {}, "history": {}, "events": {}}
    for key, val in small.items():
        group, name = key.split("/")
        out.setdefault(group, {})[name] = val
    for key in ("vertex", "contact"):
        out[f"{key}_start"] = np.concatenate([[0], np.cumsum(small[f"digests/{key}_count"])]).astype(np.int64)
    return out


def read_header(path: str) -> dict:
    """The attributes and small datasets of a checkpoint ({"attrs", "platens", "history",
    "events", "digests", "vertex_start", "contact_start"}: the first vertex and contact row
    of each chunk of blocks), checked against ``header_sha256``; refuses (`InputError`,
    one line) a missing, unreadable or corrupted file and one of another format or version."""
    h5 = _open(path)
    try:
        with h5:
            return _header(h5, path)
    except READ_ERRORS as exc:
        raise InputError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from None


def _rows(ds, lo: int, hi: int) -> np.ndarray:
    """Rows lo..hi-1 of a dataset; a zero-width one ((n, 0): a field the job does not use)
    is not read, only shaped."""
    if hi <= lo or ds.size == 0:
        return np.zeros((max(int(hi) - int(lo), 0),) + ds.shape[1:], dtype=ds.dtype)
    return ds[lo:hi]


def read_slab(h5, head: dict, lo: int, hi: int, ilo: int, ihi: int, path: str):
    """The rows of block chunks lo..hi-1 (with their vertices and contacts) and interface
    chunks ilo..ihi-1 of an open checkpoint, each chunk checked against its digest.

    Returns (blocks, shape_xy, interfaces, contacts), dicts of arrays; raises `InputError`
    naming the first chunk that does not match."""
    a = head["attrs"]
    features, chunk = saved_features(a), int(a["chunk_rows"])
    blocks = {name: _rows(h5["blocks"][name], lo, hi) for name in block_columns(features)}
    counts = blocks["shape_count"]
    vptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    j0, j1 = lo // chunk, -(-hi // chunk)
    v0 = int(head["vertex_start"][j0])
    xy = h5["blocks"]["shape_xy"][v0:v0 + vptr[-1]]
    ifaces = {name: _rows(h5["interfaces"][name], ilo, ihi) for name in iface_columns(features)}
    cs = head["contact_start"]
    contacts = {name: _rows(h5["contacts"][name], cs[j0], cs[j1]) for name in CONTACT_KEYS}
    checks = (("blocks", lo, hi, blocks, None, xy, vptr), ("interfaces", ilo, ihi, ifaces, None, None, None),
              ("contacts", lo, hi, contacts, cs[j0:j1 + 1] - cs[j0], None, None))
    for name, r0, r1, cols, cut, extra, ptr in checks:
        if r1 <= r0:
            continue
        want = h5["digests"][name][r0 // chunk:-(-r1 // chunk)]
        got = _chunk_digests(r0, r1, chunk, cols, cut=cut, extra=extra, extra_ptr=ptr)
        bad = np.nonzero(np.any(want != got, axis=1))[0]
        if len(bad):
            j = r0 // chunk + int(bad[0])
            what = "block" if name != "interfaces" else "interface"
            raise InputError(f"{path}: corrupted checkpoint (chunk {j} of /{name}, {what} rows {j * chunk} to "
                             f"{min((j + 1) * chunk, a['n_blocks' if name != 'interfaces' else 'n_interfaces']) - 1}, "
                             "does not match its sha256)")
    return blocks, xy, ifaces, contacts


def read_checkpoint(path: str) -> dict:
    """The whole content of a checkpoint as plain arrays (one process: tools and tests),
    every chunk checked: {"attrs", "blocks" (with shape_count, shape_xy), "interfaces",
    "contacts", "platens", "history", "events"}. Refuses (`InputError`, one line) a missing,
    unreadable, truncated or corrupted file and one of another format or pdem version."""
    h5 = _open(path)
    try:
        with h5:
            head = _header(h5, path)
            a = head["attrs"]
            blocks, xy, ifaces, contacts = read_slab(h5, head, 0, int(a["n_blocks"]), 0, int(a["n_interfaces"]),
                                                     path)
    except InputError:
        raise
    except READ_ERRORS as exc:
        raise InputError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    blocks["shape_xy"] = xy
    return {**head, "blocks": blocks, "interfaces": ifaces, "contacts": contacts}


def _as_lists(v):
    """Tuples (nested, as in outline_points) as the lists TOML reads back."""
    return [_as_lists(x) for x in v] if isinstance(v, (tuple, list)) else v


def check_compatible(ck: dict, job, path: str):
    """The specimen, material and contact sections must be those the checkpoint was run with."""
    saved = tomllib.loads(ck["attrs"]["config"])
    now = job.as_dict()
    for section in SAME_SECTIONS:
        a = {k: _as_lists(v) for k, v in now[section].items()}
        if saved.get(section) != a:
            diff = [k for k in a if saved.get(section, {}).get(k) != a[k]]
            raise InputError(f"{path}: the job's [{section}] differs from the checkpoint's "
                             f"({', '.join(diff)}); a restart continues the same specimen")
