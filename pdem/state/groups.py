"""Block groups with a prescribed condition: the job's [[groups]] tables applied to the blocks.

A group selects blocks by their initial centroids (``region`` box, or the ``count`` nearest
to ``near``) and gives them one condition:

- ``fixed``: the blocks do not move (the state's ``fixed`` flag);
- ``velocity``: the blocks move rigidly at the prescribed velocity, ramped up over
  ``loading.ramp_time`` like the platens, with their rotation held (``prescribed`` =
  PRESCRIBED_X | PRESCRIBED_Y; the integrator moves them kinematically);
- ``components = "x"`` or ``"y"`` (fixed or velocity): only that component is held, the
  other and the rotation stay free (``fixed = true, components = "y"`` is a roller);
- ``force``: a constant external force, split over the blocks in proportion to their mass
  (``prescribed`` = EXTERNAL_FORCE; block i carries ``mass_i / group mass * force``).

The per-block arrays (``group``, ``prescribed``, ``fixed``, ``initial_position``, ``group_work``) are
part of `state.BLOCK_ARRAYS`, so they migrate with the blocks and are checkpointed; the
velocity and force of a group are kept once, in its `GroupInfo` (`tables` gives the
integrator's per-group arrays). The reaction of a group (the force its support exerts on the specimen,
``-(sum of bond, contact and gravity forces on its blocks)``; for a force group the applied
force) is summed exactly in `Simulation.sample` into ``group_<name>_fx`` / ``_fy``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .arrays import EXTERNAL_FORCE, PRESCRIBED_X, PRESCRIBED_Y


@dataclass(frozen=True)
class GroupInfo:
    name: str
    kind: str
    count: int  # blocks in the group
    mass: float  # [kg]
    velocity: tuple = (0.0, 0.0)  # [m/s] prescribed velocity (velocity groups; full value, before the ramp)
    force: tuple = (0.0, 0.0)  # [N] external force (force groups)


def history_fields(groups) -> tuple:
    """The per-job history columns of the groups (after the fixed HISTORY_FIELDS)."""
    if not groups:
        return ()
    cols = ["group_work"]
    for g in groups:
        cols += [f"group_{g.name}_{c}" for c in ("fx", "fy", "ux", "uy")]
    return tuple(cols)


def select(group, centroid: np.ndarray, cell_data=None) -> np.ndarray:
    """Indices (sorted) of the blocks a group selects (``cell_data``: the imported mesh's
    per-cell fields, in block order)."""
    if group.cell_data:
        return np.nonzero(np.asarray(cell_data[group.cell_data]) == group.value)[0]
    if group.region:
        x0, y0, x1, y1 = group.region
        c = centroid
        return np.nonzero((c[:, 0] >= x0) & (c[:, 0] <= x1) & (c[:, 1] >= y0) & (c[:, 1] <= y1))[0]
    d = np.hypot(centroid[:, 0] - group.near[0], centroid[:, 1] - group.near[1])
    return np.sort(np.argsort(d, kind="stable")[:group.count])


def apply_groups(job, blocks, cell_data=None) -> tuple:
    """Set the group arrays of freshly built blocks (gid = index); returns the GroupInfo tuple.

    ``cell_data``: per-cell fields of an imported mesh (dict of (n,) arrays), for groups
    that select by ``cell_data``."""
    info = []
    for i, g in enumerate(job.groups):
        if g.cell_data and g.cell_data not in (cell_data or {}):
            have = ", ".join(sorted(cell_data or {})) or "none"
            where = job.specimen.file or "the generated specimen (no specimen.file)"
            raise InputError(f"{job.source}: groups[{i}].cell_data = {g.cell_data!r}: no such cell-data field in "
                             f"{where} (fields: {have})")
        sel = select(g, blocks.position, cell_data)
        what = (f"region = {list(g.region)}" if g.region else
                f"cell_data = {g.cell_data!r}, value = {g.value:g}" if g.cell_data else f"near = {list(g.near)}")
        if len(sel) == 0:
            x0, y0 = blocks.position.min(axis=0)
            x1, y1 = blocks.position.max(axis=0)
            raise InputError(f"{job.source}: groups[{i}].{what}: selects no block (block centroids lie in "
                             f"[{x0:.4g}, {x1:.4g}] x [{y0:.4g}, {y1:.4g}] m)")
        taken = blocks.group[sel] >= 0
        if np.any(taken):
            j = int(blocks.group[sel[taken][0]])
            raise InputError(f"{job.source}: groups[{i}].{what}: block {int(sel[taken][0])} is already in "
                             f"groups[{j}] ({job.groups[j].name!r}); a block belongs to one group at most")
        mark(blocks, sel, i, g)
        info.append(group_info(g, len(sel), float(blocks.mass[sel].sum())))
    return tuple(info)


def mark(blocks, sel, i: int, g) -> None:
    """Put blocks ``sel`` (indices) into group ``i`` (the job's groups[i], ``g``): its index,
    and the fixed / prescribed / external-force flags of its kind."""
    blocks.group[sel] = i
    bits = (PRESCRIBED_X if "x" in g.components else 0) | (PRESCRIBED_Y if "y" in g.components else 0)
    if g.kind == "fixed" and g.components == "xy":
        blocks.fixed[sel] = 1
    elif g.kind in ("fixed", "velocity"):
        blocks.prescribed[sel] = bits
    else:
        blocks.prescribed[sel] = EXTERNAL_FORCE


def group_info(g, count: int, mass: float) -> GroupInfo:
    """The GroupInfo of the job's group ``g`` with ``count`` blocks of total ``mass`` [kg]."""
    velocity = tuple(float(v) for v in g.velocity) if g.kind == "velocity" else (0.0, 0.0)
    force = tuple(float(v) for v in g.force) if g.kind == "force" else (0.0, 0.0)
    return GroupInfo(g.name, g.kind, int(count), mass, velocity, force)


def tables(groups) -> tuple:
    """(velocity (G, 2), force (G, 2), mass (G,)) of the groups, for the integrator (one row of
    zeros, unit mass, when there is no group)."""
    if not groups:
        return np.zeros((1, 2)), np.zeros((1, 2)), np.ones(1)
    return (np.array([g.velocity for g in groups], dtype=float), np.array([g.force for g in groups], dtype=float),
            np.array([g.mass for g in groups], dtype=float))

