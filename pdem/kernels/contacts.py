"""Contacts of the discrete state (paper §2.3): detection and the area-based force law.

Detection has three levels: a cell grid with a Verlet skin gives candidate pairs (level 1,
`build_candidates`, rebuilt when a block has moved 0.4 skin); bounding circles and
the separating-axis test reject pairs that cannot touch (level 2); the exact intersection
of the two convex polygons gives the overlap (level 3).

Force law, with A the overlap area, t the thickness and l0 the reference length
(``reference_length``), K the unloading factor (``unloading_factor``) and mu_k the
friction (``contact_friction``, ``platen_friction``):
loading (A >= A_max)  Fn = F_res + t (a1 A / l0 + a2 A^2 / l0^3)           (Eq. 11)
unloading             Fn = Fn_max - K (A_max - A) dFn/dA|A_max, Fn >= 0    (Eq. 12)
shear, "velocity"     Fs = -mu_k Fn (U_rel . U_s) U_s                      (Eqs. 9, 13)
shear, "spring"       u_t += (v_rel . t) dt, Fs = -k_t u_t t, |Fs| <= mu_k Fn  (Cundall-Strack)
U_s is the chord P1P2 between the two boundary crossings; the normal is perpendicular to
it and pushes each block away from the overlap; both act at the overlap's centroid.
U_rel is the direction of A's velocity v_rel relative to B there; t is the normal turned by
+90 degrees, k_t = kt_ratio dFn/d(delta) (`normal_stiffness`). History (A_max, Fn_max, F_res,
u_t) is released when the pair separates.
"""

import math

import numpy as np

from .geometry import (MAXV, boundary_crossings, clip_convex, convex_distance, polygon_area_centroid,
                       separating_axis, vertices_on_boundary, world_vertices)
from .jit import Bound, inline_kernel, kernel, specialised



@kernel
def loading_force(area, fres, thickness, a1, a2, reference_length):
    l0 = reference_length
    return fres + thickness * (a1 * area / l0 + a2 * area * area / (l0 * l0 * l0))


@kernel
def normal_force(area, amax, fnmax, fres, thickness, a1, a2, reference_length, unloading_factor):
    """Normal force [N] and the updated (amax, fnmax) of the loading/unloading law."""
    if area >= amax:
        fn = loading_force(area, fres, thickness, a1, a2, reference_length)
        return fn, area, fn
    l0 = reference_length
    slope = thickness * (a1 / l0 + 2.0 * a2 * amax / (l0 * l0 * l0))
    fn = fnmax - unloading_factor * (amax - area) * slope
    if fn < 0.0:
        fn = 0.0
    return fn, amax, fnmax


@kernel
def normal_stiffness(area, chord, thickness, a1, a2, reference_length):
    """dFn/d(delta) [N/m] of the loading law at overlap ``area``: dFn/dA times dA/d(delta) = the
    chord |P1P2| [m] (the overlap grows by chord x d(delta) when the bodies approach by d(delta))."""
    l0 = reference_length
    return thickness * (a1 / l0 + 2.0 * a2 * area / (l0 * l0 * l0)) * chord


@kernel
def tangential_spring(ut, kt, cap):
    """Force [N] along the tangent of the incremental tangential spring (Cundall-Strack) with the
    accumulated displacement ``ut`` [m], stiffness ``kt`` [N/m] and slip limit ``cap`` = mu Fn [N]:
    -kt ut, or -cap sign(ut) when sliding, with ut rescaled to the cap. Returns (force, ut)."""
    ft = -kt * ut
    if abs(ft) > cap:
        ft = cap if ft > 0.0 else -cap
        ut = -ft / kt
    return ft, ut


@kernel
def pair_contact(a, b, amax, fnmax, fres, position, rot, velocity, angular_velocity, radius, area, shape_ptr, shape_xy,
                 thickness, a1, a2, reference_length, unloading_factor, contact_friction, work, cross):
    """Contact of blocks a and b (a has the lower gid).

    Returns (touching, fx_on_b, fy_on_b, torque_a, torque_b, amax, fnmax, overlap/min area,
    fres_used). ``fres`` < 0 means "carry the springs' compression -fres over at this first
    touch"; the returned fres_used is the value to keep.
    """
    r = hinted_contact(a, b, amax, fnmax, fres, position, rot, velocity, angular_velocity, radius, area, shape_ptr,
                       shape_xy, thickness, a1, a2, reference_length, unloading_factor, contact_friction, False, 0.0,
                       0.0, 0.0, work, cross, -1)
    return r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]


@inline_kernel
def hinted_contact(a, b, amax, fnmax, fres, position, rot, velocity, angular_velocity, radius, area, shape_ptr,
                   shape_xy, thickness, a1, a2, reference_length, unloading_factor, contact_friction, spring, kt_ratio,
                   dt, ut, work, cross, hint):
    """`pair_contact` with the pair's separating-edge ``hint`` (`geometry.separating_axis`) and,
    with ``spring``, the tangential spring (`tangential_spring`) of displacement ``ut`` [m];
    returns its values, the new ut and the new hint. Inlined into the loops over pairs."""
    pa = work[0]
    pb = work[1]
    ov = work[2]
    tmp = work[3]
    dxc = position[b, 0] - position[a, 0]
    dyc = position[b, 1] - position[a, 1]
    rs = radius[a] + radius[b]
    if dxc * dxc + dyc * dyc >= rs * rs:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, hint
    na = world_vertices(a, position, rot, shape_ptr, shape_xy, pa)
    nb = world_vertices(b, position, rot, shape_ptr, shape_xy, pb)
    separated, hint = separating_axis(pa, na, pb, nb, hint)
    if separated:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, hint
    m = clip_convex(pa, na, pb, nb, ov, tmp)
    ar, gx, gy = polygon_area_centroid(ov, m)
    if ar <= 0.0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, hint
    ratio = ar / min(area[a], area[b])
    if fres < 0.0:
        # carry the springs' compression over without a jump in force
        fres = max(0.0, -fres - loading_force(ar, 0.0, thickness, a1, a2, reference_length))
    fn, amax, fnmax = normal_force(ar, amax, fnmax, fres, thickness, a1, a2, reference_length, unloading_factor)
    # chord P1P2 between the boundary crossings (farthest pair); else the centroid line
    nc = boundary_crossings(pa, na, pb, nb, cross)
    if nc & 1:  # a crossing lost to round-off at a vertex lying on the other's edge
        nc = vertices_on_boundary(pa, na, pb, nb, cross, nc)
    sx = 0.0
    sy = 0.0
    best = 0.0
    # (ties, to round-off, as two squares turned by 90 degrees make: the chord most nearly
    # perpendicular to the centroid line, so that the pair's order does not pick it)
    tie = 0.0
    for i in range(nc):
        for j in range(i + 1, nc):
            ex = cross[i, 0] - cross[j, 0]
            ey = cross[i, 1] - cross[j, 1]
            d2 = ex * ex + ey * ey
            if d2 > best * (1.0 + 1e-9):
                best = d2
                sx = ex
                sy = ey
                tie = -1.0
            elif d2 >= best * (1.0 - 1e-9) and d2 > 0.0:
                if tie < 0.0:
                    c0 = sx * dyc - sy * dxc
                    tie = c0 * c0 / (sx * sx + sy * sy)
                c1 = ex * dyc - ey * dxc
                score = c1 * c1 / d2
                if score > tie * (1.0 + 1e-9):
                    best = max(best, d2)
                    sx = ex
                    sy = ey
                    tie = score
    if best > 0.0:
        s_len = math.sqrt(best)
        usx = sx / s_len
        usy = sy / s_len
        nx = -usy
        ny = usx
        # the normal force on A points from the overlap towards A
        if nx * (position[a, 0] - gx) + ny * (position[a, 1] - gy) < 0.0:
            nx = -nx
            ny = -ny
    else:  # no crossings (one block inside the other): along the centroid line, B to A
        d = math.sqrt(dxc * dxc + dyc * dyc)
        if d > 0.0:
            nx = -dxc / d
            ny = -dyc / d
        else:
            nx = -1.0
            ny = 0.0
        usx = -ny
        usy = nx
    rax = gx - position[a, 0]
    ray = gy - position[a, 1]
    rbx = gx - position[b, 0]
    rby = gy - position[b, 1]
    vrx = (velocity[a, 0] - angular_velocity[a] * ray) - (velocity[b, 0] - angular_velocity[b] * rby)
    vry = (velocity[a, 1] + angular_velocity[a] * rax) - (velocity[b, 1] + angular_velocity[b] * rbx)
    vr = math.sqrt(vrx * vrx + vry * vry)
    fsx = 0.0
    fsy = 0.0
    if spring:
        # tangent: the normal turned by +90 degrees (the normal's sense is fixed: towards A)
        tx = -ny
        ty = nx
        chord = math.sqrt(best) if best > 0.0 else math.sqrt(ar)
        kt = kt_ratio * normal_stiffness(ar, chord, thickness, a1, a2, reference_length)
        ft, ut = tangential_spring(ut + (vrx * tx + vry * ty) * dt, kt, contact_friction * fn)
        fsx = ft * tx
        fsy = ft * ty
    elif vr > 0.0 and contact_friction > 0.0:
        proj = (vrx * usx + vry * usy) / vr
        fsx = -contact_friction * fn * proj * usx
        fsy = -contact_friction * fn * proj * usy
    fax = fn * nx + fsx
    fay = fn * ny + fsy
    return (True, -fax, -fay, rax * fay - ray * fax, -(rbx * fay - rby * fax), amax, fnmax, ratio, fres, ut, hint)


def _contact_forces(SPRING):
    """`compute_contact_forces` compiled for one friction model (`jit.specialised`): ``SPRING``
    (contact.friction_model = 'spring') is a constant in it, and in the inlined pair law."""

    @kernel
    def compute_contact_forces(c0, c1, ca, cb, gap, moved, amax, fnmax, ut, position, rot, velocity, angular_velocity,
                               radius, area, shape_ptr, shape_xy, thickness, a1, a2, reference_length, unloading_factor,
                               contact_friction, spring, kt_ratio, dt, out_force, out_torque_a, out_torque_b, work,
                               hints):
        """Contacts of the candidate pairs c0 <= c < c1 (blocks without an interface). out_force[c] is the force
        on B [N]. Returns (touching pairs, largest overlap / smaller block area, its pair index).

        A pair whose gap at the last rebuild exceeds what its two blocks have moved since
        (``moved``: |dx| + r |dtheta|) cannot touch and is skipped without geometry.
        ``work`` is scratch of shape (4, MAXV, 2); ``hints`` (int8, per pair) the separating edges
        of the last evaluation (`geometry.separating_axis`). With ``spring`` (contact.friction_model =
        'spring'), ``ut`` (m, 1) [m] is each pair's tangential spring displacement, reset when it
        separates; (m, 0) and never read otherwise."""
        cross = np.empty((MAXV, 2))  # two convex blocks cross at most 2 x 32 times
        n_touch = 0
        worst = 0.0
        worst_c = -1
        for c in range(c0, c1):
            if moved[ca[c]] + moved[cb[c]] < gap[c]:
                out_force[c, 0] = 0.0
                out_force[c, 1] = 0.0
                out_torque_a[c] = 0.0
                out_torque_b[c] = 0.0
                amax[c] = 0.0
                fnmax[c] = 0.0
                if SPRING:
                    ut[c, 0] = 0.0
                continue
            touch, fx, fy, ta, tb, am, fm, ratio, _, u, hints[c] = hinted_contact(
                ca[c], cb[c], amax[c], fnmax[c], 0.0, position, rot, velocity, angular_velocity, radius, area,
                shape_ptr, shape_xy, thickness, a1, a2, reference_length, unloading_factor, contact_friction, SPRING,
                kt_ratio, dt, ut[c, 0] if SPRING else 0.0, work, cross, hints[c])
            if SPRING:
                ut[c, 0] = u
            out_force[c, 0] = fx
            out_force[c, 1] = fy
            out_torque_a[c] = ta
            out_torque_b[c] = tb
            amax[c] = am
            fnmax[c] = fm
            if touch:
                n_touch += 1
                if ratio > worst:
                    worst = ratio
                    worst_c = c
        return n_touch, worst, worst_c

    return compute_contact_forces


# without and with the tangential springs; compute_contact_forces(...) calls the one of its ``spring``
compute_contact_forces = specialised(_contact_forces, (False, True), "spring", bool)


def _crack_contacts(SPRING):
    """`compute_crack_contacts` compiled for one friction model, as `_contact_forces`."""

    @kernel
    def compute_crack_contacts(cracked, ia, ib, amax, fnmax, fres, fres_pending, ut, position, rot, velocity,
                               angular_velocity, radius, area, shape_ptr, shape_xy, thickness, a1, a2, reference_length,
                               unloading_factor, contact_friction, spring, kt_ratio, dt, out_force, out_torque_a,
                               out_torque_b, work, hints):
        """Contacts of cracked interfaces, written into the interfaces' own force slots.

        F_res (the springs' compression at cracking) enters the loading law and is released
        when the pair separates. Returns (touching pairs, largest overlap ratio, its interface).
        ``hints`` (int8, per interface): separating edges, and ``ut`` the tangential spring
        displacements ((k, 1), or (k, 0) without ``spring``), as for `compute_contact_forces`.
        """
        cross = np.empty((MAXV, 2))  # two convex blocks cross at most 2 x 32 times
        n_touch = 0
        worst = 0.0
        worst_k = -1
        for j in range(cracked.shape[0]):
            k = cracked[j]
            f0 = -fres[k] if fres_pending[k] else fres[k]
            touch, fx, fy, ta, tb, am, fm, ratio, fr, u, hints[k] = hinted_contact(
                ia[k], ib[k], amax[k], fnmax[k], f0, position, rot, velocity, angular_velocity, radius, area, shape_ptr,
                shape_xy, thickness, a1, a2, reference_length, unloading_factor, contact_friction, SPRING, kt_ratio, dt,
                ut[k, 0] if SPRING else 0.0, work, cross, hints[k])
            if SPRING:
                ut[k, 0] = u
            out_force[k, 0] = fx
            out_force[k, 1] = fy
            out_torque_a[k] = ta
            out_torque_b[k] = tb
            amax[k] = am
            fnmax[k] = fm
            if touch:
                fres[k] = fr
                n_touch += 1
                if ratio > worst:
                    worst = ratio
                    worst_k = k
            else:
                fres[k] = 0.0
            fres_pending[k] = 0
        return n_touch, worst, worst_k

    return compute_crack_contacts


# without and with the tangential springs; compute_crack_contacts(...) calls the one of its ``spring``
compute_crack_contacts = specialised(_crack_contacts, (False, True), "spring", bool)


def contact_kernels(spring: bool) -> tuple:
    """(`compute_contact_forces`, `compute_crack_contacts`) compiled for ``spring``: what a step calls."""
    return compute_contact_forces.kernels[bool(spring)], compute_crack_contacts.kernels[bool(spring)]


def bind_contact_forces(blocks, contacts, moved, thickness, law, friction, work) -> Bound:
    """The arguments of `compute_contact_forces` after (c0, c1); ``law`` is (a1, a2,
    reference_length, unloading_factor), ``friction`` (contact_friction, spring, kt_ratio, dt)."""
    b, c = blocks, contacts
    a1, a2, reference_length, unloading_factor = law
    contact_friction, spring, kt_ratio, dt = friction
    return Bound(dict(
        ca=c.ia, cb=c.ib, gap=c.gap, moved=moved, amax=c.amax, fnmax=c.fnmax, ut=c.ut, position=b.position, rot=b.rot,
        velocity=b.velocity, angular_velocity=b.angular_velocity, radius=b.radius, area=b.area, shape_ptr=b.shape_ptr,
        shape_xy=b.shape_xy, thickness=thickness, a1=a1, a2=a2, reference_length=reference_length,
        unloading_factor=unloading_factor, contact_friction=contact_friction, spring=spring, kt_ratio=kt_ratio, dt=dt,
        out_force=c.force, out_torque_a=c.ta, out_torque_b=c.tb, work=work, hints=c.hint))


def bind_crack_contacts(blocks, ifaces, thickness, law, friction, out_force, out_torque_a, out_torque_b, work,
                        hints) -> Bound:
    """The arguments of `compute_crack_contacts` after ``cracked`` (which grows as interfaces crack);
    ``law`` and ``friction`` as for `bind_contact_forces`."""
    b, f = blocks, ifaces
    a1, a2, reference_length, unloading_factor = law
    contact_friction, spring, kt_ratio, dt = friction
    return Bound(dict(
        ia=f.ia, ib=f.ib, amax=f.contact_amax, fnmax=f.contact_fnmax, fres=f.fres, fres_pending=f.fres_pending,
        ut=f.contact_ut, position=b.position, rot=b.rot, velocity=b.velocity, angular_velocity=b.angular_velocity,
        radius=b.radius, area=b.area, shape_ptr=b.shape_ptr, shape_xy=b.shape_xy, thickness=thickness, a1=a1, a2=a2,
        reference_length=reference_length, unloading_factor=unloading_factor, contact_friction=contact_friction,
        spring=spring, kt_ratio=kt_ratio, dt=dt, out_force=out_force, out_torque_a=out_torque_a,
        out_torque_b=out_torque_b, work=work, hints=hints))


@kernel
def _in_sorted_keys(keys, key):
    """Whether ``key`` is one of the sorted ``keys`` (binary search)."""
    lo, hi = 0, keys.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if keys[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    return lo < keys.shape[0] and keys[lo] == key


@kernel
def build_candidates(n_local, n_owned, position, radius, block_id, skin, n_global, bonded, out_a, out_b):
    """Level 1: pairs (lower gid first) whose bounding circles, grown by the skin, overlap,
    but for pairs of two blocks from ``n_owned`` on (ghosts: another rank's pairs) and pairs
    whose key ``gid_a * n_global + gid_b`` is one of the sorted ``bonded`` (joined by an
    interface, handled through it).

    Blocks are binned on a grid of cell size 2 max(radius) + skin. Returns the pair count,
    or -needed when out_a is too small.
    """
    if n_local < 2:
        return 0
    rmax = 0.0
    xmin = math.inf
    ymin = math.inf
    xmax = -math.inf
    ymax = -math.inf
    for i in range(n_local):
        rmax = max(rmax, radius[i])
        xmin = min(xmin, position[i, 0])
        ymin = min(ymin, position[i, 1])
        xmax = max(xmax, position[i, 0])
        ymax = max(ymax, position[i, 1])
    cell = 2.0 * rmax + skin
    nx = int((xmax - xmin) / cell) + 1
    ny = int((ymax - ymin) / cell) + 1
    # bound the grid for runaway fragments: at most ~4 cells per block
    while nx * ny > 4 * n_local + 16:
        cell *= 2.0
        nx = int((xmax - xmin) / cell) + 1
        ny = int((ymax - ymin) / cell) + 1
    head = -np.ones(nx * ny, dtype=np.int64)
    nxt = np.empty(n_local, dtype=np.int64)
    cx = np.empty(n_local, dtype=np.int64)
    cy = np.empty(n_local, dtype=np.int64)
    for i in range(n_local):
        ix = int((position[i, 0] - xmin) / cell)
        iy = int((position[i, 1] - ymin) / cell)
        cx[i] = ix
        cy[i] = iy
        nxt[i] = head[ix * ny + iy]
        head[ix * ny + iy] = i
    m = 0
    cap = out_a.shape[0]
    for i in range(n_local):
        for jx in range(max(cx[i] - 1, 0), min(cx[i] + 2, nx)):
            for jy in range(max(cy[i] - 1, 0), min(cy[i] + 2, ny)):
                j = head[jx * ny + jy]
                while j >= 0:
                    if block_id[j] > block_id[i] and (i < n_owned or j < n_owned):
                        dx = position[j, 0] - position[i, 0]
                        dy = position[j, 1] - position[i, 1]
                        rr = radius[i] + radius[j] + skin
                        if dx * dx + dy * dy < rr * rr and not _in_sorted_keys(
                                bonded, block_id[i] * n_global + block_id[j]):
                            if m < cap:
                                out_a[m] = i
                                out_b[m] = j
                            m += 1
                    j = nxt[j]
    if m > cap:
        return -m
    return m


@kernel
def candidate_gaps(ca, cb, position, rot, shape_ptr, shape_xy, out_gap, work):
    """Distance between the two polygons of every candidate pair at rebuild time [m]."""
    pa = work[0]
    pb = work[1]
    for c in range(ca.shape[0]):
        na = world_vertices(ca[c], position, rot, shape_ptr, shape_xy, pa)
        nb = world_vertices(cb[c], position, rot, shape_ptr, shape_xy, pb)
        out_gap[c] = convex_distance(pa, na, pb, nb)
