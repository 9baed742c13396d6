"""The measures of a group-loaded test (a notched beam in three-point bending): the load,
the deflection, the crack-mouth opening, and the work of fracture (docs/output.md,
"Group-loaded tests").

- The *load group* (``loading.load_group``, by default the only velocity group) loads the
  specimen when ``loading.test = "none"``. Its sense is that of its velocity, the unit
  vector e. The load P is its reaction along e (``group_<name>_fx, _fy`` . e: positive
  when the group pushes the specimen the way it moves), the deflection its mean
  displacement along e (``group_<name>_ux, _uy`` . e). Both come from the group sums, which
  are exact (`pdem.run.sampling.group_columns`), so they are the same on any rank count.
- The *CMOD gauge* (``output.cmod_points``): two points of the specimen in its initial
  configuration, each attached to the block that holds it (a clip gauge's knife edge glued
  to that block) and moving rigidly with it. CMOD is the change of the distance between
  the two points, the quantity a clip gauge across the notch mouth reads (RILEM TC 50-FMC);
  unlike the change of their horizontal separation it does not depend on a rigid rotation
  of the specimen. The displacement of each point is summed exactly over the ranks (one
  rank owns its block, the others add nothing).
- The *work of fracture* (RILEM TC 50-FMC, 1985): W_F = the area under the load-deflection
  curve up to separation, G_F = W_F / ((height - notch_depth) thickness). Separation is the
  first sample after the peak whose load is below ``loading.stop_fraction`` of the peak,
  where the run stops (stop reason ``softened``); with ``loading.stop_samples`` = k > 1,
  the last of the first k consecutive such samples.

`cmod_gauge` is set up with the model (`pdem.state.model.build_model`) from the initial blocks
(a restart, which builds no assembly, takes the gauge the checkpoint stored: `pdem.io.restart`);
the rest are plain functions of history columns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

# the history columns of a group-loaded test (after the groups'), and of the gauge
LOAD_FIELDS = ("load", "deflection")
CMOD_FIELDS = ("cmod",)


@dataclass(frozen=True)
class LoadGroup:
    """The group that loads a group-loaded test: its index in job.groups, its name and
    the unit vector of its velocity (the sense of P and of the deflection)."""

    index: int
    name: str
    direction: tuple  # (ex, ey)


@dataclass(frozen=True)
class CmodGauge:
    """Two gauge points attached to blocks: the block ids, the points at t = 0 [m], and each
    point relative to its block's initial centroid (in the block's frame at angle 0) [m]."""

    block_id: tuple  # (2,) global ids
    points: np.ndarray  # (2, 2)
    offset: np.ndarray  # (2, 2)


def load_group(job) -> LoadGroup | None:
    """The load group of a job (`loading.load_group`, or the only velocity group with a
    velocity), or None when the test is not group-loaded (platens, no or several velocity
    groups without a name). The job is validated: a given name exists and is a velocity group."""
    if job.loading.test != "none":
        return None
    groups = job.groups
    name = job.loading.load_group
    if name:
        index = [g.name for g in groups].index(name)
    else:
        moving = [i for i, g in enumerate(groups) if g.kind == "velocity" and any(g.velocity)]
        if len(moving) != 1:
            return None
        index = moving[0]
    vx, vy = groups[index].velocity
    norm = math.hypot(vx, vy)
    return LoadGroup(index, groups[index].name, (vx / norm, vy / norm))


def history_fields(job) -> tuple:
    """The history columns of the measures: load and deflection for a group-loaded test,
    cmod when the job has a gauge."""
    return (LOAD_FIELDS if load_group(job) is not None else ()) + (CMOD_FIELDS if job.output.cmod_points else ())


def _holds(poly: np.ndarray, p, tol: float) -> bool:
    """Whether polygon ``poly`` (m, 2) holds point p, its boundary (within ``tol``) included."""
    a, b = poly, np.roll(poly, -1, axis=0)
    ab = b - a
    t = np.clip(((p[0] - a[:, 0]) * ab[:, 0] + (p[1] - a[:, 1]) * ab[:, 1]) / np.maximum(
        (ab * ab).sum(axis=1), 1e-300), 0.0, 1.0)
    d2 = (a[:, 0] + t * ab[:, 0] - p[0]) ** 2 + (a[:, 1] + t * ab[:, 1] - p[1]) ** 2
    if d2.min() <= tol * tol:
        return True
    crosses = (a[:, 1] > p[1]) != (b[:, 1] > p[1])  # even-odd rule
    with np.errstate(divide="ignore", invalid="ignore"):
        x = a[:, 0] + (p[1] - a[:, 1]) * ab[:, 0] / ab[:, 1]
    return bool(np.count_nonzero(crosses & (x > p[0])) % 2)


def cmod_gauge(job, asm, blocks) -> CmodGauge | None:
    """The gauge of ``output.cmod_points`` on freshly built blocks (gid = index), or None.

    Each point is attached to the block whose cell holds it (on a shared edge: the one
    whose centroid is nearest). Raises `InputError` for a point in no cell (outside the
    outline, or in the notch) and for two points in the same block."""
    pts = job.output.cmod_points
    if not pts:
        return None
    points = np.array(pts, dtype=float)
    tol = 1e-9 * math.sqrt(float(np.mean(asm.area)))
    where = f"{job.source}: [output] cmod_points"
    gids = []
    for i, p in enumerate(points):
        d = np.hypot(*(asm.centroid - p).T)
        near = np.nonzero(d <= blocks.radius + tol)[0]
        held = [int(k) for k in near[np.argsort(d[near], kind="stable")] if _holds(asm.polygon(k), p, tol)]
        if not held:
            x0, y0, x1, y1 = asm.bounds
            raise InputError(f"{where}[{i}] = {p.tolist()}: outside the specimen (no block holds it: outside the "
                             f"outline [{x0:.4g}, {x1:.4g}] x [{y0:.4g}, {y1:.4g}] m, or in the notch); expected a "
                             "point of the specimen, e.g. on its face beside the notch mouth")
        gids.append(held[0])
    if gids[0] == gids[1]:
        raise InputError(f"{where} = {points.tolist()}: both points lie in block {gids[0]}, so the gauge would "
                         "not open; expected two points in different blocks, one on either side of the notch")
    offset = points - blocks.initial_position[gids]
    return CmodGauge(tuple(gids), points, offset)


def gauge_columns(blocks, gauge: CmodGauge) -> list:
    """Per-block columns for `exact_sums`: (ux, uy) of each gauge point [m] on this rank
    (one row on the rank that owns its block, none elsewhere)."""
    b = blocks
    no = b.n_owned
    cols = []
    for gid, r in zip(gauge.block_id, gauge.offset):
        idx = np.nonzero(b.block_id[:no] == gid)[0]
        c, s = b.rot[idx, 0], b.rot[idx, 1]
        x = b.position[idx, 0] + c * r[0] - s * r[1]
        y = b.position[idx, 1] + s * r[0] + c * r[1]
        p0 = b.initial_position[idx] + r  # the point at t = 0
        cols += [x - p0[:, 0], y - p0[:, 1]]
    return cols


def cmod(gauge: CmodGauge, u) -> float:
    """The change of the distance between the gauge points [m] from their displacements
    ``u`` = (ux1, uy1, ux2, uy2): (|D + du| - |D|), computed as (2 D.du + du.du) / (|D + du| + |D|)
    so that an opening of 1e-9 of the gauge length keeps its digits."""
    d = gauge.points[1] - gauge.points[0]
    du = np.array([u[2] - u[0], u[3] - u[1]])
    now = d + du
    num = 2.0 * (d[0] * du[0] + d[1] * du[1]) + (du[0] * du[0] + du[1] * du[1])
    return float(num / (math.hypot(now[0], now[1]) + math.hypot(d[0], d[1])))


def separation_index(load, fraction: float, samples: int = 1) -> int:
    """Separation: the index of the sample that ends the first run of ``samples``
    consecutive samples after the peak whose load is below ``fraction`` of the peak (where
    the run stops, `pdem.run.sampling.stop_reason`), or -1 (never, or ``fraction`` = 0,
    or no positive peak)."""
    p = np.asarray(load, dtype=float)
    if p.size == 0 or fraction <= 0:
        return -1
    i = int(np.argmax(p))
    if not p[i] > 0:
        return -1
    run = 0
    for j in range(i + 1, p.size):
        run = run + 1 if p[j] < fraction * p[i] else 0
        if run >= samples:
            return j
    return -1


def work_of_fracture(deflection, load, fraction: float, samples: int = 1) -> tuple[float, bool]:
    """(W_F, separated): the area under the load-deflection curve [J, for the thickness t]
    from the first sample to separation (`separation_index`), by the trapezoidal rule, or to
    the last sample when the load never stayed below ``fraction`` of its peak for
    ``samples`` samples (then W_F is a lower bound and ``separated`` is False)."""
    d, p = np.asarray(deflection, dtype=float), np.asarray(load, dtype=float)
    end = separation_index(p, fraction, samples)
    separated = end >= 0
    n = end + 1 if separated else len(p)
    if n < 2:
        return 0.0, separated
    return float(np.sum(0.5 * (p[1:n] + p[:n - 1]) * np.diff(d[:n]))), separated


def ligament_area(job, height: float) -> float:
    """(height - specimen.notch_depth) * thickness [m^2]: the ligament of a notched beam
    (``height``: the specimen's, from its outline)."""
    return (height - job.specimen.notch_depth) * job.specimen.thickness


def summary(job, history: dict, height: float) -> dict:
    """The summary.json entries of a group-loaded test (empty for any other): the peak
    load, the deflection and CMOD at it, the work of fracture and G_F."""
    lg = load_group(job)
    if lg is None or not len(history.get("load", ())):
        return {}
    p, d = np.asarray(history["load"], dtype=float), np.asarray(history["deflection"], dtype=float)
    i = int(np.argmax(p))
    w, separated = work_of_fracture(d, p, job.loading.stop_fraction, job.loading.stop_samples)
    area = ligament_area(job, height)
    c = history.get("cmod")
    return {"load_group": lg.name, "peak_load_N": float(p[i]), "deflection_at_peak_m": float(d[i]),
            "cmod_at_peak_m": float(c[i]) if c is not None and len(c) else None,
            "final_load_N": float(p[-1]), "final_deflection_m": float(d[-1]),
            "final_cmod_m": float(c[-1]) if c is not None and len(c) else None,
            "separated": separated, "work_of_fracture_J": w, "ligament_area_m2": area,
            "specific_fracture_energy_J_per_m2": w / area if area > 0 else 0.0}
