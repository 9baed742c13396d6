"""The time loop: one `step()` is a short, ordered list of timed phases.

    (rebuild if due) -> start the ghost exchange -> interior interfaces -> interior contacts
    -> finish the exchange -> interfaces and contacts with a ghost -> crack contacts
    -> integrate (`advance_blocks`: platen contacts, force sums, motion) -> platens
    -> checks -> (in `run`) history, control, frames, checkpoints

A single-rank run is the one-strip case: there are no ghosts and the exchange is empty.
Global quantities (platen forces, energies) are reduced with exact summation, so they do
not depend on how blocks are spread over ranks. The rest of the driver is in pdem/run/:
decomposition (strips, localisation, migration, re-cutting), detection (the candidate
list), loading (the platen speed), sampling (history rows, stop checks), events and
gather (gathers in gid order, the state digest).
"""

from __future__ import annotations

import math
import os
import time
from collections import defaultdict

import numpy as np

from .. import memory
from . import decomposition, sampling
from .detection import empty_history, rebuild_contacts
from .events import record_failures
from .gather import gathered_events, gathered_state, state_sha256
from .loading import SpeedControl, lateral_setting
from .record import Record
from .sampling import HISTORY_FIELDS
from ..errors import InputError, SimulationError
from ..fields import GAUGE_LEFT, GAUGE_RIGHT
from ..state.gauges import history_fields as gauge_history_fields
from ..state.groups import history_fields as group_history_fields, tables as group_tables
from ..io.restart import load_checkpoint
from ..io.snapshot import Snapshot
from ..kernels.contacts import bind_contact_forces, bind_crack_contacts, contact_kernels
from ..kernels.geometry import MAXV
from ..kernels.motion import advance_kernel, bind_advance_blocks
from ..kernels.springs import LAWS, bind_interface_forces, interface_kernel
from ..parallel import comm as mpi
from ..state.arrays import EVENT_KEYS, EVENT_TYPES  # noqa: F401 (EVENT_TYPES)
from ..checks.model import time_step_errors
from .accounting import array_bytes
from .mesh_setup import distributed_setup, distributed_specimen
from .validate import build_checked_model

__all__ = ["Simulation", "HISTORY_FIELDS", "EVENT_KEYS", "EVENT_TYPES"]


class Simulation:
    """A run of one job on a communicator (``comm=None`` or size 1: one strip). ``model``: an
    already built model of the job (`model.build_model`), else it is built here.
    ``checkpoint``: continue from a checkpoint.h5 (its path, or what `io.restart.load_checkpoint`
    read of it for this communicator); the model is then the checkpoint's (no specimen is built).
    ``setup``: this rank's part of a tiled specimen or a converted mesh
    (`run.mesh_setup.distributed_setup` on this communicator), placed in its strips already."""

    def __init__(self, job, comm=None, writer=None, progress=None, assembly=None, checkpoint=None, model=None,
                 setup=None):
        self.job = job
        self.comm = mpi.normalise(comm)
        self.rank = mpi.rank(self.comm)
        self.size = mpi.size(self.comm)
        self.writer = writer
        self.progress = progress
        self.timers = defaultdict(float)
        self.phases = memory.NO_PHASES  # peak RSS per phase: `api.run` gives it a `memory.Phases`
        t0 = time.perf_counter()
        if isinstance(checkpoint, (str, os.PathLike)):
            checkpoint = load_checkpoint(os.fspath(checkpoint), self.comm, job)
        if setup is None and model is None and checkpoint is None and assembly is None:
            if distributed_specimen(job):  # tiled, or a converted mesh
                setup = distributed_setup(job, self.comm)
        if setup is not None:
            model = setup.model
        if model is None and checkpoint is not None:
            model = checkpoint.model
            errors = time_step_errors(job, model)
            if errors:
                raise InputError(errors)
        self.model = model if model is not None else build_checked_model(job, assembly)
        m = self.model
        self.nsp = job.material.springs_per_interface
        self.step_count = 0
        self.time = 0.0
        self.skin = job.contact.skin * m.mean_size
        x0, y0, x1, y1 = m.bounds
        pad = job.solver.domain_margin * max(x1 - x0, y1 - y0)
        self.domain = np.array([x0 - pad, y0 - pad, x1 + pad, y1 + pad])
        self.work = np.zeros((4, MAXV, 2))
        self._none, self._none2, self._none4 = np.empty(0), np.empty((0, 2)), np.empty((0, 4))  # no tally
        self.rebuilds = 0
        self.rebalances = 0
        self.busy_at_balance = 0.0
        self.n_touch = 0
        self.n_global = (checkpoint.n_blocks if checkpoint is not None else setup.n_blocks if setup is not None
                         else len(m.blocks.block_id))
        self.rebuild_pending = False
        self.loading = SpeedControl(job.loading, m.platen_speed, m.load_sign, m.platens.active,
                                    lateral_setting(job, m.platen_speed, m.width, m.height))
        self.group_tables = group_tables(m.groups)
        # the history, peaks, frame schedule and crack events of this rank (`record.Record`)
        self.record = Record(HISTORY_FIELDS + group_history_fields(job.groups) + gauge_history_fields(job),
                             job.output.frame_strain)
        self.restored_plan = None  # (axis, cuts, halo) of the strips a restart read the checkpoint for
        self.contacts = None
        self.carried = None  # contact history (key, amax, fnmax, ut) for the first candidate list
        self.stick = job.contact.friction_model == "spring"  # contacts keep a tangential displacement
        if checkpoint is not None:
            self.restore(checkpoint)
        if setup is not None:
            self.restored_plan = (setup.axis, setup.cuts, setup.halo)
            self.carried = setup.contacts
        self.start_step = self.step_count
        # the blocks of the lateral gauge: of every block before the decomposition, or of this
        # rank's owned blocks of a restart, summed over the ranks
        gauge = m.blocks.gauge if checkpoint is None else m.blocks.gauge[:m.blocks.n_owned]
        counts = np.array([np.count_nonzero(gauge == GAUGE_LEFT), np.count_nonzero(gauge == GAUGE_RIGHT)], np.int64)
        if checkpoint is not None:
            counts = mpi.allreduce_sum(self.comm, counts)
        self.gauge_counts = setup.gauge_counts if setup is not None else (int(counts[0]), int(counts[1]))
        self.decompose()
        self.timers["setup"] += time.perf_counter() - t0
        self.stop_reason = ""
        self.stop_requested = None  # a callable returning True when a signal asks to stop
        self.checkpointer = None  # a callable writing checkpoint.h5 of a `Snapshot` (collective)

    # ----------------------------------------------------------------- checkpointed state
    def scalars(self) -> dict:
        """The run's scalar state, as a checkpoint stores it (`restore` reads it back)."""
        return {"step_count": self.step_count, "time": self.time, **self.record.scalars(), **self.loading.state}

    def snapshot(self) -> Snapshot:
        """The run as the writers read it now (`pdem.io.snapshot.Snapshot`; the arrays are the run's)."""
        return Snapshot(self.comm, self.job, self.model, self.contacts, self.n_global, self.step_count, self.nsp,
                        self.record.history, self.record.fields, self.record.events, self.record.event_log,
                        self.scalars())

    def restore(self, ck):
        """Take the run's scalars, history, events and contact history from a checkpoint
        (`io.restart.Restored`: the blocks and interfaces are already the model's), before
        decomposition."""
        a = ck.attrs
        missing = [key for key in self.scalars() if key not in a]
        if missing:
            raise InputError(f"checkpoint: no {', '.join(missing)} (not a checkpoint of this pdem)")
        self.step_count, self.time = int(a["step_count"]), float(a["time"])
        self.loading.state = a
        self.record.restore(a, ck.history, ck.events, ck.log)  # this rank's slab of the events
        self.carried = ck.contacts
        self.restored_plan = (ck.axis, ck.cuts, ck.halo)

    # ----------------------------------------------------------------- local arrays
    def decompose(self):
        """Cut the strips, keep this rank's blocks and interfaces, and build the candidate list."""
        m = self.model
        m.blocks, m.ifaces, self.strips = decomposition.decompose(self.comm, m, self.job, self.restored_plan)
        self.localize()
        history, self.carried = self.carried or empty_history(self.stick), None
        self.rebuild_candidates(history)

    def localize(self):
        """The `decomposition.Local` arrays of the local blocks and interfaces; call
        `rebuild_candidates` after it."""
        self.local = decomposition.localize(self.model.blocks, self.model.ifaces, self.n_global)
        self.set_tallies(self.step_count == 0, zero=True)  # before the first step no force acts yet

    def rebuild(self):
        """Verlet rebuild: move blocks to their owners (several ranks), then new candidates."""
        t0 = time.perf_counter()
        self.check_domain()
        history = None
        if self.size > 1:
            m = self.model
            m.blocks, m.ifaces, history = decomposition.migrate(self.strips, m.blocks, m.ifaces, self.contacts)
            self.localize()
        self.timers["migration"] += time.perf_counter() - t0
        self.rebuild_candidates(history)

    def rebuild_candidates(self, history=None):
        """A new candidate list (`detection.rebuild_contacts`), with the contact history
        ``history`` (key, amax, fnmax, ut) or the current list's; rebinds the kernels' arguments."""
        t0 = time.perf_counter()
        b, f, c = self.model.blocks, self.model.ifaces, self.contacts
        if history is None:
            history = (c.key, c.amax, c.fnmax, c.ut)
        self.contacts = rebuild_contacts(b, f, history, self.skin, self.n_global, self.work, self.stick)
        self.local.moved[:] = 0.0
        self.ref_position = b.position.copy()
        self.ref_angle = b.angle.copy()
        self.rebuilds += 1
        self.bind()
        self.timers["detection"] += time.perf_counter() - t0

    def bind(self):
        """The kernels' arguments that stay the same until the arrays are replaced (at
        localisation and each rebuild); `step` adds the per-step ones."""
        m, job = self.model, self.job
        b, f, pl, c = m.blocks, m.ifaces, m.platens, self.contacts
        th, con = job.specimen.thickness, job.contact
        law = (con.a1, con.a2, con.reference_length, con.unloading_factor)
        spring = con.friction_model == "spring"
        friction = (con.friction, spring, con.tangential_stiffness_ratio, m.dt)
        damping = (m.alpha, m.local_damping)
        pair = (self.local.pair_force, self.local.pair_ta, self.local.pair_tb)
        # the kernels compiled for this job's interface law, friction model and damping
        self.interface_forces = interface_kernel(LAWS[job.material.interface_law])
        self.contact_forces, self.crack_contacts = contact_kernels(spring)
        self.advance_blocks = advance_kernel(m.local_damping)
        self.bound = {
            "interfaces": bind_interface_forces(b, f, pl, self.nsp, th, job.material, m.dt, *pair,
                                                self.local.new_failed, self.local.new_shear),
            "contacts": bind_contact_forces(b, c, self.local.moved, th, law, friction, self.work),
            "cracks": bind_crack_contacts(b, f, th, law, friction, *pair, self.work, self.local.crack_hint),
            "motion": bind_advance_blocks(b, f, c, pl, self.local.adj, *pair, self.local.bonded, self.group_tables, th, law,
                                          friction[1:3], job.solver.gravity, damping, m.dt, self.ref_position,
                                          self.ref_angle, self.local.moved, self.work)}

    TALLIES = ("pair_energy", "force", "torque", "plat_force")

    def memory(self) -> dict:
        """Bytes of this rank's arrays, by part (`accounting.array_bytes`)."""
        tallies = [getattr(self, k) for k in self.TALLIES]
        skip = set(self.TALLIES) | {"contacts", "bound", "model", "strips", "record", "job", "local"}
        work = [v for k, v in vars(self).items() if k not in skip] + list(vars(self.local).values())
        return array_bytes(self.model, self.contacts, self.strips, tallies, work)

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

    def tallied(self, name: str) -> np.ndarray:
        """A tally of the state as it is (see `set_tallies`); an error if the last step did not fill it."""
        if self.tally_step != self.step_count:
            raise RuntimeError(f"Simulation.{name}: step {self.step_count} was taken with tally=False")
        return getattr(self, name)

    # ----------------------------------------------------------------- one step
    def step(self, tally: bool = True):
        """One time step of every block. ``tally``: also fill the arrays that only sampling
        reads (`set_tallies`); `run` asks for them only on the steps it samples."""
        m, job = self.model, self.job
        b, f, pl = m.blocks, m.ifaces, m.platens
        dt = m.dt
        timers = self.timers
        t_now = self.time
        if job.loading.control != "constant":  # the speed may have changed since the last half step
            v_prev = pl.velocity.copy() if t_now > 0 else np.zeros(2)
        else:
            v_prev = self.loading.velocities(t_now - 0.5 * dt) if t_now > 0 else np.zeros(2)
        v_next = self.loading.velocities(t_now + 0.5 * dt)
        vmid = 0.5 * (v_prev + v_next)
        if self.rebuild_pending:
            self.rebuild_pending = False
            self.rebuild()
            b, f = m.blocks, m.ifaces
        self.set_tallies(tally)
        # the tallies, or empty arrays that tell the kernels not to fill them
        energy, tforce, ttorque, tplaten = ((self.pair_energy, self.force, self.torque, self.plat_force) if tally
                                            else (self._none, self._none2, self._none, self._none4))
        bound, c = self.bound, self.contacts

        # interior pairs (both blocks owned) are computed while the ghost update is in flight
        t0 = time.perf_counter()
        reqs = self.strips.start_exchange(b, b.rot, self.local.moved)
        t1 = time.perf_counter()
        n_new = self.interface_forces(0, self.local.n_if_inner, vmid, energy, *bound["interfaces"])
        t2 = time.perf_counter()
        n_touch, worst, worst_c = self.contact_forces(0, c.n_inner, *bound["contacts"])
        t3 = time.perf_counter()
        self.strips.finish_exchange(reqs, b, b.rot, self.local.moved)
        t4 = time.perf_counter()
        if self.local.n_if_inner < f.n:
            n_new += self.interface_forces(self.local.n_if_inner, f.n, vmid, energy, *bound["interfaces"])
        if n_new:
            cracked = record_failures(self.record.events, b, f, self.local.new_failed, self.local.new_shear, self.nsp, n_new,
                                      self.step_count + 1, self.time)
            if len(cracked):
                self.local.cracked = np.concatenate([self.local.cracked, cracked])
        t5 = time.perf_counter()
        if c.n_inner < c.n:
            n2, w2, c2 = self.contact_forces(c.n_inner, c.n, *bound["contacts"])
            n_touch += n2
            if w2 > worst:
                worst, worst_c = w2, c2
        n_crack, worst_k_ratio, worst_k = self.crack_contacts(self.local.cracked, *bound["cracks"])
        self.n_touch = n_touch + n_crack
        if worst_k_ratio > worst:
            worst, worst_c = worst_k_ratio, -1 - worst_k
        t6 = time.perf_counter()
        timers["ghosts"] += (t1 - t0) + (t4 - t3)
        timers["interfaces"] += (t2 - t1) + (t5 - t4)
        timers["contacts"] += (t3 - t2) + (t6 - t5)
        t3 = time.perf_counter()
        ramp = job.loading.ramp_time
        pscale = min(1.0, (t_now + 0.5 * dt) / ramp) if ramp > 0 else 1.0  # group velocities, as the platens
        dmax, worst_p = self.advance_blocks(v_prev, vmid, pscale, self.step_count == 0, tforce, ttorque, tplaten,
                                            *bound["motion"])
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
        bad = 0.0 if math.isfinite(dmax) else 1.0
        ratio = max(worst, worst_p)
        flags = mpi.allreduce_max(self.comm, np.array([bad, ratio, dmax if bad == 0.0 else 0.0]))
        limit = self.job.solver.max_overlap
        if flags[0] > 0 or flags[1] > limit:
            msg = sampling.blowup_message(self.step_count, self.model, self.contacts, bool(bad), ratio, flags[1],
                                          worst, worst_c, worst_p, limit)
            raise SimulationError(mpi.first_message(self.comm, msg) or f"step {self.step_count}: blow-up")
        # rebuilds happen at the start of the next step, so that this step's forces and
        # energies stay readable for sampling; 0.4 skin leaves a margin for that step
        if flags[2] > 0.4 * self.skin:
            self.rebuild_pending = True
        par = self.job.parallel
        if self.size > 1 and par.rebalance_threshold > 0 and self.step_count % par.rebalance_interval == 0:
            busy = sum(self.timers[p] for p in ("interfaces", "contacts", "integration"))
            bal = decomposition.rebalance(self.comm, self.strips, self.model.blocks, busy, self.busy_at_balance,
                                          par.rebalance_threshold, self.job.source)
            self.imbalance, self.busy_at_balance = bal.imbalance, bal.busy
            if bal.cuts is not None:
                self.strips.cuts = bal.cuts
                self.rebalances += 1
                self.rebuild_pending = True

    def check_domain(self):
        """Stop (on every rank) when an owned block has left the domain (collective)."""
        decomposition.check_domain(self.comm, self.model.blocks, self.domain, self.step_count,
                                   self.job.solver.domain_margin)

    # ----------------------------------------------------------------- the run
    def run(self):
        """Step until a stop criterion (or a signal); sample, control, write frames and checkpoints
        on the way. Returns the history."""
        job = self.job
        out, sol = job.output, job.solver
        t_start = time.perf_counter()
        rec = self.record
        history = rec.history
        fresh = self.step_count == 0
        if fresh:
            self.sampled(self.sample())
            if self.writer:
                with self.phases("frame"):
                    self.writer.frame(self.snapshot(), rec.last)
        else:
            rec.last = {key: history[key][-1] for key in rec.fields}
            if self.writer:
                self.writer.resume(self.snapshot())
        last_ckpt_step, last_ckpt_wall = self.step_count, t_start
        control = job.loading.control
        adaptive = control == "adaptive"  # reads the step's elastic energy: a tally
        every = job.loading.control_every
        while True:
            n = self.step_count + 1
            self.step(tally=n % out.history_every == 0 or n >= sol.max_steps or (adaptive and n % every == 0))
            sampled = self.step_count % out.history_every == 0 or self.step_count >= sol.max_steps
            s = self.sample() if sampled else None
            if control != "constant" and self.step_count % every == 0:
                # the history row keeps the speed that led to it; the new speed acts from the next step
                self.control(s)
            if sampled:
                self.sampled(s)
                t0 = time.perf_counter()
                if self.writer and out.frames:
                    due = rec.frame_due(s, out, self.step_count)
                    if due:
                        with self.phases("frame"):
                            self.writer.frame(self.snapshot(), s)
                self.timers["output"] += time.perf_counter() - t0
                if self.progress:
                    self.progress(self, s)
                reason = sampling.stop_reason(job, self.model.platens.active, s, self.step_count, rec.peak_stress,
                                              rec.step_at_peak, rec.peak_load, rec.step_at_peak_load, history)
                # signals and wall-clock checkpoints: one agreed decision for all ranks
                now = time.perf_counter()
                flags = mpi.allreduce_max(self.comm, np.array([
                    1.0 if (self.stop_requested and self.stop_requested()) else 0.0, now - last_ckpt_wall]))
                if not reason and flags[0] > 0:
                    reason = "signal"
                if self.checkpointer and not reason:
                    by_steps = out.checkpoint_every and self.step_count - last_ckpt_step >= out.checkpoint_every
                    by_wall = out.checkpoint_minutes and flags[1] >= 60.0 * out.checkpoint_minutes
                    if by_steps or by_wall:
                        with self.phases("checkpoint"):
                            self.checkpointer(self.snapshot())
                        last_ckpt_step, last_ckpt_wall = self.step_count, time.perf_counter()
                if reason:
                    self.stop_reason = reason
                    break
        self.wall = time.perf_counter() - t_start
        return history

    def control(self, s=None):
        """One update of the platen speed's controller (collective), from the history row ``s`` of
        this step or, between rows, from the same exact sums taken for it alone."""
        if self.job.loading.control == "adaptive":
            ke, e_el = (s["kinetic_energy"], s["elastic_energy"]) if s else sampling.control_energies(self)
            self.loading.control(self.time, ke, e_el)
        elif self.job.loading.control == "lateral":
            gauge = s["lateral_expansion"] if s else sampling.lateral_expansion(self)
            self.loading.lateral(self.time, gauge)

    # ----------------------------------------------------------------- sampling and results
    def sample(self) -> dict:
        """Global history values at the current step (collective; `sampling.sample`)."""
        return sampling.sample(self)

    def sampled(self, s):
        """Add row ``s`` to the record (peak tracking) and stop a run whose kinetic energy runs
        away (`sampling.check_runaway`, collective when it does)."""
        self.record.add(s)
        sampling.check_runaway(self.comm, self.model.blocks, s)

    @property
    def history(self) -> dict:
        """The history rows so far ({column: list}; the record's)."""
        return self.record.history

    @property
    def events(self):
        """This rank's crack events (the record's `pdem.state.events.EventBuffer`)."""
        return self.record.events

    def gathered_state(self, root_only=False):
        """(gid, position, angle, velocity, angular_velocity) of all blocks, sorted by gid (collective)."""
        return gathered_state(self.comm, self.model.blocks, root_only)

    def gathered_events(self, start: int, root_only=True):
        """Events since row ``start`` of every rank's buffer, in canonical order, on rank 0
        (every rank with ``root_only`` False): a check for tests and small runs
        (`gather.gathered_events`)."""
        return gathered_events(self.comm, self.record.events, start, root_only)

    def state_sha256(self) -> str:
        """Digest of the blocks' state in gid order (collective)."""
        return state_sha256(self.comm, self.model.blocks)
