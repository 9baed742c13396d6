"""Simulation state as struct-of-arrays: blocks, interfaces, contacts, platens, and the
records that move them between ranks and into checkpoints. The persistent fields, their
dtypes and the codes stored in them are those of the table in pdem/fields.py (re-exported
here).

Blocks are stored owned-first with ghosts appended (``n_owned``, ``n_ghost``); a single-rank
run has no ghosts. ``block_id`` is the block's global id (gid, its cell index in the
assembly), fixed for the whole run; pairs are keyed by global ids and always oriented
lower gid first.
Shapes are vertex offsets from the centroid in the block frame (angle 0), in CSR form.

Interfaces join block A (``ia``) to block B (``ib``), or to platen k when ``ib = -1 - k``
(local indices, int32; the global ids ``block_a``, ``block_b`` are int64).
Their geometry is stored in the bodies' frames at angle 0: the spring rectangle's centre
relative to each centroid (``rho_a``, ``rho_b``) and the shear direction ``tangent``; the
normal is (-t_y, t_x), from A to B. ``failed`` is a bit mask of the failed springs.

Contacts are the candidate pairs of blocks without an interface (the Verlet list), with
their history (``amax``, ``fnmax``, ``ut``) and force slots, interior pairs (both blocks owned) first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import memory
from ..errors import InputError
from ..fields import (BLOCK_ARRAYS, BLOCK_DTYPES, BLOCK_FIELDS, FIELDS, IFACE_DTYPES, INTERFACE_FIELDS, empty,
                     features_of, trailing)
# re-exported: the modules that import the codes and the schema from the state
from ..fields import (BOTTOM, CRACKED, CRACKED_SHEAR, CRACKED_TENSION, DAMAGED, EVENT_KEYS,  # noqa: F401
                     EVENT_ORDER, EVENT_RECORD, EVENT_TYPES, EXTERNAL_FORCE, IFACE_ARRAYS, INTACT, PRESCRIBED_X, PRESCRIBED_Y, TOP)
from ..specimen.interfaces import block_pair_geometry, platen_geometry
from ..specimen.strength import strength_factors
from ..specimen.tessellation import contact_shapes

@dataclass
class Blocks:
    block_id: np.ndarray  # (n,) int64 global id
    position: np.ndarray  # (n, 2) [m], centroid
    angle: np.ndarray  # (n,) [rad]
    rot: np.ndarray  # (n, 2) (cos, sin) of angle, as computed by the integrator
    velocity: np.ndarray  # (n, 2) [m/s] at the last half step
    angular_velocity: np.ndarray  # (n,) [rad/s] at the last half step
    mass: np.ndarray  # (n,) [kg]
    inertia: np.ndarray  # (n,) [kg m^2] about the centroid
    radius: np.ndarray  # (n,) [m] bounding circle about the centroid
    area: np.ndarray  # (n,) [m^2]
    fixed: np.ndarray  # (n,) int8
    shape_ptr: np.ndarray  # (n+1,) int64
    shape_xy: np.ndarray  # (m, 2) [m]
    damping_energy: np.ndarray  # (n,) [J] energy lost to damping so far
    gravity_work: np.ndarray  # (n,) [J] work of gravity so far
    contact_work: np.ndarray  # (n,) [J] work of contact forces on the block so far
    platen_work: np.ndarray  # (n,) [J] work of the platens on the block so far (its contacts, or its bond)
    platen_amax: np.ndarray  # (n, 2) [m^2] A_max of the contact with the bottom / top platen
    platen_fnmax: np.ndarray  # (n, 2) [N] Fn_max of that contact
    platen_ut: np.ndarray  # (n, 2) [m] tangential spring displacement of that contact (along x); (n, 0) unless
    # friction_model = 'spring' (a field of a `fields.FeatureDim`: zero-width where the job does not use it)
    group: np.ndarray  # (n,) int32 index of the block's [[groups]] table, -1 for none
    prescribed: np.ndarray  # (n,) int8 bits: PRESCRIBED_X, PRESCRIBED_Y (moved kinematically), EXTERNAL_FORCE
    # (the prescribed velocity and force are the group's, pdem/state/groups.py: GroupInfo)
    initial_position: np.ndarray  # (n, 2) [m] initial centroid (group displacements)
    group_work: np.ndarray  # (n,) [J] work of the group condition on the block so far
    gauge: np.ndarray  # (n,) int8 GAUGE_LEFT, GAUGE_RIGHT: a block of the lateral gauge (pdem/state/model.py), else 0
    n_owned: int
    n_ghost: int = 0

    @property
    def n(self) -> int:
        return self.n_owned + self.n_ghost


@dataclass
class Interfaces:
    interface_id: np.ndarray  # (k,) int64 global id
    ia: np.ndarray  # (k,) int32 local index of block A
    ib: np.ndarray  # (k,) int32 local index of block B, or -1 - platen
    block_a: np.ndarray  # (k,) int64 global id of block A
    block_b: np.ndarray  # (k,) int64 global id of block B, -1 - platen for platen bonds
    rho_a: np.ndarray  # (k, 2) [m]
    rho_b: np.ndarray  # (k, 2) [m]
    tangent: np.ndarray  # (k, 2)
    length: np.ndarray  # (k,) L [m]
    width: np.ndarray  # (k,) W [m]
    kn: np.ndarray  # (k,) [N/m] per spring
    ks: np.ndarray  # (k,) [N/m] per spring
    breakable: np.ndarray  # (k,) int8
    failed: np.ndarray  # (k,) int32 bit mask of failed springs
    interface_mode: np.ndarray  # (k,) int8: INTACT, DAMAGED, CRACKED_TENSION, CRACKED_SHEAR
    fres: np.ndarray  # (k,) [N] compressive force carried over to the contact at cracking
    fres_pending: np.ndarray  # (k,) int8: 1 until the first contact evaluation after cracking
    contact_amax: np.ndarray  # (k,) [m^2] A_max of the contact of a cracked interface
    contact_fnmax: np.ndarray  # (k,) [N] Fn_max of that contact
    contact_ut: np.ndarray  # (k, 1) [m] tangential spring displacement of that contact; (k, 0) unless 'spring'
    fracture_energy: np.ndarray  # (k,) [J] energy dissipated by its springs
    strength_factor: np.ndarray  # (k, 1) factor of sigma_t and C_s of its springs; (k, 0) without strength_spread
    yielded: np.ndarray  # (k, 1) int32 bit mask of yielded (yield) or fully softened (softening) springs; (k, 0)
    inelastic: np.ndarray  # (k, 1) int8: 1 once a spring has plastic state (yield, softening); (k, 0)
    plastic_normal: np.ndarray  # (k, N) [m] per spring ((k, 0) under brittle): plastic offset / inelastic opening
    plastic_shear: np.ndarray  # (k, N) [m] per spring: plastic shear offset
    plastic_slip: np.ndarray  # (k, N) [m] per spring: accumulated plastic slip

    @property
    def n(self) -> int:
        return len(self.interface_id)


@dataclass
class Contacts:
    """Candidate pairs of blocks without an interface, rebuilt at every Verlet rebuild
    (pdem/run/detection.py); the first ``n_inner`` join two owned blocks."""

    ia: np.ndarray  # (m,) int32 local index of block A (the lower gid)
    ib: np.ndarray  # (m,) int32 local index of block B
    key: np.ndarray  # (m,) int64 block_a * n_global + block_b, the pair's identity
    amax: np.ndarray  # (m,) [m^2] A_max of the contact (history)
    fnmax: np.ndarray  # (m,) [N] Fn_max of the contact (history)
    ut: np.ndarray  # (m, 1) [m] tangential spring displacement along the tangent (history; friction_model =
    # 'spring'), (m, 0) otherwise
    gap: np.ndarray  # (m,) [m] separation bound at the rebuild
    force: np.ndarray  # (m, 2) [N] force on B
    ta: np.ndarray  # (m,) [N m] torque on A about its centroid
    tb: np.ndarray  # (m,) [N m] torque on B
    hint: np.ndarray  # (m,) int8 separating edges of the last evaluation (speed only)
    adj_ptr: np.ndarray  # (n_owned+1,) int32 contact adjacency of the owned blocks (CSR)
    adj_code: np.ndarray  # int32 entries 2 pair + side (0: block A), sorted by partner gid
    n_inner: int = 0

    @property
    def n(self) -> int:
        return len(self.key)


@dataclass
class Platens:
    """The two rigid platens: lines y = level[k] with prescribed vertical motion."""

    active: bool
    level0: np.ndarray  # (2,) initial y of bottom, top [m]
    level: np.ndarray  # (2,) current y [m]
    velocity: np.ndarray  # (2,) current vertical velocity [m/s]
    friction: float
    bonded: bool

    @property
    def displacement(self) -> float:
        """Closing displacement of the platens [m] (positive when they approach)."""
        return float((self.level[BOTTOM] - self.level0[BOTTOM]) - (self.level[TOP] - self.level0[TOP]))


def build_blocks(asm, job) -> Blocks:
    t = job.specimen.thickness
    rho = job.material.density
    n = asm.n_cells
    # the contact shape is the cell, or its convex hull where the cell is not convex
    shape_ptr, shape_xy = contact_shapes(asm.vert_ptr, asm.verts, asm.centroid)
    owner = np.repeat(np.arange(n), np.diff(shape_ptr))
    radius = np.zeros(n)
    np.maximum.at(radius, owner, np.hypot(shape_xy[:, 0], shape_xy[:, 1]))
    z = memory.zeros  # the state that starts at zero (`fields.STARTS_ZERO`): pages only as a run writes them
    return Blocks(
        block_id=np.arange(n, dtype=np.int64), position=asm.centroid.copy(), angle=z(n),
        rot=np.column_stack([np.ones(n), np.zeros(n)]),
        velocity=z((n, 2)), angular_velocity=z(n),
        mass=rho * t * asm.area, inertia=rho * t * asm.polar_moment, radius=radius, area=asm.area.copy(),
        fixed=asm.fixed.astype(np.int8).copy(), shape_ptr=shape_ptr, shape_xy=shape_xy,
        damping_energy=z(n), gravity_work=z(n), contact_work=z(n), platen_work=z(n),
        platen_amax=z((n, 2)), platen_fnmax=z((n, 2)),
        platen_ut=z((n,) + trailing(FIELDS["platen_ut"], features_of(job))),
        group=-np.ones(n, dtype=np.int32),
        prescribed=np.zeros(n, dtype=np.int8), initial_position=asm.centroid.copy(), group_work=z(n),
        gauge=np.zeros(n, dtype=np.int8), n_owned=n)


GEOMETRY_ROWS = 65536  # interfaces per piece of the geometry (elementwise: any piece size gives the same bits)


def build_interfaces(asm, job, platen_edges=None) -> Interfaces:
    """Block-block interfaces of the assembly, plus block-platen bonds when given.

    ``platen_edges`` is a list of (platen index, cells, P, Q, outward normal).
    """
    mat, spec = job.material, job.specimen
    f = spec.aggregate_fraction
    nsp = mat.springs_per_interface
    e = mat.young_modulus
    g = e / (2.0 * (1.0 + mat.poisson_ratio))
    t = spec.thickness
    c = asm.centroid
    ia = asm.pairs[:, 0].copy()
    ib = asm.pairs[:, 1].copy()
    geo = {"tangent": np.empty((len(ia), 2)), "length": np.empty(len(ia)), "width": np.empty(len(ia))}
    rho_a, rho_b = np.empty((len(ia), 2)), np.empty((len(ia), 2))
    for a in range(0, len(ia), GEOMETRY_ROWS):  # a piece at a time: no temporaries of every pair
        s = slice(a, a + GEOMETRY_ROWS)
        ca, cb = c[ia[s]], c[ib[s]]
        piece = block_pair_geometry(ca, cb, asm.edges[s, 0], asm.edges[s, 1], f, first=a)
        for key in geo:
            geo[key][s] = piece[key]
        rho_a[s] = piece["center"] - ca
        rho_b[s] = piece["center"] - cb
        del piece, ca, cb
    parts = [(ia, ib, rho_a, rho_b, geo, np.ones(len(ia), dtype=np.int8))]
    for k, cells, p, q, outward in platen_edges or []:
        if len(cells) == 0:
            continue
        gp = platen_geometry(c[cells], p, q, f, outward)
        level = p[:, 1]
        ref = np.stack([np.zeros_like(level), level], axis=1)  # platen reference point (0, y_platen)
        parts.append((cells, np.full(len(cells), -1 - k, dtype=np.int64), gp["center"] - c[cells],
                      gp["center"] - ref, gp, np.zeros(len(cells), dtype=np.int8)))
    # one part: its arrays as they are (no concatenated copies alive beside them)
    one = len(parts) == 1
    cols = [parts[0][i] if one else np.concatenate([p[i] for p in parts]) for i in (0, 1, 2, 3, 5)]
    geo_cat = {key: parts[0][4][key] if one else np.concatenate([p[4][key] for p in parts])
               for key in ("tangent", "length", "width")}
    del geo, parts, ia, ib
    length, width = geo_cat["length"], geo_cat["width"]
    if np.any(length <= 0) or np.any(width <= 0):
        raise InputError("specimen: an interface has zero paste length or width (degenerate cell)")
    ia_all, ib_all = cols[0].astype(np.int64), cols[1].astype(np.int64)  # copies: block_a, block_b
    rho_a, rho_b, breakable = cols[2], cols[3], cols[4]
    del cols
    k = len(ia_all)
    kn = e * width * t / (length * nsp)
    ks = g * width * t / (length * nsp)
    feats = features_of(job)
    # the job's optional fields: zero-width where it does not use them (pdem/fields.py)
    opt = {name: memory.zeros((k,) + trailing(FIELDS[name], feats), IFACE_DTYPES[name])
           for name in ("contact_ut", "strength_factor", "yielded", "inelastic", "plastic_normal", "plastic_shear",
                        "plastic_slip")}
    if mat.strength_spread > 0:  # one Weibull factor per interface id
        opt["strength_factor"][:, 0] = strength_factors(spec.seed, np.arange(k), mat.strength_spread)
    return Interfaces(
        interface_id=np.arange(k, dtype=np.int64), ia=ia_all.astype(np.int32), ib=ib_all.astype(np.int32),
        block_a=ia_all, block_b=ib_all,
        rho_a=rho_a, rho_b=rho_b, tangent=geo_cat["tangent"], length=length, width=width, kn=kn, ks=ks,
        breakable=breakable, failed=memory.zeros(k, np.int32), interface_mode=memory.zeros(k, np.int8),
        fres=memory.zeros(k), fres_pending=memory.zeros(k, np.int8), contact_amax=memory.zeros(k),
        contact_fnmax=memory.zeros(k), fracture_energy=memory.zeros(k), **opt)


# ---------------------------------------------------------------------- records
# The persistent per-block and per-interface arrays (what migrates with a block, what a
# checkpoint holds), their dtypes and shapes, and the crack event schema are those of the
# table in pdem/fields.py: BLOCK_ARRAYS, IFACE_ARRAYS, EVENT_KEYS, EVENT_TYPES. Everything
# else is derived or scratch and rebuilt locally.


def failed_count(failed: np.ndarray) -> np.ndarray:
    """Number of failed springs of each interface, from its ``failed`` bit mask."""
    a = np.asarray(failed).astype(np.uint32)
    c = np.zeros(a.shape, dtype=np.int64)
    while np.any(a):
        c += (a & 1).astype(np.int64)
        a = a >> 1
    return c


def take_blocks(b: Blocks, idx) -> dict:
    """The records of blocks ``idx`` (local indices) as a dict of arrays."""
    idx = np.asarray(idx, dtype=np.int64)
    rec = {name: getattr(b, name)[idx] for name in BLOCK_ARRAYS}
    counts = np.diff(b.shape_ptr)[idx]
    rec["shape_count"] = counts
    if len(idx):
        seg = np.concatenate([np.arange(b.shape_ptr[i], b.shape_ptr[i + 1]) for i in idx])
    else:
        seg = np.zeros(0, dtype=np.int64)
    rec["shape_xy"] = b.shape_xy[seg].reshape(-1, 2)
    return rec


def blocks_from_records(owned: list, ghosts: list) -> Blocks:
    """Blocks from record dicts: owned first, then ghosts, each sorted by gid."""
    parts = []
    counts = []
    for group in (owned, ghosts):
        recs = [r for r in group if len(r["block_id"])]
        if recs:
            cat = {k: np.concatenate([r[k] for r in recs]) for k in BLOCK_ARRAYS + ("shape_count",)}
            shapes = [np.split(r["shape_xy"], np.cumsum(r["shape_count"])[:-1]) for r in recs]
            shapes = [s for group_shapes in shapes for s in group_shapes]
            order = np.argsort(cat["block_id"], kind="stable")
            cat = {k: v[order] for k, v in cat.items()}
            cat["shape_xy"] = [shapes[i] for i in order]
        else:
            cat = None
        parts.append(cat)
        counts.append(0 if cat is None else len(cat["block_id"]))
    live = [p for p in parts if p is not None]
    if not live:
        arrs = empty(BLOCK_FIELDS)
        ptr = np.zeros(1, dtype=np.int64)
        xy = np.zeros((0, 2))
    else:
        arrs = {k: np.concatenate([p[k] for p in live]).astype(BLOCK_DTYPES[k], copy=False)
                for k in BLOCK_ARRAYS}
        cnt = np.concatenate([p["shape_count"] for p in live])
        ptr = np.zeros(len(cnt) + 1, dtype=np.int64)
        np.cumsum(cnt, out=ptr[1:])
        xy = np.vstack([s for p in live for s in p["shape_xy"]])
    return Blocks(**arrs, shape_ptr=ptr, shape_xy=np.ascontiguousarray(xy), n_owned=counts[0], n_ghost=counts[1])


def take_ifaces(f: Interfaces, idx) -> dict:
    idx = np.asarray(idx, dtype=np.int64)
    return {name: getattr(f, name)[idx] for name in IFACE_ARRAYS}


def ifaces_from_records(recs: list, local_gid: np.ndarray, consume: bool = False,
                        zero: dict | None = None) -> Interfaces:
    """Interfaces from record dicts, deduplicated and sorted by gid; ia/ib index ``local_gid``.

    ``local_gid`` are the gids of the local blocks in local order (owned sorted, then ghosts
    sorted). ``consume``: take the fields out of the records (so that, held nowhere else,
    a field's rows are freed as its sorted copy is made; rows already unique and sorted are
    kept as they are). ``zero``: {name: trailing shape} of the fields the records leave out
    because they start at zero (a set-up's, `fields.STARTS_ZERO`), made as `memory.zeros`.
    """
    zero = zero or {}
    given = recs
    recs = [r for r in recs if len(r["interface_id"])]
    if recs:
        take = (lambda r, k: r.pop(k)) if consume else (lambda r, k: r[k])  # noqa: E731
        ids = recs[0]["interface_id"] if len(recs) == 1 else np.concatenate([r["interface_id"] for r in recs])
        _, first = np.unique(ids, return_index=True)
        done = len(first) == len(ids) and bool(np.all(first == np.arange(len(first))))
        del ids
        cat = {}
        for k in IFACE_ARRAYS:  # one field at a time, so that one more copy of a field is alive
            if k in zero:
                cat[k] = memory.zeros((len(first),) + tuple(zero[k]), IFACE_DTYPES[k])
                continue
            col = take(recs[0], k) if len(recs) == 1 else np.concatenate([take(r, k) for r in recs])
            cat[k] = np.ascontiguousarray(col) if done else np.ascontiguousarray(col[first])
            del col
    elif given:  # no rows, but the per-spring width of the records
        cat = {k: np.zeros((0,) + tuple(zero[k]), IFACE_DTYPES[k]) if k in zero
               else np.ascontiguousarray(given[0][k][:0]) for k in IFACE_ARRAYS}
    else:
        cat = empty(INTERFACE_FIELDS)
    ib = cat["block_b"].copy()
    to_block = ib >= 0  # platen bonds keep -1 - platen; only block partners are looked up
    ib[to_block] = local_index(local_gid, ib[to_block])
    return Interfaces(ia=local_index(local_gid, cat["block_a"]).astype(np.int32), ib=ib.astype(np.int32), **cat)


def local_index(local_gid: np.ndarray, gids: np.ndarray) -> np.ndarray:
    """Local indices of ``gids`` (all of which must be local)."""
    order = np.argsort(local_gid, kind="stable")
    pos = np.searchsorted(local_gid[order], gids)
    pos = np.minimum(pos, max(len(order) - 1, 0))
    if len(gids) and (len(order) == 0 or np.any(local_gid[order][pos] != gids)):
        missing = gids[(len(order) == 0) | (local_gid[order][pos] != gids)]
        raise RuntimeError(f"block {int(missing[0])} is needed by an interface but is not on this rank")
    return order[pos].astype(np.int64) if len(gids) else np.zeros(0, dtype=np.int64)
