"""Checks on the built model, before any rank starts work (the driver's side of validation).

What needs the built specimen, reported at once, one line per problem naming the file, the
key, the value and what was expected (docs/jobs.md, "Validation"):

- a numeric ``solver.time_step`` against the stable limit of this specimen;
- a fracture energy below the elastic energy a spring stores at its strength (softening);
- lateral control without a gauge block on the left or the right face;
- the strip decomposition at a rank count against the halo width (`plan_strips`, the
  plan `Simulation.decompose` cuts).

`check_model` does all: `pdem validate` calls it, and `api.run` before the first step,
then runs the model it checked. A tiled specimen (``generator = "tiled"``) is checked by
`pdem.driver.tiled_check` instead, a batch of tiles at a time and on every rank, with the
same `Figures`. `build_checked_model` is all but the strips, for a
`Simulation` that builds its own model. The rules between keys of the job file, which need
no geometry, are in `pdem.config.rules`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import mesh_file_errors
from .errors import InputError
from .fields import GAUGE_LEFT, GAUGE_RIGHT
from .model import Model, build_model
from .parallel.strips import balanced_cuts, narrowest_if_too_narrow, plan_strips
from .specimen import make_assembly


@dataclass
class ModelCheck:
    """What `check_model` found: the model (built from the job as it is, ready to run), its
    time step, the largest rank count the strips fit, the strip axis and the halo width."""

    model: Model
    dt: float
    usable_ranks: int
    axis: str
    halo: float


@dataclass(frozen=True)
class Figures:
    """What `pdem validate` reports of a job that passed its checks: the block and interface
    counts, the time step and its stable limit [s], the damping (``alpha`` [1/s], or the
    ``local_damping`` factor), the largest rank count the strips fit, the strip axis ("x" or
    "y"), the halo width [m] and the mean block size [m]."""

    n_blocks: int
    n_interfaces: int
    dt: float
    dt_critical: float
    alpha: float
    local_damping: float
    usable_ranks: int
    axis: str
    halo: float
    mean_size: float


def figures(check: ModelCheck) -> Figures:
    """The `Figures` of a `check_model` result."""
    m = check.model
    return Figures(len(m.blocks.block_id), m.ifaces.n, check.dt, float(m.dt_critical), float(m.alpha),
                   float(m.local_damping), check.usable_ranks, check.axis, check.halo, float(m.mean_size))


def time_step_errors(job, model: Model) -> list[str]:
    """A numeric ``time_step`` above the stable limit of the model (empty when 'auto')."""
    return time_step_limit_errors(job, model.dt_critical)


def time_step_limit_errors(job, crit: float) -> list[str]:
    """A numeric ``time_step`` above the stable limit ``crit`` [s] (empty when 'auto')."""
    dt = job.solver.time_step
    if dt == "auto" or dt <= crit:
        return []
    return [f"{job.source}: [solver] time_step = {dt:g}: above the stable limit {crit:.3g} s of this specimen; "
            f"expected <= {crit:.3g} s (time_step = 'auto' gives {job.solver.safety_factor * crit:.3g} s)"]


def fracture_energy_errors(job, model: Model) -> list[str]:
    """Softening: a fracture energy below the elastic energy a spring stores at its strength
    per unit area (then the softening branch would be steeper than the elastic one, a snap-back).

    The bound is sigma_t^2 L / (2 E) for G_I and C_s^2 L / (2 G) for G_II, with L the largest
    paste gap of the specimen (and the strengths before any strength_spread)."""
    f = model.ifaces
    if job.material.interface_law != "softening" or f.n == 0 or not f.breakable.any():
        return []
    return fracture_energy_bound_errors(job, float(f.length[f.breakable.astype(bool)].max()))


def fracture_energy_bound_errors(job, length: float) -> list[str]:
    """`fracture_energy_errors` for a specimen whose largest paste gap of a breakable
    interface is ``length`` [m] (0: none)."""
    mat = job.material
    if mat.interface_law != "softening" or length <= 0.0:
        return []
    shear_modulus = mat.young_modulus / (2.0 * (1.0 + mat.poisson_ratio))
    errors = []
    for key, strength, modulus, what in (("fracture_energy", mat.tensile_strength, mat.young_modulus,
                                          "sigma_t^2 L / (2 E)"),
                                         ("shear_fracture_energy", mat.cohesion, shear_modulus, "C_s^2 L / (2 G)")):
        bound = strength ** 2 * length / (2.0 * modulus)
        value = getattr(mat, key)
        if 0.0 < value <= bound:
            errors.append(f"{job.source}: [material] {key} = {value:g}: below the elastic energy a spring stores at "
                          f"its strength, {what} = {bound:.4g} J/m^2 (largest L = {length:.4g} m); expected above it")
    return errors


def gauge_errors(job, model: Model) -> list[str]:
    """Lateral control without a block of the left or the right face in the gauge band."""
    g = model.blocks.gauge
    return lateral_gauge_errors(job, (int(np.count_nonzero(g == GAUGE_LEFT)), int(np.count_nonzero(g == GAUGE_RIGHT))),
                                model.bounds)


def lateral_gauge_errors(job, counts: tuple, bounds) -> list[str]:
    """`gauge_errors` from the counts of gauge blocks on the left and the right face."""
    if job.loading.control != "lateral":
        return []
    x0, _, x1, _ = bounds
    errors = []
    for count, face, level in ((counts[0], "left", x0), (counts[1], "right", x1)):
        if count == 0:
            errors.append(f"{job.source}: [loading] lateral_band = {job.loading.lateral_band:g}: no block of the "
                          f"{face} face x = {level:g} has its centroid in the band around mid-height, so "
                          "control = 'lateral' has no gauge; expected a wider band (or a specimen with straight "
                          "vertical sides)")
    return errors


def build_checked_model(job, assembly=None) -> Model:
    """`build_model`, refusing a numeric time step above the stable limit and a fracture
    energy below its bound (`InputError`)."""
    model = build_model(job, assembly)
    errors = time_step_errors(job, model) + fracture_energy_errors(job, model) + gauge_errors(job, model)
    if errors:
        raise InputError(errors)
    return model


def usable_ranks(coord, weight, halo: float) -> int:
    """The largest rank count whose strips fit the halo (n strips need n * halo of extent).

    ``coord``, ``weight``: the blocks' centroid coordinates along the strip axis [m] and
    their weights (`plan_strips`); ``halo`` [m]."""
    lo, hi = float(coord.min()), float(coord.max())
    n = max(1, int((hi - lo) / halo))
    while n > 1 and narrowest_if_too_narrow(balanced_cuts(coord, weight, n), halo, lo, hi) is not None:
        n -= 1
    return n


def check_model(job, ranks: int = 1, assembly=None, strips: bool = True) -> ModelCheck:
    """Build the job's specimen and model, and check what needs them.

    Raises `InputError` listing every problem: a numeric ``time_step`` above the stable
    limit, and (``strips``) a rank count whose strips are narrower than the halo. Errors
    of the specimen itself (an unreadable mesh, no block edge on a bonded platen face)
    are raised as they are found.
    """
    from .driver.mesh_setup import distributed_setup, distributed_specimen
    distributed = assembly is None and distributed_specimen(job)
    if distributed:  # the specimen a run builds (tiled, or a converted mesh), on one process
        m = distributed_setup(job, None).model
        errors = []
    elif assembly is None:
        if job.specimen.file:
            missing = mesh_file_errors(job.specimen.file, job.base_dir, f"{job.source}: [specimen] file")
            if missing:
                raise InputError(missing)
        assembly = make_assembly(job)
    if not distributed:
        m = build_model(job, assembly)
        errors = time_step_errors(job, m) + fracture_energy_errors(job, m) + gauge_errors(job, m)
    plan = plan_strips(m, job, ranks if strips else 1)
    name = "xy"[plan.axis]
    usable = usable_ranks(plan.coord, plan.weight, plan.halo)
    if strips and ranks > 1:
        narrowest = plan.narrowest_if_too_narrow()
        if narrowest is not None:
            errors.append(f"{job.source}: ranks = {ranks}: the strips along {name} would be narrower than the halo "
                          f"width {plan.halo:.3g} m (narrowest {narrowest:.3g} m); use at most {usable} "
                          f"rank{'s' if usable > 1 else ''} for this specimen")
    if errors:
        raise InputError(errors)
    return ModelCheck(m, float(m.dt), usable, name, plan.halo)
