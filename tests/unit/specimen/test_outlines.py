"""Specimen outlines: disc, notched beam and convex polygon (pdem/specimen/outlines.py), and the
rectangle default unchanged."""

import hashlib
import math

import numpy as np
import pytest

from pdem.config import default_job
from pdem.errors import InputError
from pdem.run.simulation import Simulation
from pdem.specimen.generate import make_assembly
from pdem.specimen.polygons import is_convex, signed_area

DISC = ["specimen.outline='disc'", "specimen.diameter=0.1", "specimen.n_blocks=200"]
BEAM = ["specimen.outline='notched-beam'", "specimen.width=0.2", "specimen.height=0.05", "specimen.notch_width=0.004",
        "specimen.notch_depth=0.015", "specimen.n_blocks=300"]


def cells(asm):
    return [asm.polygon(i) for i in range(asm.n_cells)]


def assert_convex_ccw(asm):
    scale = float(np.mean(asm.area))
    for i, p in enumerate(cells(asm)):
        assert signed_area(p) > 0, i
        assert is_convex(p, 1e-12 * scale), i


def test_disc_area_and_cells():
    asm = make_assembly(default_job(DISC))
    d = 0.1
    assert abs(asm.area.sum() - math.pi * d * d / 4) < 0.01 * math.pi * d * d / 4
    assert_convex_ccw(asm)
    x0, y0, x1, y1 = asm.bounds
    r = np.hypot(*(asm.verts - [(x0 + x1) / 2, (y0 + y1) / 2]).T)
    assert r.max() <= d / 2 * (1 + 1e-12)
    assert abs(asm.n_cells - 200) < 0.1 * 200  # the requested count, approximately
    # a flat edge on the bottom and top lines, where platens meet the disc
    for level in (y0, y1):
        cells_on, p, q = asm.boundary_edges(level, 1e-9)
        assert len(cells_on) >= 1 and np.abs(q[:, 0] - p[:, 0]).sum() == pytest.approx(d * math.sin(math.pi / 64))


def test_notched_beam_area_no_cell_in_the_notch():
    job = default_job(BEAM)
    asm = make_assembly(job)
    w, h, nw, nd = 0.2, 0.05, 0.004, 0.015
    assert asm.area.sum() == pytest.approx(w * h - nw * nd, rel=1e-3)  # slivers at triple points may go
    assert_convex_ccw(asm)
    xl, xr = (w - nw) / 2, (w + nw) / 2
    c = asm.centroid
    assert not np.any((c[:, 0] > xl) & (c[:, 0] < xr) & (c[:, 1] < nd))
    # no cell reaches into the notch: every vertex is outside its interior
    v = asm.verts
    eps = 1e-9
    assert not np.any((v[:, 0] > xl + eps) & (v[:, 0] < xr - eps) & (v[:, 1] < nd - eps))
    # interfaces never cross the notch: both blocks are on the same side below its tip
    a, b = c[asm.pairs[:, 0]], c[asm.pairs[:, 1]]
    below = (a[:, 1] < nd) & (b[:, 1] < nd)
    assert not np.any(below & (np.minimum(a[:, 0], b[:, 0]) < xl) & (np.maximum(a[:, 0], b[:, 0]) > xr))
    # the model builds, with a time step of the order of a rectangle's
    sim = Simulation(job)
    rect = Simulation(default_job(["specimen.width=0.2", "specimen.height=0.05", "specimen.n_blocks=300"]))
    assert sim.model.dt > 0.3 * rect.model.dt


def test_polygon_outline():
    pts = [[0.0, 0.0], [0.1, 0.0], [0.12, 0.05], [0.02, 0.08]]
    asm = make_assembly(default_job(["specimen.outline='polygon'", f"specimen.outline_points={pts}",
                                     "specimen.n_blocks=100"]))
    assert asm.area.sum() == pytest.approx(signed_area(np.array(pts)), rel=1e-9)
    assert_convex_ccw(asm)
    assert asm.bounds == (0.0, 0.0, 0.12, 0.08)


@pytest.mark.parametrize("overrides, expected", [
    (DISC + ["specimen.tessellation='delaunay-dual'"], "[specimen] tessellation = 'delaunay-dual': outline = 'disc'"),
    (DISC + ["specimen.outline_segments=63"], "[specimen] outline_segments = 63: expected an even number"),
    (BEAM + ["specimen.notch_depth=0.06"], "[specimen] notch_depth = 0.06: a notched beam needs 0 < notch_depth"),
    (["specimen.outline='notched-beam'"], "[specimen] notch_width = 0: a notched beam needs"),
    (["specimen.outline='polygon'", "specimen.outline_points=[[0,0],[2,0],[2,2],[1,0.5],[0,2]]"], "is not convex"),
    (["specimen.outline='polygon'", "specimen.outline_points=[[0,0],[1,1]]"], "expected at least 3 points"),
    (["specimen.outline='polygon'", "specimen.outline_points=[1, 2]"], "expected a list of points"),
])
def test_outline_errors(overrides, expected):
    with pytest.raises(InputError) as exc:
        default_job(overrides)
    assert any(expected in m for m in exc.value.messages), exc.value.messages


# The rectangle is the default and is built exactly as before outlines existed: these are the
# hashes of a small job's assembly and of its state after 300 steps, taken before the change
# (numba 0.6x, scipy 1.x, x86-64; a different platform may round differently).
RECT_ASSEMBLY = "edcb6a228e16c579b415c2016680394bbfc97553d055766a22d6cce27b612b77"
RECT_STATE = "649b1693d6b8fd4d25b35f7a64c4588d780b659658011cb71b215a07fe603506"


def test_rectangle_default_unchanged():
    job = default_job(["specimen.n_blocks=120", "specimen.width=0.06", "specimen.height=0.12"])
    asm = make_assembly(job)
    h = hashlib.sha256(np.ascontiguousarray(asm.verts).tobytes() + asm.pairs.tobytes()
                       + np.ascontiguousarray(asm.edges).tobytes()).hexdigest()
    assert h == RECT_ASSEMBLY
    sim = Simulation(job)
    for _ in range(300):
        sim.step()
    assert sim.state_sha256() == RECT_STATE
