"""Interface springs: forces, Mohr-Coulomb failure with tension cut-off (paper Eqs. 1-3).

Each interface carries N spring pairs. Spring i is anchored on both bodies at offset o_i
along the shear line from the rectangle's centre; its gap vector d_i is the difference of
the two anchors' current positions (zero in the initial configuration), so rigid-body
motion of the pair makes no force exactly. The normal/shear frame rotates with the mean
angle of the pair. Forces are positive in tension: f_n = kn (d . n), f_s = ks (d . t).

A spring fails permanently when sigma = f_n / (W t / N) >= tensile_strength (tension), or
when |tau| >= cohesion + friction * (-sigma) (shear; compression positive on the right).
When the last spring of an interface fails, the interface is cracked and the compressive
force its springs carried in that step is kept in ``fres`` for the contact law. That is the
``brittle`` law; under ``yield`` and ``softening`` (`spring_plastic`, docs/model.md,
"Interface laws") a spring at the surface carries what the surface allows, with per-spring
plastic state, and the interface cracks when all N springs have yielded (or fully softened).
"""

import math

import numpy as np

from ..fields import CRACKED_SHEAR, CRACKED_TENSION, DAMAGED
from .jit import Bound, inline_kernel, kernel, specialised

# material.interface_law, as the kernel's ``law``
BRITTLE, YIELD, SOFTENING = 0, 1, 2
LAWS = {"brittle": BRITTLE, "yield": YIELD, "softening": SOFTENING}
# softening: kn d < f_t (1 - 2^-50), as rounded, implies d < f_t / kn as rounded (three roundings of
# at most 2^-53 each), so that a spring below it has not opened past the tensile strength
SAFE = 1.0 - 2.0 ** -50


@inline_kernel
def spring_plastic(law, dn, ds, kn, ks, f_tension, f_cohesion, friction, w_c, s_c, pn, ps, slip):
    """One spring under the yield or softening law: its forces and new plastic state.

    ``dn``, ``ds``: the spring's normal and shear displacement [m]; ``f_tension``,
    ``f_cohesion``: sigma_t A, C_s A of the spring [N]; ``w_c``, ``s_c``: the softening
    opening and slip [m]; ``pn``, ``ps``, ``slip``: its state (yield: plastic normal offset;
    softening: largest inelastic opening w), plastic shear offset, accumulated slip [m].
    Returns (fn, fs, pn, ps, slip, dissipated [J], reached: 0 or the mode by which the
    spring reached the surface (yield) or became fully softened (softening), changed: whether
    the state (pn, ps, slip) was updated).
    """
    reached = 0
    dissipated = 0.0
    if law == YIELD:
        # elastic-perfectly plastic in tension, from the plastic offset
        changed = False
        fn = kn * (dn - pn)
        if fn >= f_tension:
            dp = (dn - pn) - f_tension / kn
            dissipated += f_tension * dp
            pn += dp
            fn = f_tension
            reached = CRACKED_TENSION
            changed = True
        cap = f_cohesion - friction * fn
        if cap < 0.0:
            cap = 0.0
        fs = ks * (ds - ps)
        if abs(fs) >= cap and abs(fs) > 0.0:
            sgn = 1.0 if fs >= 0.0 else -1.0
            dp = (abs(fs) - cap) / ks
            dissipated += cap * dp
            ps += sgn * dp
            slip += dp
            fs = sgn * cap
            changed = True
            if reached == 0:
                reached = CRACKED_SHEAR
        return fn, fs, pn, ps, slip, dissipated, reached, changed
    # softening: secant damage in tension (w = pn, the largest inelastic opening), linear
    # from (d0, f_t) to (w_c, 0); cohesion (1 - w/w_c)(1 - slip/s_c) C_s A, friction kept
    d0 = f_tension / kn
    if dn > 0.0 and pn < w_c and (pn > 0.0 or dn > d0):
        env = d0 * (1.0 - pn / w_c) + pn  # the envelope point at the present damage
        if dn > env:
            w = (dn - d0) / (1.0 - d0 / w_c)
            if w > w_c:
                w = w_c
            env_new = d0 * (1.0 - w / w_c) + w
            # the triangle between the origin and the envelope segment (exact: linear envelope)
            dissipated += 0.5 * (env_new * f_tension * (1.0 - pn / w_c) - env * f_tension * (1.0 - w / w_c))
            pn = w
    if dn <= 0.0 or pn == 0.0:
        fn = kn * dn
    elif pn >= w_c:
        fn = 0.0
    else:
        fn = f_tension * (1.0 - pn / w_c) * dn / (d0 * (1.0 - pn / w_c) + pn)
    coh = 0.0
    if pn < w_c and slip < s_c:
        coh = f_cohesion * (1.0 - pn / w_c) * (1.0 - slip / s_c)
    fric = -friction * fn
    cap = coh + fric
    if cap < 0.0:
        cap = 0.0
    fs = ks * (ds - ps)
    if abs(fs) > cap:
        sgn = 1.0 if fs >= 0.0 else -1.0
        excess = abs(fs)
        h = coh / (s_c - slip) if slip < s_c else 0.0  # cap falls by h per unit slip
        dp = (excess - cap) / (ks - h)
        # the linear branch ends where the cohesion does (s_c), or where the cap reaches
        # zero first (in tension); past it the cap is constant
        end = s_c - slip if slip < s_c else 0.0
        at_sc = True
        if coh + fric <= 0.0:
            end = 0.0
            at_sc = slip >= s_c
        elif fric < 0.0 and (coh + fric) / h < end:
            end = (coh + fric) / h
            at_sc = False
        if dp > end:
            cap_end = cap - h * end if end > 0.0 else cap
            if cap_end < 0.0 or not at_sc and end > 0.0:
                cap_end = 0.0
            rest = (excess - ks * end - cap_end) / ks
            dissipated += 0.5 * (cap + cap_end) * end + cap_end * rest
            if at_sc and end > 0.0:
                slip = s_c + rest
            else:
                slip += end + rest
            ps += sgn * (end + rest)
            cap = cap_end
        else:
            cap_new = cap - h * dp
            dissipated += 0.5 * (cap + cap_new) * dp
            cap = cap_new
            ps += sgn * dp
            slip += dp
        fs = sgn * cap
    if slip >= s_c and pn < w_c:
        # no cohesion left: the spring is open to tension too (its tensile energy released)
        if fn > 0.0:
            dissipated += 0.5 * fn * dn
            fn = 0.0
        pn = w_c
        reached = CRACKED_SHEAR
    elif pn >= w_c:
        reached = CRACKED_TENSION
    return fn, fs, pn, ps, slip, dissipated, reached, True


def _interface_forces(LAW):
    """The interface kernel compiled for one law (`jit.specialised`): ``LAW`` is a constant in
    it, so the brittle kernel carries none of the other laws' code (that was 12 % of its time
    as a branch per spring) and each law's springs are inlined in the one loop."""

    @kernel
    def compute_interface_forces(k0, k1, platen_vmid, out_energy, ia, ib, rho_a, rho_b, tangent, width, kn, ks,
                                 breakable, failed, interface_mode, fres, fres_pending, position, rot, platen_level,
                                 springs_per_interface, thickness, tensile_strength, cohesion, strength_factor,
                                 friction, dt, out_force, out_torque_a, out_torque_b, platen_work, fracture_energy,
                                 new_failed, new_shear, law, yielded, inelastic, plastic_normal, plastic_shear,
                                 plastic_slip, g_tension, g_shear):
        """Forces of the interfaces k0 <= k < k1; returns the number of springs that failed in this call.

        out_force[k] is the force on body B [N]; the force on A is its opposite. Torques [N m]
        are about each body's centroid. out_energy[k] is the elastic energy of the intact springs
        [J] (pass an empty array on steps that do not need it); ``platen_work`` (per block)
        accumulates the work done by a platen on block A through its bond (platen bonds) [J].
        ``tensile_strength``, ``cohesion`` [Pa] are the material's; an interface's are them times
        its ``strength_factor`` with a strength spread ((k, 1); (k, 0) without). ``law`` is BRITTLE,
        YIELD or SOFTENING; the laws' state (``yielded``, ``inelastic`` (k, 1), the plastic fields
        (k, N); (k, 0) under brittle) and the fracture energies g_tension = G_I, g_shear = G_II
        [J/m^2] are read under the last two only. Under those, a spring's reaching the surface
        (yield) or its full softening (softening) is its event in ``new_failed``, and ``failed`` is
        all ones once the interface is cracked; the per-spring state of an interface is read only
        once it is ``inelastic`` (until then it is zero).
        """
        all_mask = (1 << springs_per_interface) - 1
        n_new = 0
        energies = out_energy.shape[0] > 0
        plastic = LAW != BRITTLE
        spread = strength_factor.shape[1] > 0
        # the softening opening and slip: the material's, or each interface's with a spread
        w_c0 = 2.0 * g_tension / tensile_strength if LAW == SOFTENING else 0.0
        s_c0 = 2.0 * g_shear / cohesion if LAW == SOFTENING else 0.0
        for k in range(k0, k1):
            fm = failed[k]
            if fm == all_mask:
                out_force[k, 0] = 0.0
                out_force[k, 1] = 0.0
                out_torque_a[k] = 0.0
                out_torque_b[k] = 0.0
                if energies:
                    out_energy[k] = 0.0
                continue
            a = ia[k]
            b = ib[k]
            xa = position[a, 0]
            ya = position[a, 1]
            ca = rot[a, 0]
            sa = rot[a, 1]
            if b >= 0:
                xb = position[b, 0]
                yb = position[b, 1]
                cb = rot[b, 0]
                sb = rot[b, 1]
                vpy = 0.0
            else:
                xb = 0.0
                yb = platen_level[-1 - b]
                cb = 1.0
                sb = 0.0
                vpy = platen_vmid[-1 - b]
            t0x = tangent[k, 0]
            t0y = tangent[k, 1]
            # rectangle centre seen from each body, and the shear direction carried by each
            rax = ca * rho_a[k, 0] - sa * rho_a[k, 1]
            ray = sa * rho_a[k, 0] + ca * rho_a[k, 1]
            rbx = cb * rho_b[k, 0] - sb * rho_b[k, 1]
            rby = sb * rho_b[k, 0] + cb * rho_b[k, 1]
            tax = ca * t0x - sa * t0y
            tay = sa * t0x + ca * t0y
            tbx = cb * t0x - sb * t0y
            tby = sb * t0x + cb * t0y
            # frame at the mean angle: the normalised sum of the two rotations
            cm = ca + cb
            sm = sa + sb
            inv = 1.0 / math.sqrt(cm * cm + sm * sm)
            cm *= inv
            sm *= inv
            tx = cm * t0x - sm * t0y
            ty = sm * t0x + cm * t0y
            nx = -ty
            ny = tx
            d0x = (xb + rbx) - (xa + rax)
            d0y = (yb + rby) - (ya + ray)
            w = width[k]
            dw = w / springs_per_interface
            area = dw * thickness
            sigma_t = tensile_strength
            c_s = cohesion
            if spread:
                sigma_t = tensile_strength * strength_factor[k, 0]
                c_s = cohesion * strength_factor[k, 0]
            f_tension = sigma_t * area
            f_cohesion = c_s * area
            kn_k = kn[k]
            ks_k = ks[k]
            brk = breakable[k] != 0
            # the yield and softening laws on a breakable interface; platen bonds stay elastic
            yielding = plastic and brk
            ym = 0
            w_c = w_c0
            s_c = s_c0
            f_elastic = 0.0
            active = False  # some spring has plastic state: read it (else it is all zeros)
            touched = False
            if yielding:
                ym = yielded[k, 0]
                active = inelastic[k, 0] != 0
                # below f_elastic a spring at zero state is surely elastic in tension
                f_elastic = f_tension
                if LAW == SOFTENING:
                    if spread:
                        w_c = 2.0 * g_tension / sigma_t
                        s_c = 2.0 * g_shear / c_s
                    # (at zero state the cohesion is C_s A exactly: (1 - 0 / w_c)(1 - 0 / s_c) = 1)
                    f_elastic = f_tension * SAFE if w_c > 0.0 and s_c > 0.0 else -math.inf
            fx = 0.0
            fy = 0.0
            tqa = 0.0
            tqb = 0.0
            energy = 0.0
            comp = 0.0
            last_mode = 0
            for i in range(springs_per_interface):
                bit = 1 << i
                if fm & bit:
                    continue
                o = (i + 0.5 - 0.5 * springs_per_interface) * dw
                dx = d0x + o * (tbx - tax)
                dy = d0y + o * (tby - tay)
                dn = dx * nx + dy * ny
                ds = dx * tx + dy * ty
                if yielding:
                    elastic = False
                    if not active:
                        # no spring of this interface has plastic state yet (most, before the peak):
                        # the elastic trial with the expressions of `spring_plastic` at zero state,
                        # and `spring_plastic` itself only for a spring that may leave the elastic
                        # range (under both laws the shear stays elastic below the cap)
                        fn = kn_k * dn
                        fs = ks_k * ds
                        cap = f_cohesion - friction * fn
                        if cap < 0.0:
                            cap = 0.0
                        elastic = fn < f_elastic and not (abs(fs) >= cap and abs(fs) > 0.0)
                    reached = 0
                    if not elastic:
                        pn = 0.0
                        ps = 0.0
                        slip = 0.0
                        if active:
                            pn = plastic_normal[k, i]
                            ps = plastic_shear[k, i]
                            slip = plastic_slip[k, i]
                        fn, fs, pn, ps, slip, diss, reached, changed = spring_plastic(
                            LAW, dn, ds, kn_k, ks_k, f_tension, f_cohesion, friction, w_c, s_c, pn, ps, slip)
                        if changed:
                            plastic_normal[k, i] = pn
                            plastic_shear[k, i] = ps
                            plastic_slip[k, i] = slip
                            fracture_energy[k] += diss
                            touched = True
                    if reached and not ym & bit:
                        ym |= bit
                        new_failed[k] |= bit
                        if reached == CRACKED_SHEAR:
                            new_shear[k] |= bit
                        last_mode = reached
                        n_new += 1
                    if fn < 0.0:
                        comp -= fn
                    below = (bit << 1) - 1  # springs 0..i
                    if energies or ym & below == below:
                        # the elastic energy, where it is needed: sampled, or while the crack this
                        # step (all N yielded) is still possible (the same sum, in the same order);
                        # from the plastic offsets (yield), on the secant (softening)
                        e = 0.5 * fs * fs / ks_k
                        if LAW == YIELD:
                            e += 0.5 * fn * fn / kn_k
                        else:
                            e += 0.5 * fn * dn
                        energy += e
                else:
                    fn = kn_k * dn
                    fs = ks_k * ds
                    if brk:
                        # sigma >= sigma_t, or |tau| >= C_s - friction sigma, with stresses = force / (W t / N)
                        broke = 0
                        if fn >= f_tension:
                            broke = CRACKED_TENSION
                        elif abs(fs) >= f_cohesion - friction * fn:
                            broke = CRACKED_SHEAR
                        if broke:
                            fm |= bit
                            new_failed[k] |= bit
                            if broke == CRACKED_SHEAR:
                                new_shear[k] |= bit
                            last_mode = broke
                            fracture_energy[k] += 0.5 * (fn * dn + fs * ds)
                            if fn < 0.0:
                                comp -= fn
                            n_new += 1
                            continue
                    energy += 0.5 * (fn * dn + fs * ds)
                # force on B, applied midway between the two anchors
                px = -(fn * nx + fs * tx)
                py = -(fn * ny + fs * ty)
                cx = 0.5 * ((xa + rax + o * tax) + (xb + rbx + o * tbx))
                cy = 0.5 * ((ya + ray + o * tay) + (yb + rby + o * tby))
                fx += px
                fy += py
                tqa -= (cx - xa) * py - (cy - ya) * px
                tqb += (cx - xb) * py - (cy - yb) * px
            # brittle: failed springs are gone; yield, softening: yielded ones carry on until all have
            if yielding:
                if ym != yielded[k, 0]:
                    yielded[k, 0] = ym
                if touched and not active:
                    inelastic[k, 0] = 1
                mask = ym
            else:
                failed[k] = fm
                mask = fm
            if mask == all_mask:
                # the crack: the compressive force the springs carried is handed to the contact
                # (F_res, Eq. 11 sums all N); under yield and softening the springs are disabled
                # now, their elastic energy released
                failed[k] = all_mask
                interface_mode[k] = last_mode
                fres[k] = comp
                fres_pending[k] = 1
                if yielding:
                    fracture_energy[k] += energy
                    fx = 0.0
                    fy = 0.0
                    tqa = 0.0
                    tqb = 0.0
                    energy = 0.0
            elif mask != 0:
                interface_mode[k] = DAMAGED
            out_force[k, 0] = fx
            out_force[k, 1] = fy
            out_torque_a[k] = tqa
            out_torque_b[k] = tqb
            if energies:
                out_energy[k] = energy
            if b < 0:
                platen_work[a] -= fy * vpy * dt
        return n_new

    return compute_interface_forces


# one kernel per law; compute_interface_forces(..., law, ...) calls the one of its law
compute_interface_forces = specialised(_interface_forces, (BRITTLE, YIELD, SOFTENING), "law")


def interface_kernel(law: int):
    """`compute_interface_forces` compiled for ``law`` (BRITTLE, YIELD, SOFTENING): what a step calls."""
    return compute_interface_forces.kernels[law]


def bind_interface_forces(blocks, ifaces, platens, springs_per_interface, thickness, material, dt, out_force,
                          out_torque_a, out_torque_b, new_failed, new_shear) -> Bound:
    """The arguments of `compute_interface_forces` after (k0, k1, platen_vmid, out_energy)."""
    b, f, mat = blocks, ifaces, material
    return Bound(dict(
        ia=f.ia, ib=f.ib, rho_a=f.rho_a, rho_b=f.rho_b, tangent=f.tangent, width=f.width, kn=f.kn, ks=f.ks,
        breakable=f.breakable, failed=f.failed, interface_mode=f.interface_mode, fres=f.fres,
        fres_pending=f.fres_pending, position=b.position, rot=b.rot, platen_level=platens.level,
        springs_per_interface=springs_per_interface, thickness=thickness, tensile_strength=mat.tensile_strength,
        cohesion=mat.cohesion, strength_factor=f.strength_factor, friction=mat.friction, dt=dt, out_force=out_force,
        out_torque_a=out_torque_a, out_torque_b=out_torque_b, platen_work=b.platen_work,
        fracture_energy=f.fracture_energy, new_failed=new_failed, new_shear=new_shear, law=LAWS[mat.interface_law],
        yielded=f.yielded, inelastic=f.inelastic, plastic_normal=f.plastic_normal, plastic_shear=f.plastic_shear,
        plastic_slip=f.plastic_slip, g_tension=mat.fracture_energy, g_shear=mat.shear_fracture_energy))


@kernel
def spring_positions(k, i, ia, rho_a, tangent, width, springs_per_interface, position, angle):
    """World position [m] of spring i of interface k (on block A's side)."""
    a = ia[k]
    c = math.cos(angle[a])
    s = math.sin(angle[a])
    o = -0.5 * width[k] + (i + 0.5) * width[k] / springs_per_interface
    lx = rho_a[k, 0] + o * tangent[k, 0]
    ly = rho_a[k, 1] + o * tangent[k, 1]
    return position[a, 0] + c * lx - s * ly, position[a, 1] + s * lx + c * ly


@kernel
def collect_failures(new_failed, new_shear, ia, rho_a, tangent, width, springs_per_interface, position, angle,
                     out_iface, out_spring, out_shear, out_xy):
    """Move the failures flagged in new_failed into event arrays and clear the flags."""
    m = 0
    for k in range(new_failed.shape[0]):
        nf = new_failed[k]
        if nf == 0:
            continue
        for i in range(springs_per_interface):
            if nf & (1 << i):
                out_iface[m] = k
                out_spring[m] = i
                out_shear[m] = 1 if new_shear[k] & (1 << i) else 0
                x, y = spring_positions(k, i, ia, rho_a, tangent, width, springs_per_interface, position, angle)
                out_xy[m, 0] = x
                out_xy[m, 1] = y
                m += 1
        new_failed[k] = 0
        new_shear[k] = 0
    return m


def stable_time_step_bound(ia, ib, rho_a, rho_b, tangent, width, kn, ks, springs_per_interface, mass, inertia):
    """Per-block bound on omega^2 [1/s^2] from the springs (numpy, run once).

    For a spring of stiffness k along unit e at arm r from a centroid, the block's 3x3
    stiffness is k [e; r x e][e; r x e]^T; summing k (1/m + (r x e)^2 / I) over the springs
    of a block, doubled for the coupling to its neighbours (Gershgorin), bounds the largest
    eigenvalue of M^-1 K.
    """
    n = len(mass)
    bound = np.zeros(n)
    offs = (np.arange(springs_per_interface) + 0.5) / springs_per_interface - 0.5
    t = tangent
    nrm = np.stack([-t[:, 1], t[:, 0]], axis=1)
    rows = 65536  # interfaces at a time (the sums keep their order: side, spring, interface)
    for side, idx, rho in ((0, ia, rho_a), (1, ib, rho_b)):
        for o in offs:
            for a in range(0, len(idx), rows):
                s = slice(a, a + rows)
                ok = np.nonzero(idx[s] >= 0)[0] + a
                j = idx[ok]
                tk = t[ok]
                r = rho[ok] + (o * width[ok])[:, None] * tk
                rxn = r[:, 0] * nrm[ok, 1] - r[:, 1] * nrm[ok, 0]
                rxt = r[:, 0] * tk[:, 1] - r[:, 1] * tk[:, 0]
                val = (kn[ok] * (1.0 / mass[j] + rxn ** 2 / inertia[j])
                       + ks[ok] * (1.0 / mass[j] + rxt ** 2 / inertia[j]))
                np.add.at(bound, j, val)
    return 2.0 * bound
