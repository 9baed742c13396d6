"""results.h5: history, crack events and frames (layout in docs/output.md).

Which fields it holds, and under which dataset names, is the table of pdem/fields.py
(``static``: once, under /blocks and /interfaces; ``frame``: in every frame).

Two writers share one code path and produce the same file content:

- collective (``mpio``): when h5py is built with MPI and the run has several ranks, all
  ranks open the file with h5py's MPI driver; every rank is given a contiguous range of
  block ids and of interface ids (`pdem.parallel.rows.even_bounds`), receives the rows of
  that range from their owners in one ``alltoall`` and writes them as one slab per
  dataset. Dataset creation, resizing and attributes are collective and made by every
  rank with the same arguments; every data write is a collective transfer on every rank,
  with an empty selection on a rank that has nothing to write (h5py skips empty writes, so
  those go through the low-level interface).
- serial (fallback): h5py without MPI, one rank, or ``output.writer = "serial"``: every
  range is rank 0's (`root_bounds`), so the same routing is a gather, and rank 0 writes.

The crack events of each flush (those recorded since the previous one) are sorted across
the ranks into their canonical order (`pdem.parallel.sort.sort_rows`: a sample sort, each
rank then holding a contiguous slab of the batch and its offset) and appended to /events:
each rank writes its slab (collective), or the slabs stream to rank 0 in rank order, in
pieces of at most 64 MiB (serial). No rank gathers them.

The file is written under a temporary name (``results.h5.part``) and renamed when the
run ends, so a results.h5 in an output folder is always complete.
"""

from __future__ import annotations

import os
import warnings

import numpy as np

from .. import __version__
from ..parallel import comm as mpi
from ..kernels.runs import take_runs
from ..parallel.rows import even_bounds, exclusive_prefix, piece_router, pieces, pieces_to_root, range_total, \
    root_bounds, total
from ..parallel.sort import sort_rows
from ..fields import BLOCK_FRAME, BLOCK_STATIC, EVENT_KEYS, EVENT_ORDER, EVENT_TYPES, IFACE_FRAME, IFACE_STATIC
from ..state.gauges import CMOD_FIELDS, LOAD_FIELDS
from .frame_columns import block_damage, canonical_rows, interface_line_ends, no_rows, world_vertices
from .outdir import RESULTS, XDMF, part_name
from .writer_choice import choose_writer, serial_gather_warning
from .xdmf import CELL_FIELDS, VECTOR_FIELDS, block_cell_field, interface_cell_field, topology_slabs, write_xdmf

# Raw data goes as independent MPI-IO transfers (each rank its own slab) inside the
# collective file: on 2 ranks at 100,000 blocks a frame took 0.66-0.87 s that way against
# 1.0-1.2 s with collective transfers (python -m scaling.output). Set True to compare.
COLLECTIVE_TRANSFERS = False
# attributes of a frame beside step, time, strain and stress, when the run has them (pdem/state/gauges.py)
FRAME_MEASURES = LOAD_FIELDS + CMOD_FIELDS


class ResultsWriter:
    """Writes results.h5 for a `Simulation` (call `frame`, then `close`, on every rank)."""

    def __init__(self, out_dir: str, comm=None, writer: str = "auto"):
        self.comm = comm if (comm is not None and comm.size > 1) else None
        self.size = 1 if self.comm is None else self.comm.size
        self.rank = 0 if self.comm is None else self.comm.rank
        self.requested = writer
        self.kind = choose_writer(writer, self.size)
        self.collective = self.kind == "mpio"
        self.io = self.collective or self.rank == 0  # this rank has the file open
        self.mode = (f"mpio (collective, {self.size} ranks)" if self.collective else
                     "serial (rank 0 writes)" if self.comm is None else "serial (gather to rank 0)")
        self.path = os.path.join(out_dir, RESULTS)
        self.part = part_name(self.path)
        self.h5 = None
        self.opened = False
        self.n_frames = 0
        self.bytes_frames = 0
        self.events_start = 0
        self.events_written = 0
        self.hist_written = 0
        self.previous = None  # results.h5 of the run a restart continues (frames are carried over)
        self.frame_names = []

    # ------------------------------------------------------------ low level
    def _bounds(self, n):
        return even_bounds(n, self.size) if self.collective else root_bounds(n, self.size)

    def _dataset(self, group, name, shape, dtype, chunk=0):
        """Create ``group/name`` (on ranks with the file open); ``chunk`` > 0: resizable,
        in chunks of that many rows."""
        if not self.io:
            return None
        if chunk:
            return group.create_dataset(name, shape=shape, maxshape=(None,) + tuple(shape[1:]), dtype=dtype,
                                        chunks=(chunk,) + tuple(shape[1:]))
        return group.create_dataset(name, shape=shape, dtype=dtype)

    def _write(self, ds, start, data):
        """Write rows ``data`` at ``start`` of ``ds``; collective in mpio mode (every rank
        calls it, with no rows where it has nothing to write)."""
        if not self.io or ds.shape[0] == 0:
            return
        from h5py import h5fd, h5p, h5s
        data = np.ascontiguousarray(data, dtype=ds.dtype)
        fspace = ds.id.get_space()
        if len(data):
            fspace.select_hyperslab((int(start),) + (0,) * (ds.ndim - 1), data.shape)
            mspace = h5s.create_simple(data.shape)
        else:
            fspace.select_none()
            data = np.zeros((1,) + ds.shape[1:], dtype=ds.dtype)
            mspace = h5s.create_simple(data.shape)
            mspace.select_none()
        dxpl = h5p.create(h5p.DATASET_XFER)
        if self.collective:
            dxpl.set_dxpl_mpio(h5fd.MPIO_COLLECTIVE if COLLECTIVE_TRANSFERS else h5fd.MPIO_INDEPENDENT)
        ds.id.write(mspace, fspace, data, dxpl=dxpl)

    def _put(self, group, name, start, data, n_total, dtype=None):
        """Create ``group/name`` with ``n_total`` rows and write this rank's slab."""
        data = np.asarray(data)
        ds = self._dataset(group, name, (n_total,) + data.shape[1:], dtype or data.dtype)
        self._write(ds, start, data)
        return ds

    def _attr(self, obj, key, value):
        if self.io:
            obj.attrs[key] = value

    # ------------------------------------------------------------ the file
    def _open(self, snap):
        self.opened = True
        b, f, m = snap.model.blocks, snap.model.ifaces, snap.model
        no = b.n_owned
        canon = canonical_rows(snap)
        self.n = total(self.comm, no)
        self.k = total(self.comm, no_rows(canon, len(f.interface_id)))
        self.bb, self.fb = self._bounds(self.n), self._bounds(self.k)
        message = serial_gather_warning(self.kind, self.size, self.n, self.requested)
        if message and self.rank == 0:
            warnings.warn(message)
        lo = int(self.bb[self.rank])
        # static block rows and their vertices, and the interfaces' rows, routed and written a
        # piece of ids and a column at a time, as a frame's (the rows at t = 0 are those of
        # now: a restart copies them from the earlier file)
        counts = np.diff(b.shape_ptr[:no + 1])
        mine = range_total(self.comm, self.bb, b.block_id[:no], counts)  # the vertices of this rank's blocks
        self.voff = exclusive_prefix(self.comm, mine)
        self.m = total(self.comm, mine)
        self.topo_len = 2 * self.n + self.m + 4 * self.k
        if self.io:
            import h5py
            kw = dict(driver="mpio", comm=self.comm) if self.collective else {}
            self.h5 = h5py.File(self.part, "w", **kw)
        h5 = self.h5
        for key, val in (("pdem_version", __version__), ("config", snap.job.to_toml()), ("source", snap.job.source),
                         ("n_ranks", snap.size), ("writer", self.mode), ("time_step", m.dt),
                         ("damping_alpha", m.alpha), ("springs_per_interface", snap.springs_per_interface)):
            self._attr(h5, key, val)
        g = h5.create_group("blocks") if self.io else None
        source = dict(initial_position=b.position, block_id=b.block_id.astype(np.int64, copy=False))
        column = {fl.name: source.get(fl.name, getattr(b, fl.name)) for fl in BLOCK_STATIC}
        blocks = {fl.name: self._dataset(g, fl.h5_name, (self.n,) + column[fl.name].shape[1:],
                                         fl.dtype or column[fl.name].dtype) for fl in BLOCK_STATIC}
        ptr_ds = self._dataset(g, "shape_ptr", (self.n + 1,), np.int64)
        xy_ds = self._dataset(g, "shape_xy", (self.m, 2), np.float64)
        g = h5.create_group("interfaces") if self.io else None
        ifaces = {fl.name: self._dataset(g, fl.h5_name, (self.k,) + getattr(f, fl.name).shape[1:],
                                         fl.dtype or getattr(f, fl.name).dtype) for fl in IFACE_STATIC}
        hist = h5.create_group("history") if self.io else None
        for key in snap.history_fields:
            self._dataset(hist, key, (0,), np.float64, chunk=1024)
        ev = h5.create_group("events") if self.io else None
        for key in EVENT_KEYS:
            self._dataset(ev, key, (0,), EVENT_TYPES[key], chunk=4096)
        if self.io:
            h5.create_group("frames")
        x = h5.create_group("xdmf") if self.io else None
        topology = self._dataset(x, "topology", (self.topo_len,), np.int64)
        self._write(ptr_ds, 0, np.zeros(1 if lo == 0 else 0, dtype=np.int64))  # the first block's start
        at = self.voff
        for rp, order, sel, start in self._block_pieces(b):
            for fl in BLOCK_STATIC:
                rows = rp.ids if fl.name == "block_id" else rp.moved(column[fl.name][order])
                self._write(blocks[fl.name], start, rows)
                del rows
            pptr = np.concatenate([[0], np.cumsum(rp.moved(counts[order]))]).astype(np.int64)
            self._write(ptr_ds, start + 1, at + pptr[1:])
            shape = rp.moved_runs(take_runs(b.shape_xy, b.shape_ptr[:no + 1], order), counts[sel])
            self._write(xy_ds, at, shape)
            del shape
            topo_start, blk = topology_slabs(pptr, start, at, 0, 0, self.n, self.m)[0]
            self._write(topology, topo_start, blk)
            at += int(pptr[-1])
            del rp, order, sel, pptr, blk
        del column, source
        for rp, start in self._interface_pieces(f, canon):
            for fl in IFACE_STATIC:
                rows = rp.ids if fl.name == "interface_id" else rp(getattr(f, fl.name))
                self._write(ifaces[fl.name], start, rows)
                del rows
            topo_start, lines = topology_slabs(np.zeros(1, np.int64), 0, 0, start, len(rp.ids), self.n, self.m)[1]
            self._write(topology, topo_start, lines)
            del rp, lines

    def _block_pieces(self, b):
        """This rank's owned blocks in `pieces` of the writers' ranges, one piece at a time:
        (its `Router`, checked; the owned blocks in the order it sends them; the piece's
        owned blocks; where this rank's rows of the piece start)."""
        for sel, pb, ends in pieces(b.block_id[:b.n_owned], self.bb):
            rp = piece_router(self.comm, "results writer: block", pb, ends, b.block_id[sel])
            yield rp, (sel if rp.order is None else sel[rp.order]), sel, int(pb[self.rank])

    def _interface_pieces(self, f, canon):
        """This rank's canonical interfaces (``canon``, None: all) in `pieces`, one piece at a
        time: (its `Router`, checked; where this rank's rows of the piece start)."""
        ids = f.interface_id if canon is None else f.interface_id[canon]
        for sel, pb, ends in pieces(ids, self.fb):
            yield (piece_router(self.comm, "results writer: interface", pb, ends, f.interface_id,
                                sel if canon is None else canon[sel]), int(pb[self.rank]))

    def frame(self, snap, sample):
        """Write a frame of the current state (collective). The rows go to their writers a
        piece of ids at a time (`pdem.parallel.rows.pieces`), and within a piece a column at a time:
        every column is routed, written and dropped before the next, so the frame holds one
        piece's column of copies at a time."""
        if not self.opened:
            self._open(snap)
        b, f = snap.model.blocks, snap.model.ifaces
        no = b.n_owned
        canon = canonical_rows(snap)
        name = f"{self.n_frames:05d}"
        g = self.h5["frames"].create_group(name) if self.io else None
        for key in ("step", "time", "strain", "stress") + FRAME_MEASURES:
            if key in sample:
                self._attr(g, key, sample[key])
        blocks = {fl.name: self._dataset(g, fl.h5_name, (self.n,) + getattr(b, fl.name).shape[1:],
                                         fl.dtype or getattr(b, fl.name).dtype) for fl in BLOCK_FRAME}
        ifaces = {fl.name: self._dataset(g, fl.h5_name, (self.k,) + getattr(f, fl.name).shape[1:],
                                         fl.dtype or getattr(f, fl.name).dtype) for fl in IFACE_FRAME}
        x = g.create_group("xdmf") if self.io else None
        points = self._dataset(x, "points", (self.m + 2 * self.k, 2), np.float64)
        cells = {field: self._dataset(x, field, (self.n + self.k,) + ((3,) if field in VECTOR_FIELDS else ()),
                                      np.float64) for field in CELL_FIELDS + VECTOR_FIELDS}
        nbytes = 0
        damage = block_damage(b, f, snap.springs_per_interface)
        counts = np.diff(b.shape_ptr[:no + 1])
        at = self.voff
        for rp, order, sel, start in self._block_pieces(b):
            kept = {"block_id": rp.ids}  # the routed columns the XDMF cell fields are made of
            for fl in BLOCK_FRAME:
                rows = rp.ids if fl.name == "block_id" else rp.moved(getattr(b, fl.name)[order])
                self._write(blocks[fl.name], start, rows)
                nbytes += rows.nbytes
                if fl.name in ("angle", "angular_velocity", "velocity"):
                    kept[fl.name] = rows
                del rows
            verts = rp.moved_runs(world_vertices(b, order), counts[sel])  # made in the order they are sent
            self._write(points, at, verts)
            at += len(verts)
            nbytes += verts.nbytes
            del verts
            kept["rank"] = rp.moved(np.full(len(order), self.rank, dtype=np.int32))
            kept["damage"] = rp.moved(damage[order])
            for field in CELL_FIELDS + VECTOR_FIELDS:
                self._write(cells[field], start, block_cell_field(field, kept))
            del kept, rp, order, sel
        del damage, counts
        for rp, start in self._interface_pieces(f, canon):
            kept = {"interface_id": rp.ids}
            for fl in IFACE_FRAME:
                rows = rp.ids if fl.name == "interface_id" else rp(getattr(f, fl.name))
                self._write(ifaces[fl.name], start, rows)
                nbytes += rows.nbytes
                if fl.name == "interface_mode":
                    kept["interface_mode"] = rows
                del rows
            line = rp.moved(interface_line_ends(b, f, rp.order))
            self._write(points, self.m + 2 * start, line.reshape(-1, 2))
            nbytes += line.nbytes
            del line
            for field in CELL_FIELDS + VECTOR_FIELDS:
                self._write(cells[field], self.n + start, interface_cell_field(field, kept, len(rp.ids)))
            del kept, rp
        nb, ki = self.bb[self.rank + 1] - self.bb[self.rank], self.fb[self.rank + 1] - self.fb[self.rank]
        nbytes += 8 * (len(CELL_FIELDS) + 3 * len(VECTOR_FIELDS)) * (nb + ki)
        self.frame_names.append((name, float(sample["time"])))
        self.bytes_frames += total(self.comm, nbytes)
        self.n_frames += 1
        self.flush(snap)

    def resume(self, snap):
        """Start the file of a restarted run: static data, the earlier frames up to the
        checkpoint's step (from ``previous``), and the restored history and events."""
        if not self.opened:
            self._open(snap)
        previous = self.previous if (self.previous and os.path.exists(self.previous)) else None
        previous = mpi.bcast(self.comm, previous)
        if previous is None:
            self.flush(snap)
            return
        import h5py
        with h5py.File(previous, "r") as old:
            # the state at t = 0 is known only to the earlier file
            lo, hi = self.bb[self.rank], self.bb[self.rank + 1]
            if self.io:
                self._write(self.h5["blocks"]["initial_position"], lo, old["blocks"]["initial_position"][lo:hi])
            for name in sorted(old["frames"]):
                grp = old["frames"][name]
                if int(grp.attrs["step"]) > snap.step:
                    continue
                new = f"{self.n_frames:05d}"
                self._copy_group(grp, self.h5["frames"] if self.io else None, new)
                self.frame_names.append((new, float(grp.attrs["time"])))
                self.n_frames += 1
        self.flush(snap)

    def _copy_group(self, src, parent, name):
        """Copy an HDF5 group of the earlier file, every rank writing an even share of rows."""
        g = parent.create_group(name) if self.io else None
        for key, val in src.attrs.items():
            self._attr(g, key, val)
        for key in sorted(src):
            item = src[key]
            if hasattr(item, "shape"):
                ds = self._dataset(g, key, item.shape, item.dtype)
                n = item.shape[0]
                lo, hi = even_bounds(n, self.size)[self.rank:self.rank + 2] if self.collective else (0, n)
                if self.io:
                    self._write(ds, lo, item[lo:hi])
            else:
                self._copy_group(item, g, key)

    def flush(self, snap):
        """Append new history rows and events (collective)."""
        hist = snap.history
        n = len(hist["step"])
        if self.io and n > self.hist_written:
            for key in snap.history_fields:
                ds = self.h5["history"][key]
                ds.resize((n,))
                rows = np.asarray(hist[key][self.hist_written:n], dtype=np.float64)
                self._write(ds, self.hist_written, rows if self.rank == 0 else rows[:0])
        self.hist_written = n
        self._events(snap)
        if self.io:
            self.h5.flush()

    def _events(self, snap):
        """Append the events recorded since the last flush, in canonical order (collective):
        sorted across the ranks (`parallel.sort.sort_rows`), each rank holding a contiguous
        slab of the batch at a known offset, which it writes (mpio), or which streams to
        rank 0 in rank order, piece by piece (serial). A batch's events are of later steps
        than the previous batch's, so the batches in turn are in canonical order too."""
        mine, off, m = sort_rows(self.comm, np.ascontiguousarray(snap.events.rows(self.events_start)), EVENT_ORDER)
        self.events_start = len(snap.events)
        if not m:
            return
        at = self.events_written
        group = self.h5["events"] if self.io else None
        if self.io:
            for key in EVENT_KEYS:
                group[key].resize((at + m,))
        if self.collective:
            for key in EVENT_KEYS:
                self._write(group[key], at + off, mine[key])
        else:
            for start, piece in pieces_to_root(self.comm, mine):
                for key in EVENT_KEYS:
                    self._write(group[key], at + start, piece[key])
        self.events_written += m

    def close(self, snap, summary=None):
        """Write what is left, close, and move the file into place (collective)."""
        if not self.opened:
            self._open(snap)
        self.flush(snap)
        if summary is not None:
            self._attr(self.h5, "stop_reason", summary.get("stop_reason", ""))
        if self.io:
            self.h5.close()
            self.h5 = None
        mpi.barrier(self.comm)
        if self.rank != 0:
            return
        os.replace(self.part, self.path)
        write_xdmf(os.path.join(os.path.dirname(self.path), XDMF), RESULTS, self.frame_names,
                   self.n + self.k, self.topo_len, self.m + 2 * self.k)
        if self.previous and os.path.exists(self.previous):
            os.remove(self.previous)


