"""Force gathering in canonical order, central-difference integration, energies.

`gather_forces` sums, for every owned block, the pair forces in the order of its adjacency
lists (interfaces, then contacts, each sorted by partner gid), so a block's force is
bitwise the same however the pairs were distributed.

`integrate_central_difference` advances M u'' + alpha M u' = F (and the rotational
analogue) with the leapfrog form of the central-difference method:

    v(t+dt/2) = ((1 - alpha dt/2) v(t-dt/2) + dt F(t) / m) / (1 + alpha dt/2)
    x(t+dt)   = x(t) + dt v(t+dt/2)

With vbar = (v(t-dt/2) + v(t+dt/2)) / 2 this is exactly
m (v+^2 - v-^2) / 2 = dt F . vbar - alpha m dt vbar^2, so the kinetic energy at half steps,
the damping loss and the work of each force type, all accumulated per block, balance to
round-off.
"""

import math

from .jit import kernel


@kernel
def gather_forces(n_owned, adj_ptr, adj_pair, adj_side, mode, pair_force, pair_ta, pair_tb, cadj_ptr,
                  cadj_pair, cadj_side, c_force, c_ta, c_tb, plat_force, plat_torque, force, torque, force_c,
                  torque_c):
    """Total force and torque of each owned block, and the part due to contacts.

    A cracked interface (mode >= 2) carries a contact force in its slot; it counts as a
    contact for the energy accounts."""
    for i in range(n_owned):
        fx = 0.0
        fy = 0.0
        tq = 0.0
        cfx = 0.0
        cfy = 0.0
        ctq = 0.0
        for e in range(adj_ptr[i], adj_ptr[i + 1]):
            k = adj_pair[e]
            if mode[k] >= 2:
                if adj_side[e] == 0:
                    cfx -= pair_force[k, 0]
                    cfy -= pair_force[k, 1]
                    ctq += pair_ta[k]
                else:
                    cfx += pair_force[k, 0]
                    cfy += pair_force[k, 1]
                    ctq += pair_tb[k]
            elif adj_side[e] == 0:
                fx -= pair_force[k, 0]
                fy -= pair_force[k, 1]
                tq += pair_ta[k]
            else:
                fx += pair_force[k, 0]
                fy += pair_force[k, 1]
                tq += pair_tb[k]
        for e in range(cadj_ptr[i], cadj_ptr[i + 1]):
            c = cadj_pair[e]
            if cadj_side[e] == 0:
                cfx -= c_force[c, 0]
                cfy -= c_force[c, 1]
                ctq += c_ta[c]
            else:
                cfx += c_force[c, 0]
                cfy += c_force[c, 1]
                ctq += c_tb[c]
        cfx += plat_force[i, 0] + plat_force[i, 2]
        cfy += plat_force[i, 1] + plat_force[i, 3]
        ctq += plat_torque[i]
        force_c[i, 0] = cfx
        force_c[i, 1] = cfy
        torque_c[i] = ctq
        force[i, 0] = fx + cfx
        force[i, 1] = fy + cfy
        torque[i] = tq + ctq


@kernel
def integrate_central_difference(n_owned, fixed, prescribed, prescribed_velocity, pscale, external_force, w_external,
                                 mass, inertia, radius, force, torque, force_c, torque_c,
                                 gx, gy, alpha, dt, position, angle, rot, velocity, omega, ref_position,
                                 ref_angle, moved, e_damping, w_gravity, w_contact, first_step):
    """One step for the owned blocks. ``moved[i]`` gets block i's displacement bound since the
    last candidate rebuild [m] (|dx| + r |dtheta|); returns its maximum, or NaN if a block's
    state is not finite. On the first step the stored velocity is v(0) and the update is a half
    step (h = dt/2) to v(dt/2), the usual start of the scheme; the energy accounts then start
    from the kinetic energy at t = 0.

    Group conditions (pdem/groups.py), bits of ``prescribed``: 1 (x) and 2 (y) give those
    velocity components the value ``pscale * prescribed_velocity`` (not damped; with both, the
    rotation is held too), and ``w_external`` books the work the support does (the change of
    kinetic energy in the held components minus the work of the other forces in them); 4 adds
    ``external_force`` and books its work."""
    h = 0.5 * dt if first_step else dt
    c1 = 1.0 - 0.5 * alpha * h
    c2 = 1.0 / (1.0 + 0.5 * alpha * h)
    dmax = 0.0
    for i in range(n_owned):
        if fixed[i]:
            velocity[i, 0] = 0.0
            velocity[i, 1] = 0.0
            omega[i] = 0.0
            continue
        m = mass[i]
        fx = force[i, 0] + m * gx
        fy = force[i, 1] + m * gy
        p = prescribed[i]
        if p & 4:
            fx += external_force[i, 0]
            fy += external_force[i, 1]
        vx0 = velocity[i, 0]
        vy0 = velocity[i, 1]
        w0 = omega[i]
        vx = (c1 * vx0 + h * fx / m) * c2
        vy = (c1 * vy0 + h * fy / m) * c2
        w = (c1 * w0 + h * torque[i] / inertia[i]) * c2
        if p & 3:
            kx, ky, kw = p & 1, p & 2, (p & 3) == 3  # held components
            if kx:
                vx = pscale * prescribed_velocity[i, 0]
            if ky:
                vy = pscale * prescribed_velocity[i, 1]
            if kw:
                w = 0.0
        bx = 0.5 * (vx0 + vx)
        by = 0.5 * (vy0 + vy)
        bw = 0.5 * (w0 + w)
        if p & 3:
            dx = 0.0 if kx else bx
            dy = 0.0 if ky else by
            dw = 0.0 if kw else bw
            e_damping[i] += alpha * h * (m * (dx * dx + dy * dy) + inertia[i] * dw * dw)
            held = 0.0
            if kx:
                held += 0.5 * m * (vx * vx - vx0 * vx0) - fx * bx * h
            if ky:
                held += 0.5 * m * (vy * vy - vy0 * vy0) - fy * by * h
            if kw:
                held += 0.5 * inertia[i] * (w * w - w0 * w0) - torque[i] * bw * h
            w_external[i] += held
        else:
            e_damping[i] += alpha * h * (m * (bx * bx + by * by) + inertia[i] * bw * bw)
        if p & 4:
            w_external[i] += (external_force[i, 0] * bx + external_force[i, 1] * by) * h
        w_gravity[i] += m * (gx * bx + gy * by) * h
        w_contact[i] += (force_c[i, 0] * bx + force_c[i, 1] * by + torque_c[i] * bw) * h
        velocity[i, 0] = vx
        velocity[i, 1] = vy
        omega[i] = w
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
                return math.nan
            dmax = d
    return dmax


@kernel
def kinetic_energy(n_owned, mass, inertia, velocity, omega, out):
    for i in range(n_owned):
        out[i] = 0.5 * (mass[i] * (velocity[i, 0] ** 2 + velocity[i, 1] ** 2) + inertia[i] * omega[i] ** 2)
