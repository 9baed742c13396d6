"""Simulation state as struct-of-arrays: blocks, interfaces, platens.

Blocks are stored owned-first with ghosts appended (``n_owned``, ``n_ghost``); a single-rank
run has no ghosts. ``gid`` is the block's global id (its cell index in the assembly), fixed
for the whole run; pairs are keyed by global ids and always oriented lower gid first.
Shapes are vertex offsets from the centroid in the block frame (angle 0), in CSR form.

Interfaces join block A (``ia``) to block B (``ib``), or to platen k when ``ib = -1 - k``.
Their geometry is stored in the bodies' frames at angle 0: the spring rectangle's centre
relative to each centroid (``rho_a``, ``rho_b``) and the shear direction ``tangent``; the
normal is (-t_y, t_x), from A to B. ``failed`` is a bit mask of the failed springs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .specimen.interfaces import block_pair_geometry, platen_geometry

# interface states (field `mode`, also written to frames)
INTACT, DAMAGED, CRACKED_TENSION, CRACKED_SHEAR = 0, 1, 2, 3
# platen indices
BOTTOM, TOP = 0, 1


@dataclass
class Blocks:
    gid: np.ndarray  # (n,) int64
    position: np.ndarray  # (n, 2) [m], centroid
    angle: np.ndarray  # (n,) [rad]
    velocity: np.ndarray  # (n, 2) [m/s] at the last half step
    angular_velocity: np.ndarray  # (n,) [rad/s] at the last half step
    mass: np.ndarray  # (n,) [kg]
    inertia: np.ndarray  # (n,) [kg m^2] about the centroid
    radius: np.ndarray  # (n,) [m] bounding circle about the centroid
    area: np.ndarray  # (n,) [m^2]
    fixed: np.ndarray  # (n,) int8
    shape_ptr: np.ndarray  # (n+1,) int64
    shape_xy: np.ndarray  # (m, 2) [m]
    n_owned: int
    n_ghost: int = 0

    @property
    def n(self) -> int:
        return self.n_owned + self.n_ghost


@dataclass
class Interfaces:
    gid: np.ndarray  # (k,) int64
    ia: np.ndarray  # (k,) int64 local index of block A
    ib: np.ndarray  # (k,) int64 local index of block B, or -1 - platen
    gid_a: np.ndarray
    gid_b: np.ndarray  # -1 - platen for platen bonds
    rho_a: np.ndarray  # (k, 2) [m]
    rho_b: np.ndarray  # (k, 2) [m]
    tangent: np.ndarray  # (k, 2)
    length: np.ndarray  # (k,) L [m]
    width: np.ndarray  # (k,) W [m]
    kn: np.ndarray  # (k,) [N/m] per spring
    ks: np.ndarray  # (k,) [N/m] per spring
    breakable: np.ndarray  # (k,) int8
    failed: np.ndarray  # (k,) int32 bit mask of failed springs
    mode: np.ndarray  # (k,) int8: INTACT, DAMAGED, CRACKED_TENSION, CRACKED_SHEAR
    fres: np.ndarray  # (k,) [N] compressive force carried over to the contact at cracking
    fres_pending: np.ndarray  # (k,) int8: 1 until the first contact evaluation after cracking
    contact_amax: np.ndarray  # (k,) [m^2] A_max of the contact of a cracked interface
    contact_fnmax: np.ndarray  # (k,) [N] Fn_max of that contact

    @property
    def n(self) -> int:
        return len(self.gid)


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
    counts = asm.vertex_counts
    owner = np.repeat(np.arange(n), counts)
    shape_xy = asm.verts - asm.centroid[owner]
    radius = np.zeros(n)
    np.maximum.at(radius, owner, np.hypot(shape_xy[:, 0], shape_xy[:, 1]))
    return Blocks(
        gid=np.arange(n, dtype=np.int64), position=asm.centroid.copy(), angle=np.zeros(n),
        velocity=np.zeros((n, 2)), angular_velocity=np.zeros(n),
        mass=rho * t * asm.area, inertia=rho * t * asm.polar_moment, radius=radius, area=asm.area.copy(),
        fixed=asm.fixed.astype(np.int8).copy(), shape_ptr=asm.vert_ptr.copy(), shape_xy=shape_xy, n_owned=n)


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
    geo = block_pair_geometry(c[ia], c[ib], asm.edges[:, 0], asm.edges[:, 1], f)
    rho_a = geo["center"] - c[ia]
    rho_b = geo["center"] - c[ib]
    parts = [(ia, ib, rho_a, rho_b, geo, np.ones(len(ia), dtype=np.int8))]
    for k, cells, p, q, outward in platen_edges or []:
        if len(cells) == 0:
            continue
        gp = platen_geometry(c[cells], p, q, f, outward)
        level = p[:, 1]
        ref = np.stack([np.zeros_like(level), level], axis=1)  # platen reference point (0, y_platen)
        parts.append((cells, np.full(len(cells), -1 - k, dtype=np.int64), gp["center"] - c[cells],
                      gp["center"] - ref, gp, np.zeros(len(cells), dtype=np.int8)))
    cat = lambda i: np.concatenate([pt[i] for pt in parts])  # noqa: E731
    geo_cat = {key: np.concatenate([pt[4][key] for pt in parts]) for key in ("tangent", "length", "width")}
    length, width = geo_cat["length"], geo_cat["width"]
    if np.any(length <= 0) or np.any(width <= 0):
        raise InputError("specimen: an interface has zero paste length or width (degenerate cell)")
    ia_all, ib_all = cat(0), cat(1)
    k = len(ia_all)
    kn = e * width * t / (length * nsp)
    ks = g * width * t / (length * nsp)
    return Interfaces(
        gid=np.arange(k, dtype=np.int64), ia=ia_all, ib=ib_all, gid_a=ia_all.copy(), gid_b=ib_all.copy(),
        rho_a=cat(2), rho_b=cat(3), tangent=geo_cat["tangent"], length=length, width=width, kn=kn, ks=ks,
        breakable=cat(5), failed=np.zeros(k, dtype=np.int32), mode=np.zeros(k, dtype=np.int8),
        fres=np.zeros(k), fres_pending=np.zeros(k, dtype=np.int8), contact_amax=np.zeros(k),
        contact_fnmax=np.zeros(k))
