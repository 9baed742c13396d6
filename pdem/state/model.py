"""From a job to an initial model: blocks, interfaces, platens, adjacency, time step, damping.

This is where the paper's readings that need numbers are applied (see docs/model.md):
stiffness per spring from Eq. 1, the stable time step from a Gershgorin bound on the
springs and an estimate of contact stiffness, mass-proportional damping.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..fields import GAUGE_LEFT, GAUGE_RIGHT
from .gauges import cmod_gauge, load_group
from .groups import apply_groups
from ..kernels.springs import stable_time_step_bound
from ..specimen.generate import make_assembly
from .arrays import BOTTOM, TOP, Blocks, Interfaces, Platens, build_blocks, build_interfaces


@dataclass
class Model:
    asm: object
    blocks: Blocks
    ifaces: Interfaces
    platens: Platens
    dt: float
    dt_critical: float
    alpha: float  # mass-proportional damping [1/s]
    platen_speed: float  # relative closing (compression) or opening (tension) speed [m/s]
    load_sign: float  # +1 compression, -1 tension, 0 none
    height: float
    width: float
    mean_size: float
    groups: tuple = ()  # GroupInfo of the job's [[groups]] (pdem/state/groups.py)
    local_damping: float = 0.0  # factor lambda of local non-viscous damping (solver.damping = "local")
    bounds: tuple = ()  # (x0, y0, x1, y1) [m] of the initial assembly (asm.bounds; kept when asm is not)
    load_group: object = None  # LoadGroup of a group-loaded test (pdem/state/gauges.py), else None
    cmod_gauge: object = None  # CmodGauge of output.cmod_points (pdem/state/gauges.py), else None


def interface_adjacency(ia, ib, block_a, block_b, n_owned, n_global):
    """CSR (ptr, code) of every owned block's interfaces, sorted by partner gid; an entry's
    code is 2 k + side for interface k (side 0: the block is its A, 1: its B), int32.

    Platen bonds come after the block partners (partner key n_global + platen).
    """
    k = np.arange(len(ia), dtype=np.int32)  # a rank's interfaces fit in int32
    blocks = np.concatenate([ia, ib])
    pairs = np.concatenate([k, k])
    sides = np.concatenate([np.zeros(len(k), np.int8), np.ones(len(k), np.int8)])
    partner = np.concatenate([np.where(block_b >= 0, block_b, n_global - 1 - block_b), block_a])
    keep = (blocks >= 0) & (blocks < n_owned)
    blocks, pairs, sides, partner = blocks[keep], pairs[keep], sides[keep], partner[keep]
    order = np.lexsort((partner, blocks))
    ptr = np.zeros(n_owned + 1, dtype=np.int64)
    np.add.at(ptr, blocks + 1, 1)
    np.cumsum(ptr, out=ptr)
    return ptr.astype(np.int32), (2 * pairs[order] + sides[order]).astype(np.int32)


def lateral_gauge(asm, band: float, tol: float) -> np.ndarray:
    """The `gauge` field of the assembly's cells: GAUGE_LEFT (GAUGE_RIGHT) for a cell with an edge on
    the left face x = xmin (right face x = xmax) whose centroid lies within band * height / 2 of
    mid-height, 0 for the others. From the assembly alone, so every rank and rank count picks
    the same blocks (a cell on both faces, only in a one-cell-wide specimen, counts as right)."""
    x0, y0, x1, y1 = asm.bounds
    near = np.abs(asm.centroid[:, 1] - 0.5 * (y0 + y1)) <= 0.5 * band * (y1 - y0)
    gauge = np.zeros(asm.n_cells, dtype=np.int8)
    for level, code in ((x0, GAUGE_LEFT), (x1, GAUGE_RIGHT)):
        cells = np.unique(asm.boundary_edges(level, tol, axis=0)[0])
        gauge[cells[near[cells]]] = code
    return gauge


def build_model(job, assembly=None) -> Model:
    """The initial model of a job; ``assembly`` replaces the job's specimen (tests, API).

    A numeric time step is taken as it is, even above ``dt_critical``: a run checks it
    first (`pdem.run.validate.check_model`, `build_checked_model`), with every other problem."""
    asm = make_assembly(job) if assembly is None else assembly
    spec, load, mat, con = job.specimen, job.loading, job.material, job.contact
    x0, y0, x1, y1 = asm.bounds
    height, width = y1 - y0, x1 - x0
    mean_size = math.sqrt(float(np.mean(asm.area)))
    active = load.test != "none"
    bonded = active and load.platens in ("fixed", "glued")
    platen_edges = []
    tol = 1e-7 * mean_size
    if bonded:
        for k, level, outward in ((BOTTOM, y0, (0.0, -1.0)), (TOP, y1, (0.0, 1.0))):
            cells, p, q = asm.boundary_edges(level, tol)
            if len(cells) == 0:
                raise InputError(f"{job.source}: [loading] platens = {load.platens!r}: no block edge lies on the "
                                 f"{'bottom' if k == BOTTOM else 'top'} face y = {level:g}")
            platen_edges.append((k, cells, p, q, outward))
    blocks = build_blocks(asm, job)
    blocks.gauge[:] = lateral_gauge(asm, load.lateral_band, tol)
    groups = apply_groups(job, blocks, getattr(asm, "cell_data", None))
    gauge = cmod_gauge(job, asm, blocks)
    ifaces = build_interfaces(asm, job, platen_edges)
    platens = make_platens(job, y0, y1)

    # stable time step: springs (Gershgorin) plus contacts at 1 % overlap
    omega2 = stable_time_step_bound(ifaces.ia, ifaces.ib, ifaces.rho_a, ifaces.rho_b, ifaces.tangent,
                                    ifaces.width, ifaces.kn, ifaces.ks, mat.springs_per_interface,
                                    blocks.mass, blocks.inertia)
    t = spec.thickness
    l0 = con.reference_length
    a_ref = 0.01 * blocks.area
    k_contact = t * (con.a1 / l0 + 2.0 * con.a2 * a_ref / l0 ** 3) * 2.0 * blocks.radius
    if con.friction_model == "spring":  # the tangential spring stiffens the contact by kt = ratio kn
        k_contact = k_contact * (1.0 + con.tangential_stiffness_ratio)
    omega2 += 2.0 * 2.0 * k_contact * (1.0 / blocks.mass + blocks.radius ** 2 / blocks.inertia)
    wmax = float(omega2.max()) if len(omega2) else 0.0
    dt_crit = 2.0 / math.sqrt(wmax) if wmax > 0 else math.inf
    dt, alpha, local, speed, sign = run_constants(job, dt_crit, height, width)
    return Model(asm, blocks, ifaces, platens, dt, dt_crit, alpha, speed, sign, height, width, mean_size, groups,
                 local, (x0, y0, x1, y1), load_group(job), gauge)


def make_platens(job, y0: float, y1: float) -> Platens:
    """The platens of a job on a specimen between y0 and y1 [m], at rest in their initial place."""
    load = job.loading
    active = load.test != "none"
    bonded = active and load.platens in ("fixed", "glued")
    friction = 0.0 if load.platens == "lubricated" else load.platen_friction
    return Platens(active=active, level0=np.array([y0, y1]), level=np.array([y0, y1]),
                   velocity=np.zeros(2), friction=friction, bonded=bonded)


def run_constants(job, dt_crit: float, height: float, width: float) -> tuple:
    """(time step [s], alpha [1/s], local damping factor, platen speed [m/s], load sign) of a
    job on a specimen of the stable limit ``dt_crit`` and that height and width [m]."""
    load, sol, mat = job.loading, job.solver, job.material
    active = load.test != "none"
    if sol.time_step == "auto":
        if not math.isfinite(dt_crit):
            raise InputError(f"{job.source}: [solver] time_step = 'auto': this specimen has no bond and no contact "
                             "stiffness to take a stable step from; give time_step a value")
        dt = sol.safety_factor * dt_crit
    else:  # checked against dt_crit by pdem.run.validate, before a run
        dt = float(sol.time_step)
    local = 0.0
    if sol.damping == "auto":
        c = math.sqrt(mat.young_modulus / mat.density)
        length = height if active else max(height, width)
        alpha = 2.0 * sol.damping_ratio * math.pi * c / (2.0 * length)
    elif sol.damping == "local":  # non-viscous, independent of the specimen's size
        alpha = 0.0
        local = sol.local_damping
    else:  # >= 0 (the schema)
        alpha = float(sol.damping)
    speed = load.platen_velocity if load.platen_velocity > 0 else load.strain_rate * height
    sign = {"compression": 1.0, "tension": -1.0, "none": 0.0}[load.test]
    return dt, alpha, local, speed, sign


def restored_model(job, blocks: Blocks, ifaces: Interfaces, bounds, mean_size: float, dt_crit: float,
                   groups: tuple, gauge=None) -> Model:
    """The model of a restart, from the state a checkpoint holds (this rank's blocks and
    interfaces) and the constants of the specimen it stored (``gauge``: its CMOD gauge): no
    assembly is built. The time step, damping and platen speed follow the job (whose solver
    and loading may differ)."""
    x0, y0, x1, y1 = (float(v) for v in bounds)
    height, width = y1 - y0, x1 - x0
    dt, alpha, local, speed, sign = run_constants(job, dt_crit, height, width)
    return Model(None, blocks, ifaces, make_platens(job, y0, y1), dt, dt_crit, alpha, speed, sign, height, width,
                 mean_size, groups, local, (x0, y0, x1, y1), load_group(job), gauge)
