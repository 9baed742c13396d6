"""Rules that judge a built model, from the values they need (the model's arrays, or the
global figures a distributed set-up sums), one line per problem naming the file, the key, the
value and what was expected (docs/jobs.md, "Validation"):

- a numeric ``solver.time_step`` against the stable limit of this specimen;
- a fracture energy below the elastic energy a spring stores at its strength (softening);
- lateral control without a gauge block on the left or the right face.

The whole set-up (`pdem.run.setup`, `pdem.run.mesh_setup`) and `pdem.run.validate` apply them;
the rules between keys of the job file, which need no geometry, are in `pdem.checks.job`.
"""

from __future__ import annotations

import numpy as np

from ..fields import GAUGE_LEFT, GAUGE_RIGHT


def time_step_errors(job, model) -> list[str]:
    """A numeric ``time_step`` above the stable limit of the model (empty when 'auto')."""
    return time_step_limit_errors(job, model.dt_critical)


def time_step_limit_errors(job, crit: float) -> list[str]:
    """A numeric ``time_step`` above the stable limit ``crit`` [s] (empty when 'auto')."""
    dt = job.solver.time_step
    if dt == "auto" or dt <= crit:
        return []
    return [f"{job.source}: [solver] time_step = {dt:g}: above the stable limit {crit:.3g} s of this specimen; "
            f"expected <= {crit:.3g} s (time_step = 'auto' gives {job.solver.safety_factor * crit:.3g} s)"]


def fracture_energy_errors(job, model) -> list[str]:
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


def gauge_errors(job, model) -> list[str]:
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
