"""History rows: the global values of one step (exact sums over the ranks, so a row does not
depend on the rank count), the columns of the [[groups]], the peak tracking and runaway check
of each row, and the stop criteria (collective where noted)."""

from __future__ import annotations

import numpy as np

from ..state import gauges
from ..errors import SimulationError
from ..fields import GAUGE_LEFT, GAUGE_RIGHT
from ..kernels.motion import kinetic_energy
from ..parallel import comm as mpi
from ..parallel.reduce import exact_sums
from ..state.arrays import failed_count

HISTORY_FIELDS = (
    "step", "time", "platen_displacement", "strain", "stress", "force_top", "force_bottom", "shear_top",
    "shear_bottom", "kinetic_energy", "elastic_energy", "dissipated_energy", "damping_energy",
    "fracture_energy", "contact_energy", "platen_work", "gravity_work", "energy_error", "failed_springs",
    "cracked_interfaces", "contacts", "platen_speed", "kinetic_ratio", "lateral_expansion",
)


def kinetic_energies(blocks) -> np.ndarray:
    """Kinetic energy of each owned block [J] (at the last half step)."""
    b = blocks
    ke = np.empty(b.n_owned)
    kinetic_energy(b.n_owned, b.mass, b.inertia, b.velocity, b.angular_velocity, ke)
    return ke


def sample(sim) -> dict:
    """The history row of ``sim`` (a `Simulation`) at its current step (collective): energies,
    platen forces and work, failure counts, and the group columns. Reads the tallies of the
    last step (`Simulation.set_tallies`); sets ``sim.record.e0`` at the first sample."""
    m, job = sim.model, sim.job
    b, f, pl = m.blocks, m.ifaces, m.platens
    c = sim.contacts
    no = b.n_owned
    ke = kinetic_energies(b)
    canon = sim.canonical
    pf = sim.tallied("plat_force")
    bond_fy = [-sim.local.pair_force[idx, 1] for idx in sim.local.platen_iface]
    bond_fx = [-sim.local.pair_force[idx, 0] for idx in sim.local.platen_iface]
    all_mask = (1 << sim.nsp) - 1
    touching = float(np.count_nonzero((c.amax > 0) & (c.ia < no))
                     + np.count_nonzero((f.contact_amax[sim.local.cracked] > 0) & canon[sim.local.cracked]))
    bonded = sim.local.bonded[:no] == 1  # the platens' work on these went through their bonds
    yielded = np.bitwise_or.reduce(f.yielded[canon], axis=1)  # (k, 1) under yield and softening, (k, 0): zeros
    cols = [
        ke, sim.pair_energy[canon], b.damping_energy[:no], f.fracture_energy[canon],
        b.contact_work[:no], b.platen_work[:no][~bonded], b.platen_work[:no][bonded],
        b.gravity_work[:no], pf[:, 1], bond_fy[0], pf[:, 3], bond_fy[1],
        pf[:, 0], bond_fx[0], pf[:, 2], bond_fx[1],
        failed_count(f.failed[canon] | yielded).astype(float), (f.failed[canon] == all_mask).astype(float),
        np.array([touching]), *gauge_columns(b),
    ]
    groups = m.groups
    nb = len(cols)
    if groups:
        cols += group_columns(b, groups, job, sim.tallied("force"))
    ng = len(cols)
    if m.cmod_gauge is not None:
        cols += gauges.gauge_columns(b, m.cmod_gauge)
    sums = exact_sums(sim.comm, cols)
    (ke, e_el, e_damp, e_frac, w_c, w_pc, w_pb, w_g, fyb_c, fyb_b, fyt_c, fyt_b, fxb_c, fxb_b, fxt_c, fxt_b,
     nfail, ncrack, ntouch, ux_left, ux_right) = sums[:nb]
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
    lg = m.load_group
    if lg is not None:  # the load and deflection along the load group's velocity (pdem/state/gauges.py)
        name, (ex, ey) = lg.name, lg.direction
        extra["load"] = extra[f"group_{name}_fx"] * ex + extra[f"group_{name}_fy"] * ey
        extra["deflection"] = extra[f"group_{name}_ux"] * ex + extra[f"group_{name}_uy"] * ey
    if m.cmod_gauge is not None:
        extra["cmod"] = gauges.cmod(m.cmod_gauge, sums[ng:ng + 4])
    if sim.record.e0 is None:  # energy present at the start (initial velocities)
        sim.record.e0 = ke if sim.step_count == 0 else 0.0
    scale = abs(platen_work) + abs(w_g) + sim.record.e0 + (abs(extra["group_work"]) if groups else 0.0)
    err = (w_in + sim.record.e0 - ke - e_el - dissipated) / scale if scale > 0 else 0.0
    force_bottom = (fyb_c + fyb_b)
    force_top = -(fyt_c + fyt_b)
    sign = m.load_sign if m.load_sign != 0 else 1.0
    stress = sign * 0.5 * (force_bottom + force_top) / (m.width * job.specimen.thickness)
    disp = pl.displacement * sign if pl.active else 0.0
    return dict(step=sim.step_count, time=sim.time, platen_displacement=disp, strain=disp / m.height,
                stress=stress, force_top=sign * force_top, force_bottom=sign * force_bottom,
                shear_top=fxt_c + fxt_b, shear_bottom=fxb_c + fxb_b, kinetic_energy=ke, elastic_energy=e_el,
                dissipated_energy=dissipated, damping_energy=e_damp, fracture_energy=e_frac,
                contact_energy=contact_energy, platen_work=platen_work, gravity_work=w_g,
                energy_error=err, failed_springs=nfail, cracked_interfaces=ncrack,
                contacts=ntouch, platen_speed=sim.loading.speed_at(sim.time) if pl.active else 0.0,
                kinetic_ratio=ke / e_el if e_el > 0 else 0.0,
                lateral_expansion=gauge_value(sim.gauge_counts, ux_left, ux_right), **extra)


def group_columns(blocks, groups, job, force) -> list:
    """Per-block columns of the group sums, for `exact_sums`: the work of the conditions, then per
    group the reaction (fx, fy) and the displacement (ux, uy) summed over its owned blocks.

    The reaction of a fixed or velocity group is the force its support exerts on the specimen,
    -(bond + contact + gravity forces on its blocks) (quasi-static: the blocks' own inertia is
    left out); that of a force group is the applied force. ``force`` is the tally of the total
    force on each owned block."""
    b = blocks
    no = b.n_owned
    grp = b.group[:no]
    g = job.solver.gravity
    cols = [b.group_work[:no]]
    for j, info in enumerate(groups):
        idx = np.nonzero(grp == j)[0]
        if info.kind == "force":
            share = b.mass[idx] / info.mass  # as the integrator splits the group's force
            fx, fy = share * info.force[0], share * info.force[1]
        else:  # a free component has no reaction
            comp = job.groups[j].components
            fx = -(force[idx, 0] + b.mass[idx] * g[0]) if "x" in comp else np.zeros(len(idx))
            fy = -(force[idx, 1] + b.mass[idx] * g[1]) if "y" in comp else np.zeros(len(idx))
        p, p0 = b.position, b.initial_position
        cols += [fx, fy, p[idx, 0] - p0[idx, 0], p[idx, 1] - p0[idx, 1]]
    return cols


def gauge_columns(blocks) -> list:
    """Per-block columns of the lateral gauge, for `exact_sums`: the x displacements of the owned
    blocks of the left face, then of the right face (field `gauge`)."""
    b = blocks
    no = b.n_owned
    ux = b.position[:no, 0] - b.initial_position[:no, 0]
    side = b.gauge[:no]
    return [ux[side == GAUGE_LEFT], ux[side == GAUGE_RIGHT]]


def gauge_value(counts, ux_left: float, ux_right: float) -> float:
    """The lateral expansion at mid-height [m] from the gauge's exact sums: mean x displacement of
    the right-face blocks minus that of the left-face blocks, i.e. (mean x right - mean x left)
    minus its initial value; 0 when a face has no gauge block. ``counts``: (left, right)."""
    n_left, n_right = counts
    if n_left == 0 or n_right == 0:
        return 0.0
    return ux_right / n_right - ux_left / n_left


def lateral_expansion(sim) -> float:
    """The gauge between history samples (collective; the same exact sums as `sample` takes)."""
    return gauge_value(sim.gauge_counts, *exact_sums(sim.comm, gauge_columns(sim.model.blocks)))


def control_energies(sim) -> tuple:
    """(kinetic, elastic) energy for the controller between history samples (collective; the
    same exact sums as `sample` takes)."""
    ke, e_el = exact_sums(sim.comm, [kinetic_energies(sim.model.blocks), sim.tallied("pair_energy")[sim.canonical]])
    return ke, e_el


def check_runaway(comm, blocks, s: dict):
    """Stop a run whose kinetic energy in row ``s`` runs away: ten times the work put in
    (collective when it does, to name the fastest block)."""
    ref = max(s["platen_work"] + s["gravity_work"] + s.get("group_work", 0.0), 0.0) + s["elastic_energy"]
    if s["kinetic_energy"] > 10.0 * ref and s["kinetic_energy"] > 1e-12 and s["step"] > 100:
        raise SimulationError(f"step {s['step']}: kinetic energy {s['kinetic_energy']:.3g} J runs away "
                              f"(ten times the work put in, {ref:.3g} J; fastest "
                              f"{fastest_block(comm, blocks)}): the run is unstable")


def blowup_message(step: int, model, contacts, bad: bool, ratio: float, worst_all: float, worst: float,
                   worst_c: int, worst_p: float, limit: float) -> str:
    """This rank's line for a blown-up step: blocks whose state is no longer finite (``bad``),
    or the pair whose overlap ``ratio`` (of a block's area) is the worst of all ranks'
    (``worst_all``) beyond ``limit``: a contact ``worst_c`` >= 0, a crack contact -1 - ``worst_c``,
    or a block and a platen (``worst_p``); "" on a rank that has neither."""
    b, f, c = model.blocks, model.ifaces, contacts
    if bad:
        idx = np.nonzero(~np.isfinite(b.position[:b.n_owned]).all(axis=1) | ~np.isfinite(b.angle[:b.n_owned]))[0]
        return (f"step {step}: the state of block(s) {', '.join(str(int(b.block_id[i])) for i in idx[:10])} "
                f"is no longer finite (time step {model.dt:.3g} s too large?)")
    if not (ratio > limit and ratio == worst_all):
        return ""
    if worst >= worst_p and worst_c >= 0:
        names = f"blocks {int(b.block_id[c.ia[worst_c]])} and {int(b.block_id[c.ib[worst_c]])}"
    elif worst >= worst_p:
        k = -1 - worst_c
        names = f"blocks {int(f.block_a[k])} and {int(f.block_b[k])} (cracked interface {int(f.interface_id[k])})"
    else:
        names = "a block and a platen"
    return (f"step {step}: {names} overlap by {ratio:.0%} of a block's area (limit [solver] max_overlap = "
            f"{limit}); the run is blowing up or loading too fast")


def fastest_block(comm, blocks) -> str:
    """'block <gid> (<KE> J)' of the block with the largest kinetic energy (collective)."""
    b = blocks
    no = b.n_owned
    ke = kinetic_energies(b)
    i = int(np.argmax(ke)) if no else -1
    mine = (float(ke[i]), int(b.block_id[i])) if no else (-1.0, -1)
    ke, gid = max(mpi.allgather(comm, mine))
    return f"block {gid} ({ke:.3g} J)"


def stop_reason(job, platens_active: bool, s: dict, step_count: int, peak_stress: float,
                step_at_peak: int, peak_load: float = 0.0, step_at_peak_load: int = 0, history=None) -> str:
    """Why the run stops after row ``s`` ("max_steps", "max_strain", "softened"), or "".

    "softened": after the peak, the stress (platens) or the load P (a group-loaded test,
    ``s`` has "load"; separation, pdem/state/gauges.py) is below ``loading.stop_fraction`` of it in
    the last ``loading.stop_samples`` rows of ``history`` (``s`` the last; None: ``s`` alone).
    Rows count as after the peak by step, not by strain, since under lateral control the
    strain may go back after the peak (snap-back); with a platen speed that stays positive
    (constant and adaptive control) the two are the same."""
    load, sol = job.loading, job.solver
    if step_count >= sol.max_steps:
        return "max_steps"
    k = load.stop_samples
    if platens_active:
        if s["strain"] >= load.max_strain:
            return "max_strain"
        if load.stop_fraction > 0 and peak_stress > 0 and _last_below(
                history, s, k, "stress", load.stop_fraction * peak_stress, "step", step_at_peak):
            return "softened"
    elif "load" in s:
        if load.stop_fraction > 0 and peak_load > 0 and _last_below(
                history, s, k, "load", load.stop_fraction * peak_load, "step", step_at_peak_load):
            return "softened"
    return ""


def _last_below(history, s, k, key, limit, after_key, after) -> bool:
    """Whether the last ``k`` rows (of ``history``, ending with ``s``) all have ``key`` below
    ``limit`` and ``after_key`` beyond ``after`` (past the peak)."""
    if k > 1:
        if history is None or len(history[key]) < k:
            return False
        rows = zip(history[key][-k:], history[after_key][-k:])
    else:
        rows = [(s[key], s[after_key])]
    return all(v < limit and a > after for v, a in rows)
