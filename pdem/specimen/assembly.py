"""An assembly of polygon cells in world coordinates, before it becomes simulation state.

Cells are stored in CSR form (``vert_ptr``, ``verts``), counter-clockwise. ``pairs`` are
neighbouring cells (i < j) and ``edges`` their shared edge (P, Q). The cell index is the
block's global id for the whole run.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from .cells import PAIRWISE_MAX, cell_properties
from .polygons import properties


@dataclass
class Assembly:
    vert_ptr: np.ndarray  # (n+1,) int64
    verts: np.ndarray  # (m, 2) float64 [m]
    pairs: np.ndarray  # (k, 2) int64, i < j
    edges: np.ndarray  # (k, 2, 2) float64 [m]: P, Q of the shared edge
    bounds: tuple  # (xmin, ymin, xmax, ymax) of the outline [m]
    fixed: np.ndarray = None  # (n,) int8
    seeds: np.ndarray | None = None
    area: np.ndarray = field(init=False)
    centroid: np.ndarray = field(init=False)
    polar_moment: np.ndarray = field(init=False)

    def __post_init__(self):
        n = self.n_cells
        if self.fixed is None:
            self.fixed = np.zeros(n, dtype=np.int8)
        self.area = np.zeros(n)
        self.centroid = np.zeros((n, 2))
        self.polar_moment = np.zeros(n)
        cell_properties(self.vert_ptr, self.verts, self.area, self.centroid, self.polar_moment)
        for i in np.nonzero((self.vertex_counts < 1) | (self.vertex_counts > PAIRWISE_MAX))[0]:
            a, c, j = properties(self.polygon(i))
            self.area[i], self.centroid[i], self.polar_moment[i] = a, c, j
        bad = np.nonzero(self.area <= 0)[0]
        if len(bad):
            raise InputError(f"specimen: cell {bad[0]} has zero or negative area")

    @classmethod
    def from_polygons(cls, polys, pairs, edges, seeds=None, bounds=None, fixed=None):
        counts = np.array([len(p) for p in polys], dtype=np.int64)
        ptr = np.zeros(len(polys) + 1, dtype=np.int64)
        np.cumsum(counts, out=ptr[1:])
        return cls.from_csr(ptr, np.vstack(polys), pairs, edges, seeds, bounds, fixed)

    @classmethod
    def from_csr(cls, vert_ptr, verts, pairs, edges, seeds=None, bounds=None, fixed=None):
        """The assembly of cells already in CSR form; pairs are sorted (i, then j)."""
        verts = np.ascontiguousarray(verts, dtype=np.float64)
        if bounds is None:
            bounds = (*verts.min(axis=0), *verts.max(axis=0))
        order = np.lexsort((pairs[:, 1], pairs[:, 0])) if len(pairs) else np.zeros(0, dtype=np.int64)
        return cls(np.ascontiguousarray(vert_ptr, dtype=np.int64), verts, pairs[order], edges[order],
                   tuple(float(b) for b in bounds), fixed, seeds)

    @property
    def n_cells(self) -> int:
        return len(self.vert_ptr) - 1

    def polygon(self, i: int) -> np.ndarray:
        return self.verts[self.vert_ptr[i]:self.vert_ptr[i + 1]]

    @property
    def vertex_counts(self) -> np.ndarray:
        return np.diff(self.vert_ptr)

    def boundary_edges(self, level: float, tol: float, axis: int = 1):
        """Cell edges lying on the line y = level (``axis`` 1) or x = level (``axis`` 0):
        arrays (cell, P, Q)."""
        counts = self.vertex_counts
        owner = np.repeat(np.arange(self.n_cells, dtype=np.int64), counts)
        nxt = np.arange(len(self.verts)) + 1
        nxt[self.vert_ptr[1:][counts > 0] - 1] = self.vert_ptr[:-1][counts > 0]
        p, q = self.verts, self.verts[nxt]
        on = np.nonzero((np.abs(p[:, axis] - level) < tol) & (np.abs(q[:, axis] - level) < tol))[0]
        return owner[on], p[on].reshape(-1, 2), q[on].reshape(-1, 2)
