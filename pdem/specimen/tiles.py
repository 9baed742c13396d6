"""Tiles of a rectangular specimen and their seeds: the unit of the distributed set-up
(``specimen.generator = "tiled"``, `pdem.run.setup`).

The rectangle is cut into nx x ny equal tiles of about `TILE_SPACINGS` mean seed spacings a
side, set by the specimen alone, never by the rank count. Every tile gets a fixed share of
the block count (the count divided as equally as the tiles allow; the remainder to the
tiles with the smallest hash of (seed, tile)), so every rank knows every tile's count and
the ids of its blocks without a message.

Seeds of a tile come from its own random stream, keyed by (``specimen.seed``, tile). With
``seeding = "poisson-disk"`` they are placed by random sequential adsorption, as the whole
specimen's generator does (`seeds.poisson_disk`, the same hard-core radius), but tile by
tile in four colours (tx mod 2, ty mod 2): a tile's candidates are checked against the
points already accepted in it and in its neighbouring tiles of earlier colours, so the hard
core spans the tiles, and the seeds of a tile depend only on tiles at most three rings
away. Any rank computes the seeds of the tiles it needs, and of no others.

Block ids: tiles are numbered with the strip axis as the slow index (so a strip's tiles
are a few runs of ids), a tile's seeds along a Z-curve of the tile; the ids of tile t start
at the sum of the counts of the tiles before it.
"""

from __future__ import annotations

import math

import numpy as np

from ..kernels.jit import kernel
from .seeds import COVERAGE, _accept_hard_core, spatial_order
from .strength import uniform as hashed_uniform

TILE_SPACINGS = 24  # tile side in mean seed spacings (about 576 seeds a tile)
_COUNT_KEY = 1 << 62  # hash ids of the tiles' remainder draw, apart from the interface ids


@kernel
def _insert(pts, x0, y0, cell, nx, ny, head, nxt):
    """Points ``pts`` into the linked-cell grid (head, nxt) of `seeds._accept_hard_core`."""
    for i in range(pts.shape[0]):
        ix = min(max(int((pts[i, 0] - x0) / cell), 0), nx - 1)
        iy = min(max(int((pts[i, 1] - y0) / cell), 0), ny - 1)
        nxt[i] = head[ix * ny + iy]
        head[ix * ny + iy] = i


class TileGrid:
    """The tiles of a width x height specimen of ``n`` blocks, numbered with ``axis`` (0: x,
    1: y; the strip axis) as the slow index."""

    def __init__(self, width: float, height: float, n: int, axis: int, seed: int, seeding: str = "poisson-disk",
                 coverage: float = COVERAGE):
        self.width, self.height, self.n, self.axis, self.seed = float(width), float(height), int(n), axis, int(seed)
        self.seeding = seeding
        self.spacing = math.sqrt(width * height / n)
        self.nx = max(1, int(round(width / (TILE_SPACINGS * self.spacing))))
        self.ny = max(1, int(round(height / (TILE_SPACINGS * self.spacing))))
        self.tw, self.th = self.width / self.nx, self.height / self.ny
        self.n_tiles = self.nx * self.ny
        # hard-core radius of the whole specimen's Poisson disk (seeds.poisson_disk)
        self.r = 2.0 * math.sqrt(coverage * width * height / (n * math.pi))
        base, extra = divmod(self.n, self.n_tiles)
        counts = np.full(self.n_tiles, base, dtype=np.int64)
        if extra:
            h = hashed_uniform(self.seed, np.arange(self.n_tiles, dtype=np.int64) + _COUNT_KEY)
            counts[np.argsort(h, kind="stable")[:extra]] += 1
        self.counts = counts
        self.offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

    # ------------------------------------------------------------------ numbering
    def tile(self, tx, ty):
        """Tile id of tile column tx, row ty (arrays or ints)."""
        return tx * self.ny + ty if self.axis == 0 else ty * self.nx + tx

    def coords(self, t):
        """(tx, ty) of tile id t."""
        t = np.asarray(t)
        return (t // self.ny, t % self.ny) if self.axis == 0 else (t % self.nx, t // self.nx)

    def colour(self, t) -> np.ndarray:
        tx, ty = self.coords(t)
        return (tx % 2) + 2 * (ty % 2)

    def neighbours(self, t: int) -> list[int]:
        """The (up to 8) tiles around tile t."""
        tx, ty = (int(v) for v in self.coords(t))
        return [int(self.tile(x, y)) for x in range(tx - 1, tx + 2) for y in range(ty - 1, ty + 2)
                if (x, y) != (tx, ty) and 0 <= x < self.nx and 0 <= y < self.ny]

    def ring(self, tiles) -> set[int]:
        """``tiles`` and the tiles around them."""
        out = set(int(t) for t in tiles)
        for t in list(out):
            out.update(self.neighbours(t))
        return out

    def rank_tiles(self, size: int) -> np.ndarray:
        """(size + 1,) tile ranges of the ranks' generation work: contiguous in tile id, with
        near-equal block counts (a rank may get none)."""
        target = (np.arange(size + 1, dtype=np.int64) * self.n) // max(size, 1)
        return np.searchsorted(self.offsets, target, side="left").clip(0, self.n_tiles).astype(np.int64)

    def origin(self, t: int) -> tuple[float, float]:
        tx, ty = (int(v) for v in self.coords(t))
        return tx * self.tw, ty * self.th

    # ------------------------------------------------------------------ seeds
    def _stream(self, t: int) -> np.random.Generator:
        return np.random.Generator(np.random.PCG64(np.random.SeedSequence([self.seed, int(t)])))

    def seeds(self, tiles) -> dict[int, np.ndarray]:
        """The seeds of each of ``tiles`` (tile id -> (count, 2) [m], in block-id order), and
        of the tiles they depend on."""
        need = set(int(t) for t in tiles)
        if self.seeding == "poisson-disk":  # the tiles of earlier colours around them, recursively
            todo = list(need)
            while todo:
                t = todo.pop()
                c = int(self.colour(t))
                for u in self.neighbours(t):
                    if int(self.colour(u)) < c and u not in need:
                        need.add(u)
                        todo.append(u)
        done: dict[int, np.ndarray] = {}
        for t in sorted(need, key=lambda u: (int(self.colour(u)), u)):
            done[t] = self._tile_seeds(t, done)
        return {t: done[t] for t in sorted(need)}

    def _tile_seeds(self, t: int, done: dict) -> np.ndarray:
        n_t = int(self.counts[t])
        x0, y0 = self.origin(t)
        rng = self._stream(t)
        scale = np.array([self.tw, self.th])
        if n_t == 0:
            return np.zeros((0, 2))
        if self.seeding != "poisson-disk":
            pts = rng.random((n_t, 2)) * scale + np.array([x0, y0])
        else:
            c = int(self.colour(t))
            around = [done[u] for u in self.neighbours(t) if int(self.colour(u)) < c]
            fixed = np.vstack(around) if around else np.zeros((0, 2))
            # a grid over the tile and its neighbours (the hard core is shorter than a tile)
            gx0, gy0 = x0 - self.tw, y0 - self.th
            cell = self.r / math.sqrt(2.0) * 1.0001
            gnx = max(1, int(math.ceil(3.0 * self.tw / cell)))
            gny = max(1, int(math.ceil(3.0 * self.th / cell)))
            head = -np.ones(gnx * gny, dtype=np.int64)
            k = len(fixed)
            nxt = -np.ones(k + n_t, dtype=np.int64)
            pts = np.empty((k + n_t, 2))
            pts[:k] = fixed
            _insert(fixed, gx0, gy0, cell, gnx, gny, head, nxt)  # the neighbours' points into the grid
            count = k
            for _ in range(1000):
                cand = rng.random((max(4 * n_t, 64), 2)) * scale + np.array([x0, y0])
                count = _accept_hard_core(cand, self.r, gx0, gy0, cell, gnx, gny, head, nxt, pts, count, k + n_t)
                if count >= k + n_t:
                    break
            else:  # pragma: no cover - coverage 0.45 is well below the jamming limit
                raise RuntimeError(f"Poisson-disk sampling of tile {t} did not reach its count")
            pts = pts[k:]
        order = spatial_order(pts - np.array([x0, y0]), self.tw, self.th)
        return np.ascontiguousarray(pts[order])

    def gids(self, t: int) -> np.ndarray:
        return np.arange(self.offsets[t], self.offsets[t + 1], dtype=np.int64)
