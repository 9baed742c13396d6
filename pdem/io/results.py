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

import numpy as np

from .. import __version__
from ..errors import InputError
from ..parallel import comm as mpi
from ..parallel.rows import even_bounds, exclusive_prefix, pieces_to_root, root_bounds, route_rows, total
from ..parallel.sort import sort_rows
from ..specimen.polygons import rotate
from ..fields import BLOCK_FRAME, BLOCK_STATIC, EVENT_KEYS, EVENT_ORDER, EVENT_TYPES, IFACE_FRAME, IFACE_STATIC
from ..gauges import CMOD_FIELDS, LOAD_FIELDS
from ..state import failed_count
from .outdir import RESULTS, XDMF, part_name
from .xdmf import CELL_FIELDS, VECTOR_FIELDS, block_cell_fields, interface_cell_fields, topology_slabs, write_xdmf

# Raw data goes as independent MPI-IO transfers (each rank its own slab) inside the
# collective file: on 2 ranks at 100,000 blocks a frame took 0.66-0.87 s that way against
# 1.0-1.2 s with collective transfers (python -m scaling.output). Set True to compare.
COLLECTIVE_TRANSFERS = False
# attributes of a frame beside step, time, strain and stress, when the run has them (pdem/gauges.py)
FRAME_MEASURES = LOAD_FIELDS + CMOD_FIELDS


def h5py_has_mpi() -> bool:
    import h5py
    return bool(h5py.get_config().mpi)


def choose_writer(requested: str, n_ranks: int) -> str:
    """'mpio' or 'serial' for a run on ``n_ranks`` (InputError if mpio is impossible)."""
    if requested == "serial" or n_ranks == 1:
        return "serial"
    if h5py_has_mpi():
        return "mpio"
    if requested == "mpio":
        raise InputError("output.writer = 'mpio': this h5py is built without MPI (see docs/install.md); "
                         "use 'auto' or 'serial'")
    return "serial"


class ResultsWriter:
    """Writes results.h5 for a `Simulation` (call `frame`, then `close`, on every rank)."""

    def __init__(self, out_dir: str, comm=None, writer: str = "auto"):
        self.comm = comm if (comm is not None and comm.size > 1) else None
        self.size = 1 if self.comm is None else self.comm.size
        self.rank = 0 if self.comm is None else self.comm.rank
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
    def _open(self, sim):
        self.opened = True
        b, f, m = sim.model.blocks, sim.model.ifaces, sim.model
        no, c = b.n_owned, sim.canonical
        self.n = total(self.comm, no)
        self.k = total(self.comm, int(np.count_nonzero(c)))
        self.bb, self.fb = self._bounds(self.n), self._bounds(self.k)
        lo, hi = self.bb[self.rank], self.bb[self.rank + 1]
        ilo, ihi = self.fb[self.rank], self.fb[self.rank + 1]
        # static block rows and their vertices (owned blocks' shapes are contiguous); the
        # rows at t = 0 are those of now (a restart copies them from the earlier file)
        counts = np.diff(b.shape_ptr[:no + 1])
        source = dict(initial_position=b.position)
        rows = route_rows(self.comm, self.bb, *(source.get(fl.name, getattr(b, fl.name))[:no]
                                                for fl in BLOCK_STATIC))
        static_blocks = dict(zip((fl.name for fl in BLOCK_STATIC), rows))
        gid = static_blocks["block_id"]
        _, shape = route_rows(self.comm, self.bb, np.repeat(b.block_id[:no], counts), b.shape_xy[:b.shape_ptr[no]])
        vid = route_rows(self.comm, self.bb, np.repeat(b.block_id[:no], counts))[0]
        if not np.array_equal(gid, np.arange(lo, hi)):
            raise RuntimeError(f"results writer: block ids of rank {self.rank} are not {lo}..{hi - 1}")
        my_counts = np.bincount(vid - lo, minlength=hi - lo) if hi > lo else np.zeros(0, dtype=np.int64)
        self.voff = exclusive_prefix(self.comm, len(shape))
        self.m = total(self.comm, len(shape))
        self.my_ptr = np.concatenate([[0], np.cumsum(my_counts)]).astype(np.int64)
        self.my_shape = shape
        rows = route_rows(self.comm, self.fb, *(getattr(f, fl.name)[c] for fl in IFACE_STATIC))
        static_ifaces = dict(zip((fl.name for fl in IFACE_STATIC), rows))
        iid = static_ifaces["interface_id"]
        if not np.array_equal(iid, np.arange(ilo, ihi)):
            raise RuntimeError(f"results writer: interface ids of rank {self.rank} are not {ilo}..{ihi - 1}")
        self.my_iid = iid
        if self.io:
            import h5py
            kw = dict(driver="mpio", comm=self.comm) if self.collective else {}
            self.h5 = h5py.File(self.part, "w", **kw)
        h5 = self.h5
        for key, val in (("pdem_version", __version__), ("config", sim.job.to_toml()), ("source", sim.job.source),
                         ("n_ranks", sim.size), ("writer", self.mode), ("time_step", m.dt),
                         ("damping_alpha", m.alpha), ("springs_per_interface", sim.nsp)):
            self._attr(h5, key, val)
        g = h5.create_group("blocks") if self.io else None
        for fl in BLOCK_STATIC:
            self._put(g, fl.h5_name, lo, static_blocks[fl.name], self.n, fl.dtype)
            if fl.name == "block_id":  # the CSR vertices of the blocks, after their ids
                ptr = self.voff + self.my_ptr
                self._put(g, "shape_ptr", lo if lo == 0 else lo + 1, ptr if lo == 0 else ptr[1:], self.n + 1,
                          np.int64)
                self._put(g, "shape_xy", self.voff, shape.reshape(-1, 2), self.m, np.float64)
        g = h5.create_group("interfaces") if self.io else None
        for fl in IFACE_STATIC:
            self._put(g, fl.h5_name, ilo, static_ifaces[fl.name], self.k, fl.dtype)
        hist = h5.create_group("history") if self.io else None
        for key in sim.history_fields:
            self._dataset(hist, key, (0,), np.float64, chunk=1024)
        ev = h5.create_group("events") if self.io else None
        for key in EVENT_KEYS:
            self._dataset(ev, key, (0,), EVENT_TYPES[key], chunk=4096)
        if self.io:
            h5.create_group("frames")
        x = h5.create_group("xdmf") if self.io else None
        (blk_start, blk), (if_start, lines) = topology_slabs(self.my_ptr, lo, self.voff, ilo, ihi - ilo, self.n,
                                                             self.m)
        self.topo_len = 2 * self.n + self.m + 4 * self.k
        ds = self._dataset(x, "topology", (self.topo_len,), np.int64)
        self._write(ds, blk_start, blk)
        self._write(ds, if_start, lines)

    def frame(self, sim, sample):
        """Write a frame of the current state (collective)."""
        if not self.opened:
            self._open(sim)
        b, f = sim.model.blocks, sim.model.ifaces
        no, c = b.n_owned, sim.canonical
        lo, ilo = self.bb[self.rank], self.fb[self.rank]
        damage = _block_damage(b, f, sim.nsp)
        # the frame fields of the table (block_id first: the rows' key), then what only the
        # XDMF cells need
        *rows, rank, dmg = route_rows(self.comm, self.bb, *(getattr(b, fl.name)[:no] for fl in BLOCK_FRAME),
                                      np.full(no, self.rank, dtype=np.int64), damage)
        fb = dict(zip((fl.name for fl in BLOCK_FRAME), rows))
        gid, pos, ang, vel, om = (fb[key] for key in ("block_id", "position", "angle", "velocity",
                                                      "angular_velocity"))
        ends = _interface_line_ends(b, f, c)
        iid, *rows, line = route_rows(self.comm, self.fb, f.interface_id[c],
                                      *(getattr(f, fl.name)[c] for fl in IFACE_FRAME), ends)
        fi = dict(zip((fl.name for fl in IFACE_FRAME), rows))
        mode, failed = fi["interface_mode"], fi["failed"]
        name = f"{self.n_frames:05d}"
        g = self.h5["frames"].create_group(name) if self.io else None
        for key in ("step", "time", "strain", "stress") + FRAME_MEASURES:
            if key in sample:
                self._attr(g, key, sample[key])
        for fl in BLOCK_FRAME:
            self._put(g, fl.h5_name, lo, fb[fl.name], self.n, fl.dtype)
        for fl in IFACE_FRAME:
            self._put(g, fl.h5_name, ilo, fi[fl.name], self.k, fl.dtype)
        x = g.create_group("xdmf") if self.io else None
        counts = np.diff(self.my_ptr)
        owner = np.repeat(np.arange(len(gid)), counts)
        verts = pos[owner] + rotate(self.my_shape, ang[owner])
        ds = self._dataset(x, "points", (self.m + 2 * self.k, 2), np.float64)
        self._write(ds, self.voff, verts)
        self._write(ds, self.m + 2 * ilo, line.reshape(-1, 2))
        bf = block_cell_fields(gid, rank, ang, om, vel, dmg)
        jf = interface_cell_fields(iid, mode)
        for field in CELL_FIELDS + VECTOR_FIELDS:
            ds = self._dataset(x, field, (self.n + self.k,) + bf[field].shape[1:], np.float64)
            self._write(ds, lo, bf[field])
            self._write(ds, self.n + ilo, jf[field])
        self.frame_names.append((name, float(sample["time"])))
        nbytes = sum(a.nbytes for a in (gid, pos, ang, vel, om, mode, failed, verts, line))
        nbytes += 8 * (len(CELL_FIELDS) + 3 * len(VECTOR_FIELDS)) * (len(gid) + len(iid))
        self.bytes_frames += total(self.comm, nbytes)
        self.n_frames += 1
        self.flush(sim)

    def resume(self, sim):
        """Start the file of a restarted run: static data, the earlier frames up to the
        checkpoint's step (from ``previous``), and the restored history and events."""
        if not self.opened:
            self._open(sim)
        previous = self.previous if (self.previous and os.path.exists(self.previous)) else None
        previous = mpi.bcast(self.comm, previous)
        if previous is None:
            self.flush(sim)
            return
        import h5py
        with h5py.File(previous, "r") as old:
            # the state at t = 0 is known only to the earlier file
            lo, hi = self.bb[self.rank], self.bb[self.rank + 1]
            if self.io:
                self._write(self.h5["blocks"]["initial_position"], lo, old["blocks"]["initial_position"][lo:hi])
            for name in sorted(old["frames"]):
                grp = old["frames"][name]
                if int(grp.attrs["step"]) > sim.step_count:
                    continue
                new = f"{self.n_frames:05d}"
                self._copy_group(grp, self.h5["frames"] if self.io else None, new)
                self.frame_names.append((new, float(grp.attrs["time"])))
                self.n_frames += 1
        self.flush(sim)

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

    def flush(self, sim):
        """Append new history rows and events (collective)."""
        hist = sim.history
        n = len(hist["step"])
        if self.io and n > self.hist_written:
            for key in sim.history_fields:
                ds = self.h5["history"][key]
                ds.resize((n,))
                rows = np.asarray(hist[key][self.hist_written:n], dtype=np.float64)
                self._write(ds, self.hist_written, rows if self.rank == 0 else rows[:0])
        self.hist_written = n
        self._events(sim)
        if self.io:
            self.h5.flush()

    def _events(self, sim):
        """Append the events recorded since the last flush, in canonical order (collective):
        sorted across the ranks (`parallel.sort.sort_rows`), each rank holding a contiguous
        slab of the batch at a known offset, which it writes (mpio), or which streams to
        rank 0 in rank order, piece by piece (serial). A batch's events are of later steps
        than the previous batch's, so the batches in turn are in canonical order too."""
        mine, off, m = sort_rows(self.comm, np.ascontiguousarray(sim.events.rows(self.events_start)), EVENT_ORDER)
        self.events_start = len(sim.events)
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

    def close(self, sim, summary=None):
        """Write what is left, close, and move the file into place (collective)."""
        if not self.opened:
            self._open(sim)
        self.flush(sim)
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


def _interface_line_ends(b, f, sel):
    """(k, 4) world coordinates of the two ends of the spring line of interfaces ``sel``."""
    ia = f.ia[sel]
    half = 0.5 * f.width[sel][:, None] * f.tangent[sel]
    ends = np.stack([f.rho_a[sel] - half, f.rho_a[sel] + half], axis=1)
    pts = b.position[ia][:, None, :] + rotate(ends, b.angle[ia][:, None])
    return pts.reshape(-1, 4)


def _block_damage(b, f, nsp):
    """Failed fraction of the springs of all interfaces around each owned block."""
    no = b.n_owned
    nfail = failed_count(f.failed)
    num, den = np.zeros(no), np.zeros(no)
    for side in (f.ia, f.ib):
        own = (side >= 0) & (side < no)
        num += np.bincount(side[own], weights=nfail[own], minlength=no)
        den += nsp * np.bincount(side[own], minlength=no)
    return np.divide(num, den, out=np.zeros(no), where=den > 0)
