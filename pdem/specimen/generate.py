"""A job's specimen as an assembly of polygon cells, generated or read.

`make_assembly(job)` returns the `Assembly` a job describes, generated from its seed or read
from its mesh file; it is deterministic and does the same on every rank. Generated seeds
are numbered along a Z-curve, so block ids (and memory order) follow space.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from .assembly import Assembly
from .seeds import SEEDINGS, spatial_order
from .meshfile import read_assembly
from .outlines import block_count, outline_voronoi
from .tessellation import _boundary_points, delaunay_dual, voronoi


def make_assembly(job) -> Assembly:
    """The `Assembly` of ``job``: read from its mesh file, or generated from its seed (the same
    on every machine and rank count)."""
    spec = job.specimen
    if spec.file:
        return read_assembly(job.specimen_file)
    n = block_count(spec)
    rng = np.random.default_rng(spec.seed)
    sampler = SEEDINGS[spec.seeding]
    if getattr(spec, "outline", "rectangle") != "rectangle":
        return outline_voronoi(spec, rng, sampler, voronoi)
    if spec.tessellation == "voronoi":
        seeds = sampler(n, spec.width, spec.height, rng)
        seeds = seeds[spatial_order(seeds, spec.width, spec.height)]
        return voronoi(seeds, spec.width, spec.height)
    spacing = math.sqrt(spec.width * spec.height / n)
    nb = len(_boundary_points(spec.width, spec.height, spacing))
    if n - nb < 1:
        raise InputError(f"{job.source}: [specimen] n_blocks = {n}: too few blocks for a delaunay-dual specimen "
                         f"(the outline alone takes {nb})")
    margin = 0.35 * spacing
    inner = sampler(n - nb, spec.width - 2 * margin, spec.height - 2 * margin, rng) + margin
    inner = inner[spatial_order(inner, spec.width, spec.height)]
    return delaunay_dual(inner, spec.width, spec.height, spacing)
