"""Seed points of a specimen: Poisson-disk (random sequential adsorption) or uniform.

Randomness comes from numpy's PCG64 generator seeded by the job's seed, so a job gives the
same seeds on every machine and every rank count. Poisson-disk points are accepted in the
order random candidates arrive when they are at least ``r`` away from every accepted point
(random sequential adsorption); the first ``n`` accepted points are a uniform, hard-core
sample whatever ``n``, so the block count is exact. ``r`` is chosen for a covering fraction
of 0.45 (the jamming limit is 0.547), which gives Voronoi cells of 3 to 9 vertices with a
realistic spread of sizes.
"""

from __future__ import annotations

import math

import numpy as np

from ..kernels.jit import kernel

COVERAGE = 0.45


@kernel
def _accept_hard_core(cand, r, x0, y0, cell, nx, ny, head, nxt, pts, count, n_target):
    r2 = r * r
    for c in range(cand.shape[0]):
        if count >= n_target:
            break
        x, y = cand[c, 0], cand[c, 1]
        ix = min(max(int((x - x0) / cell), 0), nx - 1)
        iy = min(max(int((y - y0) / cell), 0), ny - 1)
        ok = True
        for jx in range(max(ix - 2, 0), min(ix + 3, nx)):
            if not ok:
                break
            for jy in range(max(iy - 2, 0), min(iy + 3, ny)):
                k = head[jx * ny + jy]
                while k >= 0:
                    dx = pts[k, 0] - x
                    dy = pts[k, 1] - y
                    if dx * dx + dy * dy < r2:
                        ok = False
                        break
                    k = nxt[k]
                if not ok:
                    break
        if ok:
            pts[count, 0] = x
            pts[count, 1] = y
            b = ix * ny + iy
            nxt[count] = head[b]
            head[b] = count
            count += 1
    return count


def poisson_disk(n: int, width: float, height: float, rng: np.random.Generator,
                 coverage: float = COVERAGE) -> np.ndarray:
    """``n`` hard-core random points in [0, width] x [0, height]; shape (n, 2) [m]."""
    r = 2.0 * math.sqrt(coverage * width * height / (n * math.pi))
    cell = r / math.sqrt(2.0) * 1.0001
    nx = max(1, int(math.ceil(width / cell)))
    ny = max(1, int(math.ceil(height / cell)))
    head = -np.ones(nx * ny, dtype=np.int64)
    nxt = -np.ones(n, dtype=np.int64)
    pts = np.empty((n, 2))
    count = 0
    for _ in range(1000):
        cand = rng.random((max(4 * n, 64), 2)) * np.array([width, height])
        count = _accept_hard_core(cand, r, 0.0, 0.0, cell, nx, ny, head, nxt, pts, count, n)
        if count >= n:
            return pts
    raise RuntimeError("Poisson-disk sampling did not reach the requested count")  # pragma: no cover


def uniform(n: int, width: float, height: float, rng: np.random.Generator) -> np.ndarray:
    return rng.random((n, 2)) * np.array([width, height])


SEEDINGS = {"poisson-disk": poisson_disk, "uniform": uniform}


def spatial_order(points: np.ndarray, width: float, height: float) -> np.ndarray:
    """Permutation that puts points in Morton (Z-curve) order on a grid of about one point
    per cell: neighbouring blocks get nearby ids, so the kernels read memory in order."""
    n = len(points)
    bits = max(1, int(math.ceil(math.log2(max(2.0, math.sqrt(n))))))
    bits = min(bits, 21)
    scale = (1 << bits) - 1
    ext = max(width, height)
    ix = np.clip((points[:, 0] / ext * scale).astype(np.int64), 0, scale)
    iy = np.clip((points[:, 1] / ext * scale).astype(np.int64), 0, scale)
    code = np.zeros(n, dtype=np.int64)
    for bit in range(bits):
        code |= ((ix >> bit) & 1) << (2 * bit)
        code |= ((iy >> bit) & 1) << (2 * bit + 1)
    return np.argsort(code, kind="stable")
