"""Per-block work of a step: platen contacts, force sums in canonical order, central differences.

`advance_blocks` takes each owned block in turn: its contacts with the platens, the sum of
its pair forces in the order of its adjacency lists (interfaces, then contacts, each sorted
by partner gid), so a block's force is bitwise the same however the pairs were distributed,
and its motion. It advances M u'' + alpha M u' = F (and the rotational analogue) with the
leapfrog form of the central-difference method:

    v(t+dt/2) = ((1 - alpha dt/2) v(t-dt/2) + dt F(t) / m) / (1 + alpha dt/2)
    x(t+dt)   = x(t) + dt v(t+dt/2)

With vbar = (v(t-dt/2) + v(t+dt/2)) / 2 this is exactly
m (v+^2 - v-^2) / 2 = dt F . vbar - alpha m dt vbar^2, so the kinetic energy at half steps,
the damping loss and the work of each force type, all accumulated per block, balance to
round-off. With local damping (alpha = 0, ``local_damping`` = lambda > 0) each free force
component F_i is first replaced by F_i - lambda |F_i| sign(v_i(t-dt/2)), and the work of the
damping part, over vbar, is booked as damping energy in the same way.
"""

import math

from ..fields import CRACKED
from .contacts import normal_force, normal_stiffness, tangential_spring
from .geometry import polygon_area_centroid, world_vertices
from .jit import Bound, kernel, specialised


@kernel
def sign(x):
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@kernel
def platen_contact(i, k, position, rot, velocity, angular_velocity, area, shape_ptr, shape_xy, platen_level, platen_vel,
                   platen_amax, platen_fnmax, platen_ut, thickness, a1, a2, reference_length, unloading_factor,
                   platen_friction, spring, kt_ratio, dt, pv, ov):
    """Contact of block i with platen k (0 bottom, 1 top), the half-plane beyond its level.

    Updates the contact's history (platen_amax, platen_fnmax, and with ``spring`` the tangential
    spring's displacement platen_ut along x; platen_ut is (n, 0) and never read without) and
    returns (touching, fx, fy, torque, overlap / block area) of the force the platen exerts on
    the block."""
    lev = platen_level[k]
    side = 1.0 if k == 0 else -1.0  # platen normal, pointing into the specimen; the half-plane is side (y - lev) < 0
    nv = world_vertices(i, position, rot, shape_ptr, shape_xy, pv)
    m = 0
    xlo = math.inf  # the overlap's extent along the platen face: the chord P1P2
    xhi = -math.inf
    for v in range(nv):
        w = v + 1 if v + 1 < nv else 0
        dv = side * (pv[v, 1] - lev)
        dw = side * (pv[w, 1] - lev)
        if dv <= 0.0:
            ov[m, 0] = pv[v, 0]
            ov[m, 1] = pv[v, 1]
            m += 1
            if dv == 0.0:
                xlo = min(xlo, pv[v, 0])
                xhi = max(xhi, pv[v, 0])
        if (dv < 0.0 < dw) or (dw < 0.0 < dv):
            t = dv / (dv - dw)
            ov[m, 0] = pv[v, 0] + t * (pv[w, 0] - pv[v, 0])
            ov[m, 1] = lev
            xlo = min(xlo, ov[m, 0])
            xhi = max(xhi, ov[m, 0])
            m += 1
    ar, gx, gy = polygon_area_centroid(ov, m)
    if ar <= 0.0:
        platen_amax[i, k] = 0.0
        platen_fnmax[i, k] = 0.0
        if spring:
            platen_ut[i, k] = 0.0
        return False, 0.0, 0.0, 0.0, 0.0
    ratio = ar / area[i]
    fn, platen_amax[i, k], platen_fnmax[i, k] = normal_force(ar, platen_amax[i, k], platen_fnmax[i, k], 0.0, thickness,
                                                             a1, a2, reference_length, unloading_factor)
    rx = gx - position[i, 0]
    ry = gy - position[i, 1]
    vrx = velocity[i, 0] - angular_velocity[i] * ry
    vry = velocity[i, 1] + angular_velocity[i] * rx - platen_vel[k]
    vr = math.sqrt(vrx * vrx + vry * vry)
    fx = 0.0
    if spring:
        chord = xhi - xlo if xhi > xlo else math.sqrt(ar)
        kt = kt_ratio * normal_stiffness(ar, chord, thickness, a1, a2, reference_length)
        fx, platen_ut[i, k] = tangential_spring(platen_ut[i, k] + vrx * dt, kt, platen_friction * fn)
    elif vr > 0.0 and platen_friction > 0.0:
        fx = -platen_friction * fn * (vrx / vr)
    fy = side * fn
    return True, fx, fy, rx * fy - ry * fx, ratio


def _advance_blocks(LOCAL):
    """The block kernel compiled with or without local damping (`jit.specialised`): ``LOCAL``
    is a constant in it, so the default step (viscous damping) carries none of its code."""

    @kernel
    def advance_blocks(platen_vel, platen_vmid, pscale, first_step, tally_force, tally_torque, tally_platen, n_owned,
                       adj_ptr, adj_code, interface_mode, pair_force, pair_ta, pair_tb, cadj_ptr, cadj_code, c_force,
                       c_ta, c_tb, platens_on, bonded, platen_level, platen_amax, platen_fnmax, platen_ut, platen_work,
                       area, shape_ptr, shape_xy, thickness, a1, a2, reference_length, unloading_factor,
                       platen_friction, spring, kt_ratio, fixed, prescribed, group, group_velocity, group_force,
                       group_mass, group_work, mass, inertia, radius, gx, gy, alpha, local_damping, dt, position, angle,
                       rot, velocity, angular_velocity, ref_position, ref_angle, moved, damping_energy, gravity_work,
                       contact_work, work):
        """One step for each owned block in turn: its platen contacts, the sum of its forces, its motion.

        Block i's platen contacts read only block i, and its forces only the pair slots computed
        before, so each block is finished before the next one is started and no per-block force
        array is needed. Returns (dmax, worst platen overlap / block area), dmax being the largest
        ``moved`` or NaN if a block's state is not finite.

        Forces. The pair forces are summed in the order of the block's adjacency lists
        (interfaces, then contacts, each sorted by partner gid; entries are ``2 pair + side``, side
        0 for block A, whose force is minus the slot's), so a block's force is bitwise the same
        however the pairs were distributed. A cracked interface (interface_mode >= CRACKED) carries a contact force
        in its slot; it counts as a contact for the energy accounts, as do the platen contacts
        (``platens_on``; a block bonded to a platen has none, its bond is an interface). The platen
        contacts' work this step is added to ``platen_work``.

        Motion (central differences, leapfrog form; see the module docstring). ``moved[i]`` gets
        block i's displacement bound since the last candidate rebuild [m] (|dx| + r |dtheta|). On
        the first step the stored velocity is v(0) and the update is a half step (h = dt/2) to
        v(dt/2), the usual start of the scheme; the energy accounts then start from the kinetic
        energy at t = 0.

        Group conditions (pdem/state/groups.py), bits of ``prescribed``: 1 (x) and 2 (y) give those
        velocity components the value ``pscale * group_velocity[group]`` (not damped; with both, the
        rotation is held too), and ``group_work`` books the work the support does (the change of
        kinetic energy in the held components minus the work of the other forces in them); 4 adds
        the block's share ``mass / group_mass * group_force`` of its group's force and books its work.

        Tallies (arrays of length 0 when not wanted): the total force and torque on each block,
        and the platen forces (fx, fy of the bottom, fx, fy of the top)."""
        pv = work[0]
        ov = work[2]
        tally = tally_force.shape[0] > 0
        h = 0.5 * dt if first_step else dt
        c1 = 1.0 - 0.5 * alpha * h
        c2 = 1.0 / (1.0 + 0.5 * alpha * h)
        dmax = 0.0
        worst_p = 0.0
        for i in range(n_owned):
            # --- platen contacts
            pfx0 = 0.0
            pfy0 = 0.0
            pfx1 = 0.0
            pfy1 = 0.0
            ptq = 0.0
            if platens_on:
                pw = 0.0
                y = position[i, 1]
                r = radius[i]
                for k in range(2):
                    side = 1.0 if k == 0 else -1.0
                    if bonded[i] or side * (y - platen_level[k]) >= r:
                        platen_amax[i, k] = 0.0
                        platen_fnmax[i, k] = 0.0
                        if spring:
                            platen_ut[i, k] = 0.0
                        continue
                    touch, fxk, fyk, tqk, ratio = platen_contact(
                        i, k, position, rot, velocity, angular_velocity, area, shape_ptr, shape_xy, platen_level,
                        platen_vel, platen_amax, platen_fnmax, platen_ut, thickness, a1, a2, reference_length,
                        unloading_factor, platen_friction, spring, kt_ratio, dt, pv, ov)
                    if not touch:
                        continue
                    if ratio > worst_p:
                        worst_p = ratio
                    if k == 0:
                        pfx0 = fxk
                        pfy0 = fyk
                    else:
                        pfx1 = fxk
                        pfy1 = fyk
                    ptq += tqk
                    pw += fyk * platen_vmid[k] * dt
                platen_work[i] += pw
            # --- forces
            fx = 0.0
            fy = 0.0
            tq = 0.0
            cfx = 0.0
            cfy = 0.0
            ctq = 0.0
            for e in range(adj_ptr[i], adj_ptr[i + 1]):
                code = adj_code[e]
                k = code >> 1
                if interface_mode[k] >= CRACKED:
                    if code & 1 == 0:
                        cfx -= pair_force[k, 0]
                        cfy -= pair_force[k, 1]
                        ctq += pair_ta[k]
                    else:
                        cfx += pair_force[k, 0]
                        cfy += pair_force[k, 1]
                        ctq += pair_tb[k]
                elif code & 1 == 0:
                    fx -= pair_force[k, 0]
                    fy -= pair_force[k, 1]
                    tq += pair_ta[k]
                else:
                    fx += pair_force[k, 0]
                    fy += pair_force[k, 1]
                    tq += pair_tb[k]
            for e in range(cadj_ptr[i], cadj_ptr[i + 1]):
                code = cadj_code[e]
                c = code >> 1
                if code & 1 == 0:
                    cfx -= c_force[c, 0]
                    cfy -= c_force[c, 1]
                    ctq += c_ta[c]
                else:
                    cfx += c_force[c, 0]
                    cfy += c_force[c, 1]
                    ctq += c_tb[c]
            cfx += pfx0 + pfx1
            cfy += pfy0 + pfy1
            ctq += ptq
            fx += cfx
            fy += cfy
            tq += ctq
            if tally:
                tally_force[i, 0] = fx
                tally_force[i, 1] = fy
                tally_torque[i] = tq
                tally_platen[i, 0] = pfx0
                tally_platen[i, 1] = pfy0
                tally_platen[i, 2] = pfx1
                tally_platen[i, 3] = pfy1
            # --- motion
            if fixed[i]:
                velocity[i, 0] = 0.0
                velocity[i, 1] = 0.0
                angular_velocity[i] = 0.0
                continue
            m = mass[i]
            fx = fx + m * gx
            fy = fy + m * gy
            p = prescribed[i]
            efx = 0.0
            efy = 0.0
            if p & 4:
                g = group[i]
                efx = (m / group_mass[g]) * group_force[g, 0]
                efy = (m / group_mass[g]) * group_force[g, 1]
                fx += efx
                fy += efy
            vx0 = velocity[i, 0]
            vy0 = velocity[i, 1]
            w0 = angular_velocity[i]
            dfx = 0.0
            dfy = 0.0
            dtq = 0.0
            if LOCAL:
                # local damping of the free components: -lambda |F| sign(v), v at the last half step
                if not p & 1:
                    dfx = -local_damping * abs(fx) * sign(vx0)
                if not p & 2:
                    dfy = -local_damping * abs(fy) * sign(vy0)
                if (p & 3) != 3:
                    dtq = -local_damping * abs(tq) * sign(w0)
                fx += dfx
                fy += dfy
                tq += dtq
            vx = (c1 * vx0 + h * fx / m) * c2
            vy = (c1 * vy0 + h * fy / m) * c2
            w = (c1 * w0 + h * tq / inertia[i]) * c2
            if p & 3:
                kx, ky, kw = p & 1, p & 2, (p & 3) == 3  # held components
                g = group[i]
                if kx:
                    vx = pscale * group_velocity[g, 0]
                if ky:
                    vy = pscale * group_velocity[g, 1]
                if kw:
                    w = 0.0
            bx = 0.5 * (vx0 + vx)
            by = 0.5 * (vy0 + vy)
            bw = 0.5 * (w0 + w)
            if p & 3:
                dx = 0.0 if kx else bx
                dy = 0.0 if ky else by
                dw = 0.0 if kw else bw
                damping_energy[i] += alpha * h * (m * (dx * dx + dy * dy) + inertia[i] * dw * dw)
                held = 0.0
                if kx:
                    held += 0.5 * m * (vx * vx - vx0 * vx0) - fx * bx * h
                if ky:
                    held += 0.5 * m * (vy * vy - vy0 * vy0) - fy * by * h
                if kw:
                    held += 0.5 * inertia[i] * (w * w - w0 * w0) - tq * bw * h
                group_work[i] += held
            else:
                damping_energy[i] += alpha * h * (m * (bx * bx + by * by) + inertia[i] * bw * bw)
            if LOCAL:
                damping_energy[i] -= (dfx * bx + dfy * by + dtq * bw) * h
            if p & 4:
                group_work[i] += (efx * bx + efy * by) * h
            gravity_work[i] += m * (gx * bx + gy * by) * h
            contact_work[i] += (cfx * bx + cfy * by + ctq * bw) * h
            velocity[i, 0] = vx
            velocity[i, 1] = vy
            angular_velocity[i] = w
            x = position[i, 0] + dt * vx
            y = position[i, 1] + dt * vy
            th = angle[i] + dt * w
            position[i, 0] = x
            position[i, 1] = y
            angle[i] = th
            rot[i, 0] = math.cos(th)
            rot[i, 1] = math.sin(th)
            d = math.hypot(x - ref_position[i, 0], y - ref_position[i, 1]) + radius[i] * abs(th - ref_angle[i])
            moved[i] = d
            if not (d <= dmax):
                if d != d:
                    return math.nan, worst_p
                dmax = d
        return dmax, worst_p

    return advance_blocks


# without and with local damping; advance_blocks(...) calls the one of its local_damping
advance_blocks = specialised(_advance_blocks, (False, True), "local_damping", lambda value: value > 0.0)


def advance_kernel(local_damping: float):
    """`advance_blocks` compiled for ``local_damping`` (> 0: local damping): what a step calls."""
    return advance_blocks.kernels[local_damping > 0.0]


def bind_advance_blocks(blocks, ifaces, contacts, platens, adjacency, pair_force, pair_ta, pair_tb, bonded,
                        group_tables, thickness, law, friction, gravity, damping, dt, ref_position, ref_angle, moved,
                        work) -> Bound:
    """The arguments of `advance_blocks` after the per-step ones (platen_vel, platen_vmid, pscale,
    first_step and the tallies); ``adjacency`` is the interfaces' (ptr, code), ``group_tables``
    (velocity, force, mass) of pdem/state/groups.py, ``law`` (a1, a2, reference_length, unloading_factor),
    ``friction`` (spring, kt_ratio) of the platen contacts, ``damping`` (alpha, local_damping)."""
    b, f, c, pl = blocks, ifaces, contacts, platens
    a1, a2, reference_length, unloading_factor = law
    spring, kt_ratio = friction
    alpha, local_damping = damping
    group_velocity, group_force, group_mass = group_tables
    return Bound(dict(
        n_owned=b.n_owned, adj_ptr=adjacency[0], adj_code=adjacency[1], interface_mode=f.interface_mode,
        pair_force=pair_force, pair_ta=pair_ta, pair_tb=pair_tb, cadj_ptr=c.adj_ptr, cadj_code=c.adj_code,
        c_force=c.force, c_ta=c.ta, c_tb=c.tb, platens_on=pl.active, bonded=bonded, platen_level=pl.level,
        platen_amax=b.platen_amax, platen_fnmax=b.platen_fnmax, platen_ut=b.platen_ut, platen_work=b.platen_work,
        area=b.area, shape_ptr=b.shape_ptr, shape_xy=b.shape_xy, thickness=thickness, a1=a1, a2=a2,
        reference_length=reference_length, unloading_factor=unloading_factor, platen_friction=pl.friction,
        spring=spring, kt_ratio=kt_ratio, fixed=b.fixed, prescribed=b.prescribed, group=b.group,
        group_velocity=group_velocity, group_force=group_force, group_mass=group_mass, group_work=b.group_work,
        mass=b.mass, inertia=b.inertia, radius=b.radius, gx=gravity[0], gy=gravity[1], alpha=alpha,
        local_damping=local_damping, dt=dt, position=b.position, angle=b.angle, rot=b.rot, velocity=b.velocity,
        angular_velocity=b.angular_velocity, ref_position=ref_position, ref_angle=ref_angle, moved=moved,
        damping_energy=b.damping_energy, gravity_work=b.gravity_work, contact_work=b.contact_work, work=work))


@kernel
def kinetic_energy(n_owned, mass, inertia, velocity, angular_velocity, out):
    for i in range(n_owned):
        out[i] = 0.5 * (mass[i] * (velocity[i, 0] ** 2 + velocity[i, 1] ** 2) + inertia[i] * angular_velocity[i] ** 2)
