"""The tiles of the distributed set-up (pdem/specimen/tiles.py) and the cells computed from
part of the seeds (pdem/specimen/local_voronoi.py): counts, the hard core across tiles,
seeds that do not depend on which tiles are asked for, and cells that are bit for bit those
of all the seeds, at the sides and corners too."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from pdem.specimen.local_voronoi import local_cells
from pdem.specimen.tiles import TileGrid


def grid(n=6000, w=0.3, h=0.2, axis=0, seed=3, seeding="poisson-disk"):
    return TileGrid(w, h, n, axis, seed, seeding)


def test_counts_sum_to_the_block_count_and_ids_follow_the_tiles():
    g = grid(n=6001)
    assert g.n_tiles > 4
    assert g.counts.sum() == 6001 and g.counts.max() - g.counts.min() <= 1
    assert np.array_equal(g.offsets, np.concatenate([[0], np.cumsum(g.counts)]))
    for size in (1, 2, 3, 7, 100):
        tb = g.rank_tiles(size)
        assert tb[0] == 0 and tb[-1] == g.n_tiles and np.all(np.diff(tb) >= 0)
    # the strip axis is the slow index of the tile numbering
    tx, ty = g.coords(np.arange(g.n_tiles))
    assert np.all(np.diff(tx) >= 0)
    assert np.array_equal(g.tile(tx, ty), np.arange(g.n_tiles))
    gy = grid(axis=1)
    tx, ty = gy.coords(np.arange(gy.n_tiles))
    assert np.all(np.diff(ty) >= 0)


def test_hard_core_holds_across_tiles_and_seeds_stay_in_their_tile():
    g = grid()
    seeds = g.seeds(range(g.n_tiles))
    pts = np.vstack([seeds[t] for t in range(g.n_tiles)])
    assert len(pts) == g.n
    d, _ = cKDTree(pts).query(pts, k=2)
    assert d[:, 1].min() >= g.r * (1 - 1e-12)
    for t, p in seeds.items():
        x0, y0 = g.origin(t)
        assert np.all((p[:, 0] >= x0) & (p[:, 0] <= x0 + g.tw) & (p[:, 1] >= y0) & (p[:, 1] <= y0 + g.th))


@pytest.mark.parametrize("seeding", ["poisson-disk", "uniform"])
def test_a_tile_has_the_same_seeds_whatever_else_is_asked_for(seeding):
    g = grid(seeding=seeding)
    every = g.seeds(range(g.n_tiles))
    for t in (0, g.n_tiles // 2, g.n_tiles - 1):
        alone = g.seeds([t])
        assert np.array_equal(alone[t], every[t])
    other = grid(seed=4, seeding=seeding).seeds([0])[0]
    assert not np.array_equal(other, every[0])


def test_cells_from_part_of_the_seeds_are_bitwise_those_of_all():
    g = grid(n=3000)
    every = g.seeds(range(g.n_tiles))
    pts = np.vstack([every[t] for t in range(g.n_tiles)])
    gid = np.arange(g.n, dtype=np.int64)
    band = 6 * g.spacing
    known_all = lambda x, y: np.ones(np.shape(x), dtype=bool)  # noqa: E731
    want, ptr, verts, pairs, edges = local_cells(pts, gid, gid, g.width, g.height, band, g.spacing, known_all)
    assert np.array_equal(want, gid)
    area = 0.5 * np.array([np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
                           for v in np.split(verts, ptr[1:-1])])
    assert np.all(area > 0)
    assert area.sum() == pytest.approx(g.width * g.height, rel=1e-12)
    # every corner of the rectangle is a vertex of exactly one cell
    for corner in ((0, 0), (g.width, 0), (0, g.height), (g.width, g.height)):
        assert np.count_nonzero(np.all(verts == corner, axis=1)) == 1
    # one tile and the ring around it: its cells and edges are bit for bit the same
    for t in (0, g.n_tiles // 2):
        ring = sorted(g.ring([t]))
        sub = np.concatenate([g.gids(u) for u in ring])
        mine = np.nonzero(np.isin(sub, g.gids(t)))[0]
        mask = np.zeros(g.n_tiles, bool)
        mask[ring] = True

        def known(x, y):
            xr = np.abs(np.where(x > g.width, 2 * g.width - x, x))
            yr = np.abs(np.where(y > g.height, 2 * g.height - y, y))
            tx = np.clip((xr // g.tw).astype(int), 0, g.nx - 1)
            ty = np.clip((yr // g.th).astype(int), 0, g.ny - 1)
            return mask[g.tile(tx, ty)]
        w2, p2, v2, pr2, e2 = local_cells(pts[sub], sub, mine, g.width, g.height, band, g.spacing, known)
        for k, c in enumerate(sub[w2]):
            if c in g.gids(t):
                assert np.array_equal(v2[p2[k]:p2[k + 1]], verts[ptr[c]:ptr[c + 1]]), c
        full = {(int(a), int(b)): e for (a, b), e in zip(pairs, edges)}
        for (a, b), e in zip(sub[w2][pr2], e2):
            assert np.array_equal(full[(int(a), int(b))], e)


def test_a_rank_that_lacks_seeds_around_a_cell_says_so():
    g = grid(n=3000)
    seeds = g.seeds([0])
    pts, gid = seeds[0], g.gids(0)
    with pytest.raises(RuntimeError, match="beyond the seeds this rank holds"):
        local_cells(pts, gid, np.arange(len(gid)), g.width, g.height, 6 * g.spacing, g.spacing,
                    lambda x, y: (x < g.tw) & (y < g.th))
