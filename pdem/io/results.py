"""results.h5: history, crack events and frames (layout in docs/output.md).

The file is written under a temporary name (``results.h5.part``) and renamed when the
run ends, so a results.h5 in an output folder is always complete. Rank 0 writes; the
other ranks send it their owned rows, sorted by global id at write time.
"""

from __future__ import annotations

import os

import numpy as np

from .. import __version__
from ..simulation import HISTORY_FIELDS

EVENT_FIELDS = {"step": np.int64, "time": np.float64, "interface": np.int64, "spring": np.int64,
                "x": np.float64, "y": np.float64, "mode": np.int8, "kind": np.int8}


class ResultsWriter:
    """Writes results.h5 for a `Simulation` (call `frame`, then `close`)."""

    def __init__(self, out_dir: str, comm=None):
        self.comm = comm
        self.rank = 0 if comm is None else comm.rank
        self.path = os.path.join(out_dir, "results.h5")
        self.part = self.path + ".part"
        self.h5 = None
        self.n_frames = 0
        self.bytes_frames = 0
        self.mode = "serial (rank 0 writes)"

    def _open(self, sim):
        import h5py
        h5 = self.h5 = h5py.File(self.part, "w")
        m = sim.model
        h5.attrs["pdem_version"] = __version__
        h5.attrs["config"] = sim.job.to_toml()
        h5.attrs["source"] = sim.job.source
        h5.attrs["n_ranks"] = sim.size
        h5.attrs["writer"] = self.mode
        h5.attrs["time_step"] = m.dt
        h5.attrs["damping_alpha"] = m.alpha
        b, f = m.blocks, m.ifaces
        g = h5.create_group("blocks")
        g["block_id"] = b.gid
        g["shape_ptr"] = b.shape_ptr
        g["shape_xy"] = b.shape_xy
        g["mass"] = b.mass
        g["inertia"] = b.inertia
        g["area"] = b.area
        g["fixed"] = b.fixed
        g["initial_position"] = m.asm.centroid
        g = h5.create_group("interfaces")
        g["interface_id"] = f.gid
        g["block_a"] = f.gid_a
        g["block_b"] = f.gid_b
        g["length"] = f.length
        g["width"] = f.width
        g["kn"] = f.kn
        g["ks"] = f.ks
        hist = h5.create_group("history")
        for key in HISTORY_FIELDS:
            hist.create_dataset(key, shape=(0,), maxshape=(None,), dtype="f8", chunks=(1024,))
        ev = h5.create_group("events")
        for key, dt in EVENT_FIELDS.items():
            ev.create_dataset(key, shape=(0,), maxshape=(None,), dtype=dt, chunks=(4096,))
        h5.create_group("frames")
        self.hist_written = 0
        self.events_written = 0

    def frame(self, sim, sample):
        gid, pos, ang, vel, om = sim.gathered_state()
        if self.rank != 0:
            return
        if self.h5 is None:
            self._open(sim)
        g = self.h5["frames"].create_group(f"{self.n_frames:05d}")
        g["block_id"] = gid
        g["position"] = pos
        g["angle"] = ang
        g["velocity"] = vel
        g["angular_velocity"] = om
        g["interface_mode"] = sim.model.ifaces.mode
        g["interface_failed"] = sim.model.ifaces.failed
        for key in ("step", "time", "strain", "stress"):
            g.attrs[key] = sample[key]
        self.n_frames += 1
        self.bytes_frames += gid.nbytes + pos.nbytes + ang.nbytes + vel.nbytes + om.nbytes
        self.flush(sim)

    def flush(self, sim):
        if self.rank != 0 or self.h5 is None:
            return
        hist = sim.history
        n = len(hist["step"])
        if n > self.hist_written:
            for key in HISTORY_FIELDS:
                ds = self.h5["history"][key]
                ds.resize((n,))
                ds[self.hist_written:n] = np.asarray(hist[key][self.hist_written:n], dtype=np.float64)
            self.hist_written = n
        ev = sim.events
        n = len(ev["step"])
        if n > self.events_written:
            for key, dt in EVENT_FIELDS.items():
                ds = self.h5["events"][key]
                ds.resize((n,))
                ds[self.events_written:n] = np.asarray(ev[key][self.events_written:n], dtype=dt)
            self.events_written = n
        self.h5.flush()

    def close(self, sim, summary=None):
        """Write what is left, close, and move the file into place."""
        if self.rank != 0:
            return
        if self.h5 is None:
            self._open(sim)
        self.flush(sim)
        if summary is not None:
            self.h5.attrs["stop_reason"] = summary.get("stop_reason", "")
        self.h5.close()
        self.h5 = None
        os.replace(self.part, self.path)

    def abort(self):
        """Close without renaming (used only when even a partial write is impossible)."""
        if self.h5 is not None:
            try:
                self.h5.close()
            except Exception:
                pass
            self.h5 = None
