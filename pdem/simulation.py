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

from .errors import SimulationError
from .kernels.contacts import (build_candidates, candidate_gaps, compute_contact_forces, compute_crack_contacts,
                               compute_platen_contacts)
from .kernels.geometry import MAXV
from .kernels.motion import gather_forces, integrate_central_difference, kinetic_energy
from .kernels.springs import collect_failures, compute_interface_forces
from .model import build_model, interface_adjacency
from .parallel.reduce import exact_sums, global_max
from .state import BOTTOM, TOP

HISTORY_FIELDS = (
    "step", "time", "platen_displacement", "strain", "stress", "force_top", "force_bottom", "shear_top",
    "shear_bottom", "kinetic_energy", "elastic_energy", "dissipated_energy", "damping_energy",
    "fracture_energy", "contact_energy", "platen_work", "gravity_work", "energy_error", "failed_springs",
    "cracked_interfaces", "contacts",
)
PHASES = ("ghosts", "interfaces", "contacts", "integration", "detection", "output")


class Simulation:
    """A run of one job on a communicator (``comm=None`` or size 1: serial)."""

    def __init__(self, job, comm=None, writer=None, progress=None, assembly=None):
        self.job = job
        self.comm = comm
        self.rank = 0 if comm is None else comm.rank
        self.size = 1 if comm is None else comm.size
        self.writer = writer
        self.progress = progress
        self.timers = defaultdict(float)
        t0 = time.perf_counter()
        self.model = build_model(job, assembly)
        self.timers["setup"] += time.perf_counter() - t0
        m = self.model
        b, f = m.blocks, m.ifaces
        n, k = b.n, f.n
        self.nsp = job.material.springs_per_interface
        self.step_count = 0
        self.time = 0.0
        # per-interface work arrays
        self.pair_force = np.zeros((k, 2))
        self.pair_ta = np.zeros(k)
        self.pair_tb = np.zeros(k)
        self.pair_energy = np.zeros(k)
        self.pair_pwork = np.zeros(k)
        self.iface_platen_work = np.zeros(k)
        self.fracture_energy = np.zeros(k)
        self.new_failed = np.zeros(k, dtype=np.int32)
        self.new_shear = np.zeros(k, dtype=np.int32)
        # per-block work arrays and accumulators
        self.force = np.zeros((n, 2))
        self.torque = np.zeros(n)
        self.force_c = np.zeros((n, 2))
        self.torque_c = np.zeros(n)
        self.plat_force = np.zeros((n, 4))
        self.plat_torque = np.zeros(n)
        self.plat_pwork = np.zeros(n)
        self.block_platen_work = np.zeros(n)
        self.amax_p = np.zeros((n, 2))
        self.fnmax_p = np.zeros((n, 2))
        self.e_damping = np.zeros(n)
        self.w_gravity = np.zeros(n)
        self.w_contact = np.zeros(n)
        self.ke = np.zeros(n)
        self.rot = np.column_stack([np.cos(b.angle), np.sin(b.angle)])
        self.cracked = np.nonzero(f.mode >= 2)[0].astype(np.int64)
        self.bonded = np.zeros(n, dtype=np.int8)
        self.bonded[f.ia[f.ib < 0]] = 1
        self.work = np.zeros((4, MAXV, 2))
        self.adj = interface_adjacency(f.ia, f.ib, f.gid_a, f.gid_b, b.n_owned, len(b.gid))
        self.platen_iface = [np.nonzero(f.ib == -1 - p)[0] for p in (BOTTOM, TOP)]
        self.skin = job.contact.skin * m.mean_size
        self.cand_key = np.zeros(0, dtype=np.int64)
        self.cand_amax = np.zeros(0)
        self.cand_fnmax = np.zeros(0)
        self.rebuilds = 0
        self.n_touch = 0
        self.rebuild_candidates()
        # loading state
        self.peak_stress = 0.0
        self.strain_at_peak = 0.0
        self.step_at_peak = 0
        self.last_sample = None
        self.events = {key: [] for key in ("step", "time", "interface", "spring", "x", "y", "mode", "kind")}
        self.n_events = 0
        self.stop_reason = ""

    # ----------------------------------------------------------------- candidates
    def rebuild_candidates(self):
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
        ngl = len(b.gid)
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
            p = np.searchsorted(self.cand_key, key)
            p = np.minimum(p, len(self.cand_key) - 1)
            same = self.cand_key[p] == key
            amax[same] = self.cand_amax[p[same]]
            fnmax[same] = self.cand_fnmax[p[same]]
        self.ca, self.cb, self.cand_key = ca, cb, key
        self.cand_amax, self.cand_fnmax = amax, fnmax
        self.cand_gap = np.empty(m)
        candidate_gaps(ca, cb, b.position, self.rot, b.shape_ptr, b.shape_xy, self.cand_gap, self.work)
        self.moved = np.zeros(b.n)
        self.c_force = np.zeros((m, 2))
        self.c_ta = np.zeros(m)
        self.c_tb = np.zeros(m)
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
        self.cadj = (ptr, pairs[order].astype(np.int64), sides[order])
        self.ref_position = b.position.copy()
        self.ref_angle = b.angle.copy()
        self.rebuilds += 1
        self.timers["detection"] += time.perf_counter() - t0

    # ----------------------------------------------------------------- loading
    def platen_speed_at(self, t: float) -> float:
        m = self.model
        ramp = self.job.loading.ramp_time
        s = m.platen_speed * (min(1.0, t / ramp) if ramp > 0 else 1.0)
        return s

    def platen_velocities(self, t: float) -> np.ndarray:
        """Vertical velocities of (bottom, top) at time t [m/s]."""
        s = 0.5 * self.platen_speed_at(t) * self.model.load_sign
        return np.array([s, -s])

    # ----------------------------------------------------------------- one step
    def step(self):
        m, job = self.model, self.job
        b, f, pl = m.blocks, m.ifaces, m.platens
        dt = m.dt
        timers = self.timers
        mat, con = job.material, job.contact
        t_now = self.time
        v_prev = self.platen_velocities(t_now - 0.5 * dt) if t_now > 0 else np.zeros(2)
        v_next = self.platen_velocities(t_now + 0.5 * dt)
        vmid = 0.5 * (v_prev + v_next)

        t0 = time.perf_counter()
        # ghosts: nothing to exchange on one strip
        t1 = time.perf_counter()
        n_new = compute_interface_forces(
            f.ia, f.ib, f.rho_a, f.rho_b, f.tangent, f.width, f.kn, f.ks, f.breakable, f.failed, f.mode,
            f.fres, f.fres_pending, b.position, self.rot, pl.level, vmid, self.nsp, job.specimen.thickness,
            mat.tensile_strength, mat.cohesion, mat.friction, dt, self.pair_force, self.pair_ta, self.pair_tb,
            self.pair_energy, self.pair_pwork, self.fracture_energy, self.new_failed, self.new_shear)
        self.iface_platen_work += self.pair_pwork
        if n_new:
            self.record_failures(n_new)
        t2 = time.perf_counter()
        th, lu = job.specimen.thickness, (con.a1, con.a2, con.reference_length, con.unloading_factor)
        n_touch, worst, worst_c = compute_contact_forces(
            self.ca, self.cb, self.cand_gap, self.moved, self.cand_amax, self.cand_fnmax, b.position, self.rot, b.velocity,
            b.angular_velocity, b.radius, b.area, b.shape_ptr, b.shape_xy, th, *lu, con.friction,
            self.c_force, self.c_ta, self.c_tb, self.work)
        n_crack, worst_k_ratio, worst_k = compute_crack_contacts(
            self.cracked, f.ia, f.ib, f.contact_amax, f.contact_fnmax, f.fres, f.fres_pending, b.position,
            self.rot, b.velocity, b.angular_velocity, b.radius, b.area, b.shape_ptr, b.shape_xy, th, *lu,
            con.friction, self.pair_force, self.pair_ta, self.pair_tb, self.work)
        self.n_touch = n_touch + n_crack
        if worst_k_ratio > worst:
            worst, worst_c = worst_k_ratio, -1 - worst_k
        if pl.active:
            worst_p = compute_platen_contacts(
                b.n_owned, b.position, self.rot, b.velocity, b.angular_velocity, b.radius, b.area, b.shape_ptr,
                b.shape_xy, self.bonded, pl.level, v_prev, vmid, self.amax_p, self.fnmax_p,
                job.specimen.thickness, con.a1, con.a2, con.reference_length, con.unloading_factor, pl.friction,
                dt, self.plat_force, self.plat_torque, self.plat_pwork, self.work)
            self.block_platen_work += self.plat_pwork
        else:
            worst_p = 0.0
        t3 = time.perf_counter()
        gather_forces(b.n_owned, *self.adj, f.mode, self.pair_force, self.pair_ta, self.pair_tb, *self.cadj, self.c_force,
                      self.c_ta, self.c_tb, self.plat_force, self.plat_torque, self.force, self.torque,
                      self.force_c, self.torque_c)
        g = job.solver.gravity
        dmax = integrate_central_difference(
            b.n_owned, b.fixed, b.mass, b.inertia, b.radius, self.force, self.torque, self.force_c,
            self.torque_c, g[0], g[1], m.alpha, dt, b.position, b.angle, self.rot, b.velocity, b.angular_velocity,
            self.ref_position, self.ref_angle, self.moved, self.e_damping, self.w_gravity, self.w_contact)
        pl.level += dt * v_next
        pl.velocity[:] = v_next
        self.time = t_now + dt
        self.step_count += 1
        t4 = time.perf_counter()
        timers["ghosts"] += t1 - t0
        timers["interfaces"] += t2 - t1
        timers["contacts"] += t3 - t2
        timers["integration"] += t4 - t3
        # checks
        if not math.isfinite(dmax):
            bad = np.nonzero(~np.isfinite(b.position).all(axis=1) | ~np.isfinite(b.angle))[0]
            raise SimulationError(f"step {self.step_count}: the state of block(s) "
                                  f"{', '.join(str(int(b.gid[i])) for i in bad[:10])} is no longer finite "
                                  f"(time step {dt:.3g} s too large?)")
        if max(worst, worst_p) > job.solver.max_overlap:
            if worst >= worst_p and worst_c >= 0:
                names = f"blocks {int(b.gid[self.ca[worst_c]])} and {int(b.gid[self.cb[worst_c]])}"
            elif worst >= worst_p:
                k = -1 - worst_c
                names = f"blocks {int(f.gid_a[k])} and {int(f.gid_b[k])} (cracked interface {int(f.gid[k])})"
            else:
                names = "a block and a platen"
            raise SimulationError(f"step {self.step_count}: {names} overlap by {max(worst, worst_p):.0%} of a "
                                  f"block's area (limit [solver] max_overlap = {job.solver.max_overlap}); "
                                  "the run is blowing up or loading too fast")
        if global_max(self.comm, dmax) > 0.5 * self.skin:
            self.rebuild_candidates()

    # ----------------------------------------------------------------- events
    def record_failures(self, n_new):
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
        for j in range(cnt):
            for key, val in zip(("step", "time", "interface", "spring", "x", "y", "mode", "kind"),
                                (step, t, int(f.gid[it[j]]), int(sp[j]), xy[j, 0], xy[j, 1], int(sh[j]), 0)):
                ev[key].append(val)
        for k in cracked:
            a = f.ia[k]
            c, s = math.cos(b.angle[a]), math.sin(b.angle[a])
            x = b.position[a, 0] + c * f.rho_a[k, 0] - s * f.rho_a[k, 1]
            y = b.position[a, 1] + s * f.rho_a[k, 0] + c * f.rho_a[k, 1]
            for key, val in zip(("step", "time", "interface", "spring", "x", "y", "mode", "kind"),
                                (step, t, int(f.gid[k]), -1, x, y, 1 if f.mode[k] == 3 else 0, 1)):
                ev[key].append(val)
        self.n_events += cnt + len(cracked)

    # ----------------------------------------------------------------- sampling
    def sample(self) -> dict:
        """Global history values at the current step (collective)."""
        m, job = self.model, self.job
        b, f, pl = m.blocks, m.ifaces, m.platens
        no = b.n_owned
        kinetic_energy(no, b.mass, b.inertia, b.velocity, b.angular_velocity, self.ke)
        owned_pair = f.ia < no
        bond_fy = [-self.pair_force[idx, 1] for idx in self.platen_iface]
        bond_fx = [-self.pair_force[idx, 0] for idx in self.platen_iface]
        all_mask = (1 << self.nsp) - 1
        failed_springs = _popcount(f.failed[owned_pair]).astype(float)
        cols = [
            self.ke[:no], self.pair_energy[owned_pair], self.e_damping[:no], self.fracture_energy[owned_pair],
            self.w_contact[:no], self.block_platen_work[:no], self.iface_platen_work[owned_pair],
            self.w_gravity[:no], self.plat_force[:no, 1], bond_fy[0], self.plat_force[:no, 3], bond_fy[1],
            self.plat_force[:no, 0], bond_fx[0], self.plat_force[:no, 2], bond_fx[1], failed_springs,
            (f.failed[owned_pair] == all_mask).astype(float),
        ]
        (ke, e_el, e_damp, e_frac, w_c, w_pc, w_pb, w_g, fyb_c, fyb_b, fyt_c, fyt_b, fxb_c, fxb_b, fxt_c, fxt_b,
         nfail, ncrack) = exact_sums(self.comm, cols)
        platen_work = w_pc + w_pb
        contact_energy = w_pc - w_c
        dissipated = e_damp + e_frac + contact_energy
        w_in = platen_work + w_g
        err = (w_in - ke - e_el - dissipated) / max(abs(platen_work) + abs(w_g), 1e-300)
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
                    energy_error=err if w_in != 0 else 0.0, failed_springs=nfail, cracked_interfaces=ncrack,
                    contacts=float(self.n_touch))

    # ----------------------------------------------------------------- the run
    def run(self):
        job, m = self.job, self.model
        load, out, sol = job.loading, job.output, job.solver
        t_start = time.perf_counter()
        history = self.history = {key: [] for key in HISTORY_FIELDS}
        next_frame_strain = out.frame_strain
        self.sampled(history, self.sample())
        if self.writer:
            self.writer.frame(self, self.last_sample)
        while True:
            self.step()
            if self.step_count % out.history_every == 0 or self.step_count >= sol.max_steps:
                s = self.sample()
                self.sampled(history, s)
                t0 = time.perf_counter()
                if self.writer and out.frames:
                    due = (out.frame_strain > 0 and s["strain"] >= next_frame_strain)
                    if due:
                        while next_frame_strain <= s["strain"]:
                            next_frame_strain += out.frame_strain
                    if out.frame_every and self.step_count % out.frame_every < out.history_every:
                        due = True
                    if due:
                        self.writer.frame(self, s)
                self.timers["output"] += time.perf_counter() - t0
                if self.progress:
                    self.progress(self, s)
                reason = self.stop_check(s)
                if reason:
                    self.stop_reason = reason
                    break
        self.wall = time.perf_counter() - t_start
        return history

    def sampled(self, history, s):
        for key in HISTORY_FIELDS:
            history[key].append(s[key])
        self.last_sample = s
        if s["stress"] > self.peak_stress:
            self.peak_stress, self.strain_at_peak, self.step_at_peak = s["stress"], s["strain"], s["step"]
        ref = max(s["platen_work"] + s["gravity_work"], 0.0) + s["elastic_energy"]
        if s["kinetic_energy"] > 10.0 * ref and s["kinetic_energy"] > 1e-12 and s["step"] > 100:
            raise SimulationError(f"step {s['step']}: kinetic energy {s['kinetic_energy']:.3g} J runs away "
                                  f"(ten times the work put in, {ref:.3g} J): the run is unstable")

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
    def gathered_state(self):
        """(gid, position, angle, velocity, angular_velocity) of all blocks sorted by gid, on every rank."""
        b = self.model.blocks
        no = b.n_owned
        parts = (b.gid[:no], b.position[:no], b.angle[:no], b.velocity[:no], b.angular_velocity[:no])
        if self.size > 1:
            allp = self.comm.allgather(parts)
            parts = tuple(np.concatenate([p[i] for p in allp]) for i in range(5))
        order = np.argsort(parts[0], kind="stable")
        return tuple(p[order] for p in parts)

    def state_sha256(self) -> str:
        gid, pos, ang, vel, om = self.gathered_state()
        rows = np.column_stack([pos[:, 0], pos[:, 1], ang, vel[:, 0], vel[:, 1], om]).astype("<f8")
        return hashlib.sha256(np.ascontiguousarray(rows).tobytes()).hexdigest()


def _popcount(a):
    a = a.astype(np.uint32)
    c = np.zeros(a.shape, dtype=np.int64)
    while np.any(a):
        c += (a & 1).astype(np.int64)
        a >>= 1
    return c
