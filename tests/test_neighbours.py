"""The dense-grid neighbour search finds exactly the brute-force neighbours."""
import numpy as np
import pytest
import taichi as ti

from taichi_cast.solver.neighbours import NeighbourGrid


@ti.data_oriented
class Probe:
    def __init__(self, dim, pts, lower, upper, cell, deterministic=True):
        n = len(pts)
        self.x = ti.Vector.field(dim, ti.f32, shape=n)
        self.fixed = ti.field(ti.i32, shape=n)
        self.x.from_numpy(pts.astype(np.float32))
        self.grid = NeighbourGrid(dim, self.x, self.fixed, lower, upper, cell, n, deterministic)
        self.count = ti.field(ti.i32, shape=n)
        self.idsum = ti.field(ti.i32, shape=n)
        self.idsq = ti.field(ti.f64, shape=n)

    @ti.func
    def task(self, i, j, xij, r2, acc: ti.template()):
        acc[0] += 1.0
        acc[1] += ti.cast(j, ti.f64)
        acc[2] += ti.cast(j, ti.f64) * ti.cast(j, ti.f64)

    def probe(self, n, radius):
        self._probe(n, radius, "all")

    def probe_moving(self, n, radius):
        self._probe(n, radius, "moving")

    @ti.kernel
    def _probe(self, n: ti.i32, radius: ti.f32, which: ti.template()):
        for i in range(n):
            acc = ti.Vector([0.0, 0.0, 0.0], dt=ti.f64)
            if ti.static(which == "moving"):
                self.grid.for_each_moving_neighbour(i, radius, self.task, acc)
            elif ti.static(which == "melt"):
                self.grid.for_each_melt_neighbour(i, radius, self.task, acc)
            elif ti.static(which == "mould"):
                self.grid.for_each_mould_neighbour(i, radius, self.task, acc)
            else:
                self.grid.for_each_neighbour(i, radius, self.task, acc)
            self.count[i] = ti.cast(acc[0], ti.i32)
            self.idsum[i] = ti.cast(acc[1], ti.i32)
            self.idsq[i] = acc[2]

    def near(self, n, which):
        """The grid's moving_near ('moving') or melt_near ('melt') of every particle."""
        out = np.zeros(n, np.int32)
        self._near(n, out, which)
        return out

    @ti.kernel
    def _near(self, n: ti.i32, out: ti.types.ndarray(), which: ti.template()):
        for i in range(n):
            if ti.static(which == "moving"):
                out[i] = self.grid.moving_near(i)
            else:
                out[i] = self.grid.melt_near(i)


def block_has(pts, cell, selected):
    """1 where a selected particle is in the 3^d block of cells around each particle."""
    c = np.floor(pts.astype(np.float32) / cell).astype(int)
    return (np.abs(c[:, None, :] - c[selected][None, :, :]).max(-1) <= 1).any(1).astype(np.int32)


def brute_force(pts, radius):
    d2 = ((pts[:, None, :] - pts[None, :, :]) ** 2).sum(-1)
    adj = (d2 < radius * radius) & ~np.eye(len(pts), dtype=bool)
    idx = np.arange(len(pts))
    return adj.sum(1), (adj * idx).sum(1), (adj * idx.astype(float) ** 2).sum(1), d2


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("deterministic", [True, False])
def test_neighbours_equal_brute_force(dim, deterministic):
    rng = np.random.default_rng(42 + dim)
    lower, upper, cell = np.zeros(dim), np.array([1.0, 0.7, 0.5][:dim]), 0.1
    n = 1500 if dim == 2 else 2500
    pts = rng.uniform(lower, upper, size=(n, dim))
    # particles on the grid's faces and exactly on cell boundaries
    pts[:50, 0] = 0.0
    pts[50:100, 1] = upper[1] - 1e-6
    pts[100:150, 0] = 0.3  # a cell boundary
    pts[150:200] = np.round(pts[150:200] / cell) * cell
    pts[150:200] = np.minimum(pts[150:200], upper - 1e-6)
    pts = pts.astype(np.float32).astype(np.float64)
    d = np.sqrt(((pts[:, None, :] - pts[None, :, :]) ** 2).sum(-1))
    radius = 0.0999
    # pairs within float32 rounding of the radius could legitimately differ: pick a radius with none
    while (np.abs(d - radius) < 1e-6).any():
        radius -= 3e-6
    p = Probe(dim, pts, lower, upper, cell, deterministic)
    p.grid.build(n)
    assert p.grid.escaped[None] == 0
    # a stable permutation in cell order
    order = p.grid.sorted_index.to_numpy()
    assert sorted(order) == list(range(n))
    cells = p.grid.particle_cell.to_numpy()[order]
    assert np.all(np.diff(cells) >= 0)
    p.probe(n, radius)
    count, idsum, idsq, _ = brute_force(pts, radius)
    assert count.mean() > 5  # the probe sees real neighbourhoods
    np.testing.assert_array_equal(p.count.to_numpy(), count)
    np.testing.assert_array_equal(p.idsum.to_numpy(), idsum)
    np.testing.assert_allclose(p.idsq.to_numpy(), idsq, rtol=0, atol=0.5)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("deterministic", [True, False])
def test_moving_neighbours_are_the_moving_ones(dim, deterministic):
    """With walls (fixed) among the liquid, each cell holds its moving particles first: the
    moving-only scan finds exactly the moving neighbours, the full scan still all of them."""
    rng = np.random.default_rng(7 + dim)
    lower, upper, cell = np.zeros(dim), np.array([1.0, 0.7, 0.5][:dim]), 0.1
    n = 1500 if dim == 2 else 2500
    pts = rng.uniform(lower, upper, size=(n, dim)).astype(np.float32).astype(np.float64)
    fixed = (rng.random(n) < 0.6).astype(np.int32)          # 60 % walls
    radius = 0.0937
    p = Probe(dim, pts, lower, upper, cell, deterministic)
    p.fixed.from_numpy(fixed)
    p.grid.build(n)
    order = p.grid.sorted_index.to_numpy()
    cells = p.grid.particle_cell.to_numpy()[order]
    assert np.all(np.diff(cells) >= 0)
    # inside every cell: the moving particles, then the fixed ones
    key = cells * 2 + fixed[order]
    assert np.all(np.diff(key) >= 0)
    count, idsum, _, d2 = brute_force(pts, radius)
    p.probe(n, radius)
    np.testing.assert_array_equal(p.count.to_numpy(), count)
    adj = (d2 < radius * radius) & ~np.eye(n, dtype=bool) & (fixed == 0)[None, :]
    p.probe_moving(n, radius)
    np.testing.assert_array_equal(p.count.to_numpy(), adj.sum(1))
    np.testing.assert_array_equal(p.idsum.to_numpy(), (adj * np.arange(n)).sum(1))
    assert adj.sum(1).mean() > 2


@pytest.mark.parametrize("deterministic", [True, False])
def test_each_class_scan_finds_exactly_its_class(deterministic):
    """Liquid (code 0), other melt (frozen 2, inlet 3) and mould (1) in one grid: each cell holds
    them in that order, and the liquid-only, melt-only and mould-only scans find exactly their
    class's neighbours; melt_near flags the cells around any melt."""
    rng = np.random.default_rng(11)
    lower, upper, cell = np.zeros(3), np.array([1.0, 0.7, 0.5]), 0.1
    n = 2500
    pts = rng.uniform(lower, upper, size=(n, 3)).astype(np.float32).astype(np.float64)
    fixed = rng.choice([0, 1, 2, 3], size=n, p=[0.1, 0.7, 0.15, 0.05]).astype(np.int32)
    radius = 0.0937
    p = Probe(3, pts, lower, upper, cell, deterministic)
    p.fixed.from_numpy(fixed)
    p.grid.build(n)
    order = p.grid.sorted_index.to_numpy()
    cells = p.grid.particle_cell.to_numpy()[order]
    rank = np.array([0, 2, 1, 1])[fixed[order]]             # liquid, other melt, mould
    assert np.all(np.diff(cells * 3 + rank) >= 0)
    _, _, _, d2 = brute_force(pts, radius)
    near = (d2 < radius * radius) & ~np.eye(n, dtype=bool)
    for which, wanted in (("moving", fixed == 0), ("melt", fixed != 1), ("mould", fixed == 1)):
        adj = near & wanted[None, :]
        p._probe(n, radius, which)
        np.testing.assert_array_equal(p.count.to_numpy(), adj.sum(1), err_msg=which)
        np.testing.assert_array_equal(p.idsum.to_numpy(), (adj * np.arange(n)).sum(1))
    np.testing.assert_array_equal(p.near(n, "melt"), block_has(pts, cell, fixed != 1))


def test_escaped_particles_are_counted_not_lost():
    pts = np.array([[0.5, 0.5], [1.5, 0.2], [0.2, -0.1], [np.nan, 0.3]])
    p = Probe(2, pts, np.zeros(2), np.ones(2), 0.1)
    p.grid.build(len(pts))
    assert p.grid.escaped[None] == 3


def test_moving_near_flags_the_cells_around_liquid():
    """moving_near(i): 1 exactly where a moving particle shares particle i's 3^d block of cells
    (one read of a dilated per-cell flag instead of 3^d counts)."""
    rng = np.random.default_rng(3)
    lower, upper, cell = np.zeros(3), np.array([1.0, 0.7, 0.5]), 0.1
    n = 3000
    pts = rng.uniform(lower, upper, size=(n, 3))
    fixed = (rng.random(n) < 0.995).astype(np.int32)         # a few moving particles
    p = Probe(3, pts, lower, upper, cell)
    p.fixed.from_numpy(fixed)
    p.grid.build(n)
    want = block_has(pts, cell, fixed == 0)
    np.testing.assert_array_equal(p.near(n, "moving"), want)
    assert 0.1 < want.mean() < 0.9
