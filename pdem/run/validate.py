"""The model checked before any rank starts work: the specimen built, the rules of
`pdem.checks.model` applied, and the strip decomposition at a rank count checked against the
halo width (`plan_strips`, the plan `Simulation.decompose` cuts).

`check_model` does all: `pdem validate` calls it, and `pdem.run.launch.run` before the first step,
then runs the model it checked. A tiled specimen (``generator = "tiled"``) is checked by
`pdem.run.tiled_check` instead, a batch of tiles at a time and on every rank, with the
same `Figures`. `build_checked_model` is all but the strips, for a
`Simulation` that builds its own model. The rules between keys of the job file, which need
no geometry, are in `pdem.checks.job`.
"""

from __future__ import annotations

from dataclasses import dataclass


from ..checks.job import mesh_file_errors
from ..checks.model import fracture_energy_errors, gauge_errors, time_step_errors
from ..errors import InputError
from ..state.model import Model, build_model
from ..parallel.strips import balanced_cuts, narrowest_if_too_narrow, plan_strips
from ..specimen.generate import make_assembly
from .mesh_setup import distributed_setup, distributed_specimen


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
