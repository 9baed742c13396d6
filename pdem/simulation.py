"""The time loop: one `step()` is a short, ordered list of timed phases.

    exchange ghosts -> interfaces -> contacts (blocks, platens) -> gather -> integrate
    -> platens -> checks -> history / events / frames

A single-rank run is the one-strip case: there are no ghosts and the exchange is empty.
Global quantities (platen forces, energies) are reduced with exact summation, so they do
not depend on how blocks are spread over ranks.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections import defaultdict

import numpy as np

from .errors import InputError, SimulationError
from .kernels.contacts import build_candidates, candidate_gaps, compute_contact_forces, compute_crack_contacts
from .kernels.geometry import MAXV
from .kernels.motion import advance_blocks, kinetic_energy
from .kernels.springs import collect_failures, compute_interface_forces
from .groups import history_fields as group_history_fields, tables as group_tables
from .model import interface_adjacency
from .parallel import comm as mpi
from .parallel.reduce import exact_sums, global_max_array
from .parallel.strips import Strips, balanced_cuts, choose_axis
from .state import (BOTTOM, IFACE_ARRAYS, TOP, blocks_from_records, failed_count, ifaces_from_records, take_blocks,
                    take_ifaces)
from .validate import build_checked_model

HISTORY_FIELDS = (
    "step", "time", "platen_displacement", "strain", "stress", "force_top", "force_bottom", "shear_top",
    "shear_bottom", "kinetic_energy", "elastic_energy", "dissipated_energy", "damping_energy",
    "fracture_energy", "contact_energy", "platen_work", "gravity_work", "energy_error", "failed_springs",
    "cracked_interfaces", "contacts", "platen_speed", "kinetic_ratio",
)
EVENT_KEYS = ("step", "time", "interface", "spring", "x", "y", "mode", "kind")
EVENT_TYPES = {"step": np.int64, "time": np.float64, "interface": np.int64, "spring": np.int64,
               "x": np.float64, "y": np.float64, "mode": np.int8, "kind": np.int8}


class Simulation:
    """A run of one job on a communicator (``comm=None`` or size 1: one strip)."""

    def __init__(self, job, comm=None, writer=None, progress=None, assembly=None, checkpoint=None, model=None):
        self.job = job
        self.comm = mpi.normalise(comm)
        self.rank = mpi.rank(self.comm)
        self.size = mpi.size(self.comm)
        self.writer = writer
        self.progress = progress
        self.timers = defaultdict(float)
        t0 = time.perf_counter()
        self.model = model if model is not None else build_checked_model(job, assembly)
        m = self.model
        self.nsp = job.material.springs_per_interface
        self.step_count = 0
        self.time = 0.0
        self.skin = job.contact.skin * m.mean_size
        x0, y0, x1, y1 = m.asm.bounds
        pad = job.solver.domain_margin * max(x1 - x0, y1 - y0)
        self.domain = np.array([x0 - pad, y0 - pad, x1 + pad, y1 + pad])
        self.work = np.zeros((4, MAXV, 2))
        self._none, self._none2, self._none4 = np.empty(0), np.empty((0, 2)), np.empty((0, 4))  # no tally
        self.rebuilds = 0
        self.rebalances = 0
        self.n_touch = 0
        self.n_global = len(m.blocks.gid)
        self.e0 = None
        self.rebuild_pending = False
        self.next_frame_strain = job.output.frame_strain
        self.framed_first_crack = False
        self.framed_peak_step = -1
        self.peak_stress = 0.0
        self.strain_at_peak = 0.0
        self.step_at_peak = 0
        self.control_speed = self.initial_control_speed()  # the controller's state (docs/model.md, Platens)
        self.group_tables = group_tables(m.groups)
        self.history_fields = HISTORY_FIELDS + group_history_fields(job.groups)
        self.history = {key: [] for key in self.history_fields}
        self.events = {key: [] for key in EVENT_KEYS}
        self.restored_contacts = None
        if checkpoint is not None:
            self.restore(checkpoint)
        self.start_step = self.step_count
        self.decompose()
        self.timers["setup"] += time.perf_counter() - t0
        self.last_sample = None
        self.stop_reason = ""
        self.stop_requested = None  # a callable returning True when a signal asks to stop
        self.checkpointer = None  # a callable writing checkpoint.h5 (collective)

    def restore(self, ck):
        """Replace the fresh model's state by a checkpoint's (before decomposition)."""
        m = self.model
        recs = dict(ck["blocks"])
        n = len(recs["gid"])
        for key, fill in (("group", -np.ones(n, np.int32)), ("prescribed", np.zeros(n, np.int8)),
                          ("origin", recs["position"]), ("w_external", np.zeros(n))):
            recs.setdefault(key, fill)  # a checkpoint from before [[groups]] existed
        m.blocks = blocks_from_records([recs], [])
        irecs = dict(ck["interfaces"])
        bond_work = irecs.pop("platen_work", None)
        m.ifaces = ifaces_from_records([irecs], m.blocks.gid)
        if bond_work is not None:  # a checkpoint that kept the bonds' platen work per interface
            f = m.ifaces
            order = np.argsort(irecs["gid"], kind="stable")
            bonds = f.ib < 0
            np.add.at(m.blocks.platen_work, f.ia[bonds], np.asarray(bond_work)[order][bonds])
        m.platens.level[:] = ck["platens"]["level"]
        m.platens.velocity[:] = ck["platens"]["velocity"]
        a = ck["attrs"]
        for key in ("step_count", "step_at_peak", "framed_peak_step"):
            setattr(self, key, int(a.get(key, 0)))
        self.framed_first_crack = bool(a.get("framed_first_crack", False))
        for key in ("time", "peak_stress", "strain_at_peak", "next_frame_strain"):
            setattr(self, key, float(a[key]))
        self.e0 = float(a["e0"]) if a.get("e0_set") else None
        # a checkpoint from before adaptive control ran at the constant speed
        self.control_speed = float(a.get("control_speed", self.model.platen_speed))
        hist = dict(ck["history"])
        if "kinetic_ratio" not in hist and "kinetic_energy" in hist:
            ke, el = np.asarray(hist["kinetic_energy"]), np.asarray(hist["elastic_energy"])
            hist["kinetic_ratio"] = np.where(el > 0, ke / np.where(el > 0, el, 1.0), 0.0)
        if "platen_speed" not in hist and "time" in hist:
            hist["platen_speed"] = [self.platen_speed_at(float(t)) if m.platens.active else 0.0
                                    for t in hist["time"]]
        self.history = {key: list(hist.get(key, [])) for key in self.history_fields}
        if self.rank == 0:
            self.events = {key: list(ck["events"].get(key, [])) for key in EVENT_KEYS}
        c = ck["contacts"]
        order = np.argsort(c["key"], kind="stable")
        self.restored_contacts = (c["key"][order], c["amax"][order], c["fnmax"][order])

    # ----------------------------------------------------------------- decomposition
    def decompose(self):
        """Cut the strips and keep this rank's blocks (owned, then ghosts) and interfaces."""
        m, job = self.model, self.job
        b, f = m.blocks, m.ifaces
        par = job.parallel
        axis = choose_axis(m.width, m.height, par.axis)
        halo = 2.0 * float(b.radius.max()) + self.skin
        deg = np.bincount(f.ia, minlength=b.n) + np.bincount(f.ib[f.ib >= 0], minlength=b.n)
        cuts = balanced_cuts(b.position[:, axis], 1.0 + 0.5 * deg, self.size)
        self.strips = Strips(self.comm, axis, cuts, halo)
        c = b.position[:, axis]
        self.strips.check_widths(job.source, float(c.min()), float(c.max()))
        if self.size > 1:
            owner = self.strips.owner_of(b.position[:, axis])
            mine = np.nonzero(owner == self.rank)[0]
            ghost = [i for i in range(b.n) if owner[i] != self.rank
                     and self.rank in self.strips.ghost_targets(b.position[i, axis], int(owner[i]))]
            nb = blocks_from_records([take_blocks(b, mine)], [take_blocks(b, ghost)])
            is_owned = np.zeros(b.n, bool)
            is_owned[mine] = True
            keep = is_owned[f.ia] | ((f.ib >= 0) & is_owned[np.maximum(f.ib, 0)])
            nf = ifaces_from_records([take_ifaces(f, np.nonzero(keep)[0])], nb.gid)
            m.blocks, m.ifaces = nb, nf
            self.strips.plan_exchange(nb)
        if self.restored_contacts is not None:
            self.cand_key, self.cand_amax, self.cand_fnmax = self.restored_contacts
            self.restored_contacts = None
        else:
            self.cand_key = np.zeros(0, dtype=np.int64)
            self.cand_amax = np.zeros(0)
            self.cand_fnmax = np.zeros(0)
        self.localize()
        self.rebuild_candidates()

    def localize(self):
        """Derived and scratch arrays of the local blocks and interfaces.

        Interfaces are put in two runs: interior ones (both blocks owned, or a platen bond)
        first, those with a ghost after, so the interior run can be computed while the ghost
        update is in flight."""
        b, f = self.model.blocks, self.model.ifaces
        no = b.n_owned
        inner = (f.ia < no) & (f.ib < no)
        if not np.all(inner[:np.count_nonzero(inner)]):
            perm = np.concatenate([np.nonzero(inner)[0], np.nonzero(~inner)[0]])
            for name in IFACE_ARRAYS + ("ia", "ib"):
                setattr(f, name, np.ascontiguousarray(getattr(f, name)[perm]))
        self.n_if_inner = int(np.count_nonzero(inner))
        n, k = b.n, f.n
        self.pair_force = np.zeros((k, 2))
        self.pair_ta = np.zeros(k)
        self.pair_tb = np.zeros(k)
        self.new_failed = np.zeros(k, dtype=np.uint16)  # bit masks of this step's failures (N <= 16)
        self.new_shear = np.zeros(k, dtype=np.uint16)
        self.crack_hint = np.zeros(k, dtype=np.int8)  # separating edges of the crack contacts (speed only)
        self.moved = np.zeros(n)
        self.cracked = np.nonzero(f.mode >= 2)[0].astype(np.int64)
        self.bonded = np.zeros(n, dtype=np.int8)
        self.bonded[f.ia[f.ib < 0]] = 1
        self.adj = interface_adjacency(f.ia, f.ib, f.gid_a, f.gid_b, b.n_owned, self.n_global)
        canon = f.ia < b.n_owned
        self.platen_iface = [np.nonzero((f.ib == -1 - p) & canon)[0] for p in (BOTTOM, TOP)]
        self.set_tallies(self.step_count == 0, zero=True)  # before the first step no force acts yet

    TALLIES = ("pair_energy", "force", "torque", "plat_force")
    CONTACT_ARRAYS = ("ca", "cb", "cand_key", "cand_amax", "cand_fnmax", "cand_gap", "c_force", "c_ta", "c_tb", "cadj")

    def memory(self) -> dict:
        """Bytes of this rank's arrays, by part: ``blocks`` (owned and ghosts), ``interfaces``,
        ``contacts`` (candidate pairs, their history and force slots), ``halo`` (exchange plans
        and buffers), ``work`` (the rest of the per-step arrays: pair force slots, adjacency,
        Verlet references, ...) and ``tallies`` (only after a step that filled them)."""
        def size(v):
            if isinstance(v, np.ndarray):
                return v.nbytes
            if isinstance(v, (tuple, list)):
                return sum(size(x) for x in v)
            if isinstance(v, dict):
                return sum(size(x) for x in v.values())
            return 0
        m, st = self.model, self.strips
        parts = {"blocks": size(list(vars(m.blocks).values())), "interfaces": size(list(vars(m.ifaces).values())),
                 "contacts": size([getattr(self, k) for k in self.CONTACT_ARRAYS]),
                 "halo": size([st.send_idx, getattr(st, "send_buf", {}), getattr(st, "recv_buf", {})]),
                 "tallies": size([getattr(self, k) for k in self.TALLIES])}
        skip = set(self.TALLIES) | set(self.CONTACT_ARRAYS) | {"model", "strips", "history", "events", "job"}
        parts["work"] = size([v for k, v in vars(self).items() if k not in skip])
        return parts

    @property
    def canonical(self) -> np.ndarray:
        """Mask of the interfaces this rank accounts for (block A owned here)."""
        return self.model.ifaces.ia < self.model.blocks.n_owned

    def set_tallies(self, on: bool, zero=False):
        """The arrays a step fills only when asked (``step(tally=True)``), as LAMMPS computes
        energies only on output steps: ``pair_energy`` (elastic energy of each interface's
        intact springs), ``force``, ``torque`` (total on each owned block) and ``plat_force``
        (fx, fy of the bottom platen, then of the top, on each owned block). Off, they are
        None and the step passes empty arrays."""
        no, k = self.model.blocks.n_owned, self.model.ifaces.n
        new = np.zeros if zero else np.empty
        if on:
            self.pair_energy, self.force, self.torque, self.plat_force = (
                new(k), new((no, 2)), new(no), new((no, 4)))
        else:
            self.pair_energy = self.force = self.torque = self.plat_force = None
        self.tally_step = self.step_count if on else -1

    def rebuild(self):
        """Verlet rebuild: move blocks to their owners (several ranks), then new candidates."""
        t0 = time.perf_counter()
        self.check_domain()
        if self.size > 1:
            b, f = self.model.blocks, self.model.ifaces
            touch = self.cand_amax > 0
            own = touch & (self.ca < b.n_owned)
            ga, gb = b.gid[self.ca[own]], b.gid[self.cb[own]]
            recs = (self.cand_key[own], self.cand_amax[own], self.cand_fnmax[own], ga, gb)
            nb, nf, hist = self.strips.redistribute(b, f, recs)
            self.model.blocks, self.model.ifaces = nb, nf
            self.localize()
            self.cand_key, self.cand_amax, self.cand_fnmax = hist[0], hist[1], hist[2]
        self.timers["migration"] += time.perf_counter() - t0
        self.rebuild_candidates()

    def maybe_rebalance(self):
        """Every rebalance_interval steps: re-cut the strips (and redistribute) when the
        ranks' compute time since the last check is imbalanced beyond the threshold."""
        par = self.job.parallel
        busy = sum(self.timers[p] for p in ("interfaces", "contacts", "integration"))
        spent = busy - getattr(self, "_busy_at_balance", 0.0)
        self._busy_at_balance = busy
        b = self.model.blocks
        no = b.n_owned
        allt = mpi.allgather(self.comm, (spent, no))
        times = np.array([t for t, _ in allt])
        self.imbalance = float(times.max() / max(times.mean(), 1e-300))
        if self.imbalance <= par.rebalance_threshold:
            return
        ax = self.strips.axis
        cost = spent / max(no, 1)
        parts = mpi.allgather(self.comm, (b.position[:no, ax].copy(), np.full(no, cost)))
        coord = np.concatenate([p[0] for p in parts])
        weight = np.concatenate([p[1] for p in parts])
        cuts = balanced_cuts(coord, weight, self.size)
        old = self.strips.cuts
        self.strips.cuts = cuts
        try:
            self.strips.check_widths(self.job.source, float(coord.min()), float(coord.max()))
        except InputError:
            self.strips.cuts = old
            return
        self.rebalances += 1
        self.rebuild_pending = True
    def rebuild_candidates(self):
        """Level 1 of contact detection: the Verlet list of candidate pairs, history carried over."""
        t0 = time.perf_counter()
        b, f = self.model.blocks, self.model.ifaces
        cap = max(64, 12 * b.n)
        while True:
            out_a = np.empty(cap, dtype=np.int64)
            out_b = np.empty(cap, dtype=np.int64)
            m = build_candidates(b.n, b.position, b.radius, b.gid, self.skin, out_a, out_b)
            if m >= 0:
                break
            cap = -m
        ca, cb = out_a[:m], out_b[:m]
        keep = (ca < b.n_owned) | (cb < b.n_owned)  # pairs of two ghosts belong to other ranks
        ca, cb = ca[keep].astype(np.int32), cb[keep].astype(np.int32)
        ngl = self.n_global
        key = b.gid[ca] * ngl + b.gid[cb]
        order = np.argsort(key, kind="stable")
        ca, cb, key = ca[order], cb[order], key[order]
        bonded_pair = f.gid_b >= 0
        hit = np.isin(key, f.gid_a[bonded_pair] * ngl + f.gid_b[bonded_pair])
        # pairs joined by an interface are handled through it (springs, then its crack contact)
        ca, cb, key = ca[~hit], cb[~hit], key[~hit]
        m = len(key)
        # carry contact history over from the previous list
        amax = np.zeros(m)
        fnmax = np.zeros(m)
        if len(self.cand_key):
            okeys = np.argsort(self.cand_key, kind="stable")
            sorted_old = self.cand_key[okeys]
            p = np.minimum(np.searchsorted(sorted_old, key), len(sorted_old) - 1)
            same = sorted_old[p] == key
            amax[same] = self.cand_amax[okeys[p[same]]]
            fnmax[same] = self.cand_fnmax[okeys[p[same]]]
        # interior pairs (both blocks owned) first, as for the interfaces
        inner = (ca < b.n_owned) & (cb < b.n_owned)
        perm = np.concatenate([np.nonzero(inner)[0], np.nonzero(~inner)[0]])
        ca, cb, key, amax, fnmax = ca[perm], cb[perm], key[perm], amax[perm], fnmax[perm]
        self.ca, self.cb, self.cand_key = ca, cb, key
        self.cand_amax, self.cand_fnmax = amax, fnmax
        self.cand_gap = np.empty(m)
        candidate_gaps(ca, cb, b.position, b.rot, b.shape_ptr, b.shape_xy, self.cand_gap, self.work)
        self.moved[:] = 0.0
        self.c_force = np.zeros((m, 2))
        self.c_ta = np.zeros(m)
        self.c_tb = np.zeros(m)
        self.c_hint = np.zeros(m, dtype=np.int8)  # separating edges (speed only)
        # contact adjacency of the owned blocks, sorted by partner gid
        blocks = np.concatenate([ca, cb])
        pairs = np.concatenate([np.arange(m), np.arange(m)])
        sides = np.concatenate([np.zeros(m, np.int8), np.ones(m, np.int8)])
        partner = np.concatenate([b.gid[cb], b.gid[ca]])
        keep = blocks < b.n_owned
        blocks, pairs, sides, partner = blocks[keep], pairs[keep], sides[keep], partner[keep]
        order = np.lexsort((partner, blocks))
        ptr = np.zeros(b.n_owned + 1, dtype=np.int64)
        np.add.at(ptr, blocks + 1, 1)
        np.cumsum(ptr, out=ptr)
        self.cadj = (ptr.astype(np.int32), (2 * pairs[order] + sides[order]).astype(np.int32))
        self.n_c_inner = int(np.count_nonzero((ca < b.n_owned) & (cb < b.n_owned)))
        self.ref_position = b.position.copy()
        self.ref_angle = b.angle.copy()
        self.rebuilds += 1
        self.timers["detection"] += time.perf_counter() - t0


    # ----------------------------------------------------------------- loading
    def initial_control_speed(self) -> float:
        """The speed the ramp leads to: the constant protocol's, within [min_speed, max_speed] (adaptive)."""
        base = self.model.platen_speed
        if self.job.loading.control != "adaptive":
            return base
        lo, hi = self.speed_bounds()
        return min(max(base, lo), hi)

    def speed_bounds(self) -> tuple:
        """(min_speed, max_speed) of adaptive control [m/s]; 0 in the job: the constant speed, 20 times it."""
        load, base = self.job.loading, self.model.platen_speed
        return (load.min_speed if load.min_speed > 0 else base, load.max_speed if load.max_speed > 0 else 20.0 * base)

    def platen_speed_at(self, t: float) -> float:
        """Relative platen speed at time t [m/s]: the controller's speed, ramped up over ramp_time."""
        ramp = self.job.loading.ramp_time
        s = self.control_speed * (min(1.0, t / ramp) if ramp > 0 else 1.0)
        return s

    def control(self, ke: float, e_el: float):
        """Adaptive control, at every control_every steps after the ramp: multiply the platen speed by
        sqrt(target_ratio / R), R = ke / e_el, bounded to [speed_cut, speed_growth] and the speed to
        [min_speed, max_speed]. Only the velocity changes (the platens' levels are integrated from it),
        and it depends only on globally reduced (exact) sums, so every rank takes the same value."""
        load = self.job.loading
        if load.control != "adaptive" or not self.model.platens.active or self.time < load.ramp_time:
            return
        if e_el <= 0.0:
            return
        ratio = ke / e_el
        factor = math.sqrt(load.target_ratio / ratio) if ratio > 0 else load.speed_growth
        factor = min(load.speed_growth, max(load.speed_cut, factor))
        lo, hi = self.speed_bounds()
        self.control_speed = min(hi, max(lo, self.control_speed * factor))

    def control_energies(self) -> tuple:
        """(kinetic, elastic) energy for the controller between history samples (collective; the
        same exact sums as `sample` takes)."""
        ke, e_el = exact_sums(self.comm, [self.kinetic_energies(), self.tallied("pair_energy")[self.canonical]])
        return ke, e_el

    def kinetic_energies(self) -> np.ndarray:
        """Kinetic energy of each owned block [J] (at the last half step)."""
        b = self.model.blocks
        ke = np.empty(b.n_owned)
        kinetic_energy(b.n_owned, b.mass, b.inertia, b.velocity, b.angular_velocity, ke)
        return ke

    def tallied(self, name: str) -> np.ndarray:
        """A tally of the state as it is (see `set_tallies`); an error if the last step did not fill it."""
        if self.tally_step != self.step_count:
            raise RuntimeError(f"Simulation.{name}: step {self.step_count} was taken with tally=False")
        return getattr(self, name)

    def platen_velocities(self, t: float) -> np.ndarray:
        """Vertical velocities of (bottom, top) at time t [m/s]."""
        s = 0.5 * self.platen_speed_at(t) * self.model.load_sign
        return np.array([s, -s])

    # ----------------------------------------------------------------- one step
    def step(self, tally: bool = True):
        """One time step of every block. ``tally``: also fill the arrays that only sampling
        reads (`set_tallies`); `run` asks for them only on the steps it samples."""
        m, job = self.model, self.job
        b, f, pl = m.blocks, m.ifaces, m.platens
        dt = m.dt
        timers = self.timers
        mat, con = job.material, job.contact
        t_now = self.time
        if job.loading.control == "adaptive":  # the speed may have changed since the last half step
            v_prev = pl.velocity.copy() if t_now > 0 else np.zeros(2)
        else:
            v_prev = self.platen_velocities(t_now - 0.5 * dt) if t_now > 0 else np.zeros(2)
        v_next = self.platen_velocities(t_now + 0.5 * dt)
        vmid = 0.5 * (v_prev + v_next)
        th, lu = job.specimen.thickness, (con.a1, con.a2, con.reference_length, con.unloading_factor)
        if self.rebuild_pending:
            self.rebuild_pending = False
            self.rebuild()
            b, f = m.blocks, m.ifaces
        self.set_tallies(tally)
        # the tallies, or empty arrays that tell the kernels not to fill them
        energy, tforce, ttorque, tplaten = ((self.pair_energy, self.force, self.torque, self.plat_force) if tally
                                            else (self._none, self._none2, self._none, self._none4))

        # interior pairs (both blocks owned) are computed while the ghost update is in flight
        t0 = time.perf_counter()
        reqs = self.strips.start_exchange(b, b.rot, self.moved)
        t1 = time.perf_counter()
        spring_args = (f.ia, f.ib, f.rho_a, f.rho_b, f.tangent, f.width, f.kn, f.ks, f.breakable, f.failed, f.mode,
                       f.fres, f.fres_pending, b.position, b.rot, pl.level, vmid, self.nsp, th,
                       mat.tensile_strength, mat.cohesion, mat.friction, dt, self.pair_force, self.pair_ta,
                       self.pair_tb, energy, b.platen_work, f.fracture_energy, self.new_failed, self.new_shear)
        contact_args = (self.ca, self.cb, self.cand_gap, self.moved, self.cand_amax, self.cand_fnmax, b.position,
                        b.rot, b.velocity, b.angular_velocity, b.radius, b.area, b.shape_ptr, b.shape_xy, th, *lu,
                        con.friction, self.c_force, self.c_ta, self.c_tb, self.work, self.c_hint)
        n_new = compute_interface_forces(0, self.n_if_inner, *spring_args)
        t2 = time.perf_counter()
        n_touch, worst, worst_c = compute_contact_forces(0, self.n_c_inner, *contact_args)
        t3 = time.perf_counter()
        self.strips.finish_exchange(reqs, b, b.rot, self.moved)
        t4 = time.perf_counter()
        if self.n_if_inner < f.n:
            n_new += compute_interface_forces(self.n_if_inner, f.n, *spring_args)
        if n_new:
            self.record_failures(n_new)
        t5 = time.perf_counter()
        if self.n_c_inner < len(self.ca):
            n2, w2, c2 = compute_contact_forces(self.n_c_inner, len(self.ca), *contact_args)
            n_touch += n2
            if w2 > worst:
                worst, worst_c = w2, c2
        n_crack, worst_k_ratio, worst_k = compute_crack_contacts(
            self.cracked, f.ia, f.ib, f.contact_amax, f.contact_fnmax, f.fres, f.fres_pending, b.position,
            b.rot, b.velocity, b.angular_velocity, b.radius, b.area, b.shape_ptr, b.shape_xy, th, *lu,
            con.friction, self.pair_force, self.pair_ta, self.pair_tb, self.work, self.crack_hint)
        self.n_touch = n_touch + n_crack
        if worst_k_ratio > worst:
            worst, worst_c = worst_k_ratio, -1 - worst_k
        t6 = time.perf_counter()
        timers["ghosts"] += (t1 - t0) + (t4 - t3)
        timers["interfaces"] += (t2 - t1) + (t5 - t4)
        timers["contacts"] += (t3 - t2) + (t6 - t5)
        t3 = time.perf_counter()
        g = job.solver.gravity
        ramp = job.loading.ramp_time
        pscale = min(1.0, (t_now + 0.5 * dt) / ramp) if ramp > 0 else 1.0  # group velocities, as the platens
        dmax, worst_p = advance_blocks(
            b.n_owned, *self.adj, f.mode, self.pair_force, self.pair_ta, self.pair_tb, *self.cadj, self.c_force,
            self.c_ta, self.c_tb, pl.active, self.bonded, pl.level, v_prev, vmid, b.amax_p, b.fnmax_p,
            b.platen_work, b.area, b.shape_ptr, b.shape_xy, th, *lu, pl.friction,
            b.fixed, b.prescribed, b.group, *self.group_tables, pscale, b.w_external,
            b.mass, b.inertia, b.radius, g[0], g[1], m.alpha, dt, b.position, b.angle, b.rot, b.velocity,
            b.angular_velocity, self.ref_position, self.ref_angle, self.moved, b.e_damping, b.w_gravity,
            b.w_contact, self.step_count == 0, tforce, ttorque, tplaten, self.work)
        pl.level += dt * v_next
        pl.velocity[:] = v_next
        self.time = t_now + dt
        self.step_count += 1
        if tally:
            self.tally_step = self.step_count
        timers["integration"] += time.perf_counter() - t3
        self.check_and_rebuild(dmax, worst, worst_c, worst_p)

    def check_and_rebuild(self, dmax, worst, worst_c, worst_p):
        """Blow-up checks and the rebuild decision, agreed by every rank in one reduction."""
        b, f = self.model.blocks, self.model.ifaces
        bad = 0.0 if math.isfinite(dmax) else 1.0
        ratio = max(worst, worst_p)
        flags = global_max_array(self.comm, np.array([bad, ratio, dmax if bad == 0.0 else 0.0]))
        limit = self.job.solver.max_overlap
        if flags[0] > 0 or flags[1] > limit:
            msg = ""
            if bad:
                idx = np.nonzero(~np.isfinite(b.position[:b.n_owned]).all(axis=1)
                                 | ~np.isfinite(b.angle[:b.n_owned]))[0]
                msg = (f"step {self.step_count}: the state of block(s) "
                       f"{', '.join(str(int(b.gid[i])) for i in idx[:10])} is no longer finite "
                       f"(time step {self.model.dt:.3g} s too large?)")
            elif ratio > limit and ratio == flags[1]:
                if worst >= worst_p and worst_c >= 0:
                    names = f"blocks {int(b.gid[self.ca[worst_c]])} and {int(b.gid[self.cb[worst_c]])}"
                elif worst >= worst_p:
                    k = -1 - worst_c
                    names = f"blocks {int(f.gid_a[k])} and {int(f.gid_b[k])} (cracked interface {int(f.gid[k])})"
                else:
                    names = "a block and a platen"
                msg = (f"step {self.step_count}: {names} overlap by {ratio:.0%} of a block's area (limit "
                       f"[solver] max_overlap = {limit}); the run is blowing up or loading too fast")
            raise SimulationError(mpi.first_message(self.comm, msg) or f"step {self.step_count}: blow-up")
        # rebuilds happen at the start of the next step, so that this step's forces and
        # energies stay readable for sampling; 0.4 skin leaves a margin for that step
        if flags[2] > 0.4 * self.skin:
            self.rebuild_pending = True
        par = self.job.parallel
        if self.size > 1 and par.rebalance_threshold > 0 and self.step_count % par.rebalance_interval == 0:
            self.maybe_rebalance()

    def check_domain(self):
        """Stop (on every rank) when an owned block has left the domain (collective)."""
        b = self.model.blocks
        p = b.position[:b.n_owned]
        lo, hi = self.domain[:2], self.domain[2:]
        out = np.nonzero(~((p >= lo) & (p <= hi)).all(axis=1))[0]
        if global_max_array(self.comm, np.array([float(len(out))]))[0] == 0:
            return
        msg = ", ".join(f"{int(b.gid[i])} at ({p[i, 0]:.3g}, {p[i, 1]:.3g}) m" for i in out[:5])
        msgs = mpi.allgather(self.comm, msg)
        raise SimulationError(
            f"step {self.step_count}: block(s) {'; '.join(x for x in msgs if x)} left the domain "
            f"[{lo[0]:.3g}, {hi[0]:.3g}] x [{lo[1]:.3g}, {hi[1]:.3g}] m ([solver] domain_margin = "
            f"{self.job.solver.domain_margin}): the run is blowing up or a fragment was thrown off")

    # ----------------------------------------------------------------- events
    def record_failures(self, n_new):
        """Turn this step's spring failures into events (on the rank that owns block A)."""
        m = self.model
        b, f = m.blocks, m.ifaces
        it = np.empty(n_new, dtype=np.int64)
        sp = np.empty(n_new, dtype=np.int64)
        sh = np.empty(n_new, dtype=np.int64)
        xy = np.empty((n_new, 2))
        cnt = collect_failures(self.new_failed, self.new_shear, f.ia, f.rho_a, f.tangent, f.width, self.nsp,
                               b.position, b.angle, it, sp, sh, xy)
        assert cnt == n_new
        ev = self.events
        step, t = self.step_count + 1, self.time
        all_mask = (1 << self.nsp) - 1
        cracked = sorted(set(int(k) for k in it if f.failed[k] == all_mask))
        if cracked:
            self.cracked = np.concatenate([self.cracked, np.array(cracked, dtype=np.int64)])
        no = b.n_owned
        for j in range(cnt):
            if f.ia[it[j]] >= no:
                continue
            for key, val in zip(EVENT_KEYS, (step, t, int(f.gid[it[j]]), int(sp[j]), xy[j, 0], xy[j, 1],
                                             int(sh[j]), 0)):
                ev[key].append(val)
        for k in cracked:
            a = f.ia[k]
            if a >= no:
                continue
            c, s = math.cos(b.angle[a]), math.sin(b.angle[a])
            x = b.position[a, 0] + c * f.rho_a[k, 0] - s * f.rho_a[k, 1]
            y = b.position[a, 1] + s * f.rho_a[k, 0] + c * f.rho_a[k, 1]
            for key, val in zip(EVENT_KEYS, (step, t, int(f.gid[k]), -1, x, y, 1 if f.mode[k] == 3 else 0, 1)):
                ev[key].append(val)

    # ----------------------------------------------------------------- sampling
    def sample(self) -> dict:
        """Global history values at the current step (collective)."""
        m, job = self.model, self.job
        b, f, pl = m.blocks, m.ifaces, m.platens
        no = b.n_owned
        ke = self.kinetic_energies()
        canon = self.canonical
        pf = self.tallied("plat_force")
        bond_fy = [-self.pair_force[idx, 1] for idx in self.platen_iface]
        bond_fx = [-self.pair_force[idx, 0] for idx in self.platen_iface]
        all_mask = (1 << self.nsp) - 1
        touching = float(np.count_nonzero((self.cand_amax > 0) & (self.ca < no))
                         + np.count_nonzero((f.contact_amax[self.cracked] > 0) & canon[self.cracked]))
        bonded = self.bonded[:no] == 1  # the platens' work on these went through their bonds
        cols = [
            ke, self.pair_energy[canon], b.e_damping[:no], f.fracture_energy[canon],
            b.w_contact[:no], b.platen_work[:no][~bonded], b.platen_work[:no][bonded],
            b.w_gravity[:no], pf[:, 1], bond_fy[0], pf[:, 3], bond_fy[1],
            pf[:, 0], bond_fx[0], pf[:, 2], bond_fx[1],
            failed_count(f.failed[canon]).astype(float), (f.failed[canon] == all_mask).astype(float),
            np.array([touching]),
        ]
        groups = m.groups
        nb = len(cols)
        if groups:
            cols += self.group_columns()
        sums = exact_sums(self.comm, cols)
        (ke, e_el, e_damp, e_frac, w_c, w_pc, w_pb, w_g, fyb_c, fyb_b, fyt_c, fyt_b, fxb_c, fxb_b, fxt_c, fxt_b,
         nfail, ncrack, ntouch) = sums[:nb]
        platen_work = w_pc + w_pb
        contact_energy = w_pc - w_c
        dissipated = e_damp + e_frac + contact_energy
        w_in = platen_work + w_g
        extra = {}
        if groups:
            w_ext = sums[nb]
            w_in = w_in + w_ext
            extra["group_work"] = w_ext
            for j, g in enumerate(groups):
                fx, fy, ux, uy = sums[nb + 1 + 4 * j:nb + 5 + 4 * j]
                extra.update({f"group_{g.name}_fx": fx, f"group_{g.name}_fy": fy,
                              f"group_{g.name}_ux": ux / g.count, f"group_{g.name}_uy": uy / g.count})
        if self.e0 is None:  # energy present at the start (initial velocities)
            self.e0 = ke if self.step_count == 0 else 0.0
        scale = abs(platen_work) + abs(w_g) + self.e0 + (abs(extra["group_work"]) if groups else 0.0)
        err = (w_in + self.e0 - ke - e_el - dissipated) / scale if scale > 0 else 0.0
        force_bottom = (fyb_c + fyb_b)
        force_top = -(fyt_c + fyt_b)
        sign = m.load_sign if m.load_sign != 0 else 1.0
        stress = sign * 0.5 * (force_bottom + force_top) / (m.width * job.specimen.thickness)
        disp = pl.displacement * sign if pl.active else 0.0
        return dict(step=self.step_count, time=self.time, platen_displacement=disp, strain=disp / m.height,
                    stress=stress, force_top=sign * force_top, force_bottom=sign * force_bottom,
                    shear_top=fxt_c + fxt_b, shear_bottom=fxb_c + fxb_b, kinetic_energy=ke, elastic_energy=e_el,
                    dissipated_energy=dissipated, damping_energy=e_damp, fracture_energy=e_frac,
                    contact_energy=contact_energy, platen_work=platen_work, gravity_work=w_g,
                    energy_error=err, failed_springs=nfail, cracked_interfaces=ncrack,
                    contacts=ntouch, platen_speed=self.platen_speed_at(self.time) if pl.active else 0.0,
                    kinetic_ratio=ke / e_el if e_el > 0 else 0.0, **extra)

    def group_columns(self) -> list:
        """Per-block columns of the group sums, for `exact_sums`: the work of the conditions, then per
        group the reaction (fx, fy) and the displacement (ux, uy) summed over its owned blocks.

        The reaction of a fixed or velocity group is the force its support exerts on the specimen,
        -(bond + contact + gravity forces on its blocks) (quasi-static: the blocks' own inertia is
        left out); that of a force group is the applied force."""
        b, job = self.model.blocks, self.job
        no = b.n_owned
        grp = b.group[:no]
        g = job.solver.gravity
        force = self.tallied("force")
        cols = [b.w_external[:no]]
        for j, info in enumerate(self.model.groups):
            idx = np.nonzero(grp == j)[0]
            if info.kind == "force":
                share = b.mass[idx] / info.mass  # as the integrator splits the group's force
                fx, fy = share * info.force[0], share * info.force[1]
            else:  # a free component has no reaction
                comp = job.groups[j].components
                fx = -(force[idx, 0] + b.mass[idx] * g[0]) if "x" in comp else np.zeros(len(idx))
                fy = -(force[idx, 1] + b.mass[idx] * g[1]) if "y" in comp else np.zeros(len(idx))
            cols += [fx, fy, b.position[idx, 0] - b.origin[idx, 0], b.position[idx, 1] - b.origin[idx, 1]]
        return cols

    # ----------------------------------------------------------------- the run
    def run(self):
        job = self.job
        out, sol = job.output, job.solver
        t_start = time.perf_counter()
        history = self.history
        fresh = self.step_count == 0
        if fresh:
            self.sampled(history, self.sample())
            if self.writer:
                self.writer.frame(self, self.last_sample)
        else:
            self.last_sample = {key: history[key][-1] for key in self.history_fields}
            if self.writer:
                self.writer.resume(self)
        last_ckpt_step, last_ckpt_wall = self.step_count, t_start
        adaptive = job.loading.control == "adaptive"
        every = job.loading.control_every
        while True:
            n = self.step_count + 1
            self.step(tally=n % out.history_every == 0 or n >= sol.max_steps or (adaptive and n % every == 0))
            sampled = self.step_count % out.history_every == 0 or self.step_count >= sol.max_steps
            if adaptive and self.step_count % every == 0:
                # the history row keeps the speed that led to it; the new speed acts from the next step
                if sampled:
                    s = self.sample()
                    self.control(s["kinetic_energy"], s["elastic_energy"])
                else:
                    self.control(*self.control_energies())
            if sampled:
                if not (adaptive and self.step_count % every == 0):
                    s = self.sample()
                self.sampled(history, s)
                t0 = time.perf_counter()
                if self.writer and out.frames:
                    due = (out.frame_strain > 0 and s["strain"] >= self.next_frame_strain)
                    if due:
                        while self.next_frame_strain <= s["strain"]:
                            self.next_frame_strain += out.frame_strain
                    if out.frame_every and self.step_count % out.frame_every < out.history_every:
                        due = True
                    # frames around events: the first crack, and just past the peak
                    if s["cracked_interfaces"] > 0 and not self.framed_first_crack:
                        self.framed_first_crack = due = True
                    if (self.peak_stress > 0 and s["stress"] < 0.98 * self.peak_stress
                            and self.framed_peak_step != self.step_at_peak):
                        self.framed_peak_step = self.step_at_peak
                        due = True
                    if due:
                        self.writer.frame(self, s)
                self.timers["output"] += time.perf_counter() - t0
                if self.progress:
                    self.progress(self, s)
                reason = self.stop_check(s)
                # signals and wall-clock checkpoints: one agreed decision for all ranks
                now = time.perf_counter()
                flags = global_max_array(self.comm, np.array([
                    1.0 if (self.stop_requested and self.stop_requested()) else 0.0, now - last_ckpt_wall]))
                if not reason and flags[0] > 0:
                    reason = "signal"
                if self.checkpointer and not reason:
                    by_steps = out.checkpoint_every and self.step_count - last_ckpt_step >= out.checkpoint_every
                    by_wall = out.checkpoint_minutes and flags[1] >= 60.0 * out.checkpoint_minutes
                    if by_steps or by_wall:
                        self.checkpointer(self)
                        last_ckpt_step, last_ckpt_wall = self.step_count, time.perf_counter()
                if reason:
                    self.stop_reason = reason
                    break
        self.wall = time.perf_counter() - t_start
        return history

    def sampled(self, history, s):
        for key in self.history_fields:
            history[key].append(s[key])
        self.last_sample = s
        if s["stress"] > self.peak_stress:
            self.peak_stress, self.strain_at_peak, self.step_at_peak = s["stress"], s["strain"], s["step"]
        ref = max(s["platen_work"] + s["gravity_work"] + s.get("group_work", 0.0), 0.0) + s["elastic_energy"]
        if s["kinetic_energy"] > 10.0 * ref and s["kinetic_energy"] > 1e-12 and s["step"] > 100:
            raise SimulationError(f"step {s['step']}: kinetic energy {s['kinetic_energy']:.3g} J runs away "
                                  f"(ten times the work put in, {ref:.3g} J; fastest {self.fastest_block()}): "
                                  f"the run is unstable")

    def fastest_block(self) -> str:
        """'block <gid> (<KE> J)' of the block with the largest kinetic energy (collective)."""
        b = self.model.blocks
        no = b.n_owned
        ke = self.kinetic_energies()
        i = int(np.argmax(ke)) if no else -1
        mine = (float(ke[i]), int(b.gid[i])) if no else (-1.0, -1)
        ke, gid = max(mpi.allgather(self.comm, mine))
        return f"block {gid} ({ke:.3g} J)"

    def stop_check(self, s) -> str:
        load, sol = self.job.loading, self.job.solver
        if self.step_count >= sol.max_steps:
            return "max_steps"
        if self.model.platens.active:
            if s["strain"] >= load.max_strain:
                return "max_strain"
            if (load.stop_fraction > 0 and self.peak_stress > 0 and s["strain"] > self.strain_at_peak
                    and s["stress"] < load.stop_fraction * self.peak_stress):
                return "softened"
        return ""

    # ----------------------------------------------------------------- results
    def _gather(self, parts, root_only):
        if self.comm is None:
            return parts
        allp = mpi.gather(self.comm, parts) if root_only else mpi.allgather(self.comm, parts)
        if allp is None:
            return None
        return tuple(np.concatenate([p[i] for p in allp]) for i in range(len(parts)))

    def gathered_state(self, root_only=False):
        """(gid, position, angle, velocity, angular_velocity) of all blocks, sorted by gid.

        Collective; with ``root_only`` only rank 0 gets the arrays (others get None)."""
        b = self.model.blocks
        no = b.n_owned
        parts = self._gather((b.gid[:no], b.position[:no], b.angle[:no], b.velocity[:no],
                              b.angular_velocity[:no]), root_only)
        if parts is None:
            return None
        order = np.argsort(parts[0], kind="stable")
        return tuple(p[order] for p in parts)

    def gathered_events(self, start: int, root_only=True):
        """Events recorded since index ``start`` of this rank's list, from all ranks, in
        canonical order (step, interface, kind, spring). Returns (dict, new start)."""
        ev = self.events
        n = len(ev["step"])
        parts = tuple(np.asarray(ev[k][start:n], dtype=EVENT_TYPES[k]) for k in EVENT_KEYS)
        parts = self._gather(parts, root_only)
        if parts is None:
            return None, n
        order = np.lexsort((parts[3], parts[7], parts[2], parts[0]))
        return {k: p[order] for k, p in zip(EVENT_KEYS, parts)}, n

    def state_sha256(self) -> str:
        gid, pos, ang, vel, om = self.gathered_state()
        rows = np.column_stack([pos[:, 0], pos[:, 1], ang, vel[:, 0], vel[:, 1], om]).astype("<f8")
        return hashlib.sha256(np.ascontiguousarray(rows).tobytes()).hexdigest()

