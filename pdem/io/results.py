"""results.h5: history, crack events and frames (layout in docs/output.md).

The file is written under a temporary name (``results.h5.part``) and renamed when the
run ends, so a results.h5 in an output folder is always complete. Every rank takes part in
every call (gathers are collective, also for a rank with nothing to send); rank 0 writes
the rows, sorted by global id.
"""

from __future__ import annotations

import os

import numpy as np

from .. import __version__
from ..simulation import EVENT_KEYS, EVENT_TYPES, HISTORY_FIELDS
from .xdmf import frame_points_and_fields, mixed_topology, write_xdmf


class ResultsWriter:
    """Writes results.h5 for a `Simulation` (call `frame`, then `close`, on every rank)."""

    def __init__(self, out_dir: str, comm=None):
        self.comm = comm if (comm is not None and comm.size > 1) else None
        self.rank = 0 if self.comm is None else self.comm.rank
        self.path = os.path.join(out_dir, "results.h5")
        self.part = self.path + ".part"
        self.h5 = None
        self.opened = False
        self.n_frames = 0
        self.bytes_frames = 0
        self.events_start = 0
        self.events_written = 0
        self.hist_written = 0
        self.mode = "serial (rank 0 writes)" if self.comm is None else "gather to rank 0 (h5py serial)"
        self.previous = None  # results.h5 of the run a restart continues (frames are carried over)

    def _open(self, sim):
        static = sim.gathered_static()
        self.opened = True
        if self.rank != 0:
            return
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
        h5.attrs["springs_per_interface"] = sim.nsp
        blocks, ifaces = static
        self.static = static
        g = h5.create_group("blocks")
        for key, val in blocks.items():
            g[key] = val
        g = h5.create_group("interfaces")
        for key, val in ifaces.items():
            g[key] = val
        hist = h5.create_group("history")
        for key in HISTORY_FIELDS:
            hist.create_dataset(key, shape=(0,), maxshape=(None,), dtype="f8", chunks=(1024,))
        ev = h5.create_group("events")
        for key in EVENT_KEYS:
            ev.create_dataset(key, shape=(0,), maxshape=(None,), dtype=EVENT_TYPES[key], chunks=(4096,))
        h5.create_group("frames")
        h5.create_group("xdmf")["topology"] = mixed_topology(blocks["shape_ptr"], len(ifaces["interface_id"]))
        self.xdmf_frames = []

    def frame(self, sim, sample):
        """Write a frame of the current state (collective)."""
        if not self.opened:
            self._open(sim)
        state = sim.gathered_state(root_only=True)
        ifs = sim.gathered_interfaces(root_only=True)
        ranks = sim.gathered_ranks(root_only=True)
        if self.rank == 0:
            gid, pos, ang, vel, om = state
            g = self.h5["frames"].create_group(f"{self.n_frames:05d}")
            g["block_id"] = gid
            g["position"] = pos
            g["angle"] = ang
            g["velocity"] = vel
            g["angular_velocity"] = om
            g["interface_mode"] = ifs[1]
            g["interface_failed"] = ifs[2]
            for key in ("step", "time", "strain", "stress"):
                g.attrs[key] = sample[key]
            points, fields = frame_points_and_fields(self.static, pos, ang, vel, om, ranks, ifs[1], ifs[2], sim.nsp)
            x = g.create_group("xdmf")
            x["points"] = points
            for key, val in fields.items():
                x[key] = val
            self.xdmf_frames.append((g.name.split("/")[-1], float(sample["time"])))
            self.bytes_frames += sum(a.nbytes for a in state) + ifs[1].nbytes + ifs[2].nbytes
        self.n_frames += 1
        self.flush(sim)

    def resume(self, sim):
        """Start the file of a restarted run: static data, the earlier frames up to the
        checkpoint's step (from ``previous``), and the restored history and events."""
        if not self.opened:
            self._open(sim)
        if self.rank == 0 and self.previous and os.path.exists(self.previous):
            import h5py
            with h5py.File(self.previous, "r") as old:
                for name in sorted(old["frames"]):
                    if int(old["frames"][name].attrs["step"]) <= sim.step_count:
                        old.copy(old["frames"][name], self.h5["frames"], name=f"{self.n_frames:05d}")
                        self.n_frames += 1
        if self.comm is not None:
            self.n_frames = self.comm.bcast(self.n_frames, root=0)
        self.flush(sim)

    def flush(self, sim):
        """Append new history rows and events (collective)."""
        events, self.events_start = sim.gathered_events(self.events_start, root_only=True)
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
        m = len(events["step"])
        if m:
            for key in EVENT_KEYS:
                ds = self.h5["events"][key]
                ds.resize((self.events_written + m,))
                ds[self.events_written:] = events[key]
            self.events_written += m
        self.h5.flush()

    def close(self, sim, summary=None):
        """Write what is left, close, and move the file into place (collective)."""
        if not self.opened:
            self._open(sim)
        self.flush(sim)
        if self.rank != 0:
            return
        if summary is not None:
            self.h5.attrs["stop_reason"] = summary.get("stop_reason", "")
        names = [(k, float(self.h5["frames"][k].attrs["time"])) for k in sorted(self.h5["frames"])]
        n_cells = len(self.static[0]["block_id"]) + len(self.static[1]["interface_id"])
        topo_len = len(self.h5["xdmf"]["topology"])
        n_points = len(self.static[0]["shape_xy"]) + 2 * len(self.static[1]["interface_id"])
        self.h5.close()
        self.h5 = None
        os.replace(self.part, self.path)
        write_xdmf(os.path.join(os.path.dirname(self.path), "results.xdmf"), "results.h5", names, n_cells,
                   topo_len, n_points)
        if self.previous and os.path.exists(self.previous):
            os.remove(self.previous)
