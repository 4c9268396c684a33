"""Dense-grid neighbour search with a counting sort.

The grid covers the whole simulation box (domain plus wall layers plus a margin) with cubic cells
whose edge is the largest support radius, so the neighbours of a particle lie in its own cell and
the 3^d cells around it. Each build:

1. bins every particle (cell index per particle, particles per cell by atomic counts),
2. takes an exclusive prefix sum of the counts (a blocked two-level scan written in Taichi, because
   `ti.algorithms.PrefixSumExecutor` runs only on CUDA/Vulkan),
3. scatters particle indices into cell order (a stable counting sort) in three classes per cell:
   the moving particles (the liquid) first, then the other fixed ones that are not mould (frozen
   melt, the inlet buffer), then the mould (code `mould_code`). A scan that wants only the liquid
   (the walls' extrapolated pressure) reads each cell's first `cell_moving` slots, one that wants
   only melt (the mould's side of melt-mould conduction) its first `cell_melt`, one that wants
   only mould (mould-mould conduction) the rest, and none of them touches what it does not want
   (issue 17: the walls' pressure read some 475 candidates per wall particle, nearly all of them
   wall, and took 47 % of a 3D pour's step).

There is no per-cell capacity: a cell holds as many particles as land in it. Cells are numbered
x-fastest, so the three cells (ix-1..ix+1) of one (iy, iz) row are contiguous in the sorted order and
a neighbour scan visits 3^(d-1) contiguous index ranges rather than 3^d cells.

On the CPU the scatter runs serially in particle order, which makes the order inside each cell, and
therefore every floating-point sum over neighbours, identical run after run (determinism). On GPUs it
uses atomics, which is fast but orders particles inside a cell arbitrarily.

The pair loops run on the grid's own copy of the positions, `local`: f32, relative to the grid's
lower corner, refreshed from the simulation's positions (f64 in the solver, fields.py) by every
build and every reorder. Taken against the grid's corner, a pair distance x_i - x_j is exact to
the f32 spacing of the grid's extent (not of the distance from the origin, which at a die-casting
step would be too coarse), and the copy is a compact array read in cell order, so the pair loops
stay f32 and touch 12 bytes per candidate instead of a particle's whole state. Between a build and
the next, the pair loops see the positions of that build.

A particle outside the grid is never clamped silently: it is counted in `escaped` (and binned into
the nearest cell only so memory stays valid) and the simulation stops with a diagnosis.
"""

import math

import numpy as np
import taichi as ti

from ..memory import neighbour_grid_bytes

SCAN_BLOCK = 1024


@ti.data_oriented
class NeighbourGrid:
    def __init__(self, dim: int, positions, fixed, lower, upper, cell_size: float,
                 capacity: int, deterministic: bool, retired_from: int = 0, mould_code: int = 1):
        """positions: vector field of particle positions (any float type; the grid keeps its own
        f32 copy relative to `lower`, see the module docstring); fixed: i32 field, 0 for
        particles that move (fluid), nonzero for fixed ones, `mould_code` for the mould (walls).
        Cells count their moving and their non-mould particles so a particle with no liquid (or
        no melt) near can skip its scan. With retired_from > 0, a particle whose `fixed` code is
        at least that value has left the simulation (through an outlet): it goes into one extra
        bin after every real cell, so the sorted order puts it last and no neighbour scan ever
        meets it."""
        self.x = positions
        self.fixed = fixed
        self.mould_code = int(mould_code)
        self.dim = dim
        self.cell_size = float(cell_size)
        self.lower = np.asarray(lower, dtype=np.float64)
        extent = np.asarray(upper, dtype=np.float64) - self.lower
        self.shape = tuple(max(1, int(math.ceil(e / cell_size))) for e in extent)
        self.upper = self.lower + np.asarray(self.shape) * cell_size
        self.num_cells = int(np.prod(self.shape))
        self.num_bins = self.num_cells + 1          # the last bin holds retired particles
        self.retired_from = int(retired_from)
        self.capacity = capacity
        self.deterministic = deterministic
        self.num_blocks = (self.num_bins + SCAN_BLOCK - 1) // SCAN_BLOCK

        self.grid_lower = ti.Vector(list(self.lower), dt=ti.f64)
        self.grid_shape = ti.Vector(list(self.shape), dt=ti.i32)
        self.cell_count = ti.field(ti.i32, shape=self.num_bins)
        self.cell_moving = ti.field(ti.i32, shape=self.num_bins)     # the liquid's slots
        self.cell_melt = ti.field(ti.i32, shape=self.num_bins)       # + frozen melt and inlet
        self.cell_start = ti.field(ti.i32, shape=self.num_bins + 1)
        self.cell_other_cursor = ti.field(ti.i32, shape=self.num_bins)
        self.cell_mould_cursor = ti.field(ti.i32, shape=self.num_bins)
        self.cell_near_moving = ti.field(ti.i32, shape=self.num_bins)   # 1: moving within 3^d
        self.cell_near_melt = ti.field(ti.i32, shape=self.num_bins)     # 1: melt within 3^d
        self.block_sum = ti.field(ti.i32, shape=self.num_blocks)
        self.particle_cell = ti.field(ti.i32, shape=capacity)   # at the last build / reorder
        self.cell_tmp = ti.field(ti.i32, shape=capacity)
        self.sorted_index = ti.field(ti.i32, shape=capacity)  # sorted slot -> particle index
        self.local = ti.Vector.field(dim, ti.f32, shape=capacity)  # positions - lower, f32
        self.escaped = ti.field(ti.i32, shape=())
        self.escaped_example = ti.field(ti.i32, shape=())

    @staticmethod
    def memory_bytes(num_cells: int, capacity: int, dim: int = 3) -> int:
        return neighbour_grid_bytes(num_cells, capacity, dim)

    # ---------------------------------------------------------------- binning
    @ti.func
    def cell_coord(self, xl):
        """The cell of a position in the grid's frame (relative to its lower corner)."""
        c = ti.Vector.zero(ti.i32, self.dim)
        for d in ti.static(range(self.dim)):
            c[d] = ti.cast(ti.floor(xl[d] / self.cell_size), ti.i32)
        return c

    @ti.func
    def refresh(self, i):
        """Particle i's position into the grid's frame: the difference in the positions' own
        precision, then f32."""
        xl = ti.cast(self.x[i] - ti.cast(self.grid_lower, self.x.dtype), ti.f32)
        self.local[i] = xl
        return xl

    @ti.func
    def linear(self, c):
        idx = c[0]
        if ti.static(self.dim == 2):
            idx = c[0] + self.grid_shape[0] * c[1]
        else:
            idx = c[0] + self.grid_shape[0] * (c[1] + self.grid_shape[1] * c[2])
        return idx

    @ti.func
    def _count(self, n):
        for c in range(self.num_bins):
            self.cell_count[c] = 0
            self.cell_moving[c] = 0
            self.cell_melt[c] = 0
        self.escaped[None] = 0
        self.escaped_example[None] = -1
        for i in range(n):
            lin = self.num_cells
            retired = False
            if ti.static(self.retired_from > 0):
                retired = self.fixed[i] >= self.retired_from
            xl = self.refresh(i)
            if not retired:
                c = self.cell_coord(xl)
                outside = 0
                for d in ti.static(range(self.dim)):
                    # `not (a >= b)` also catches NaN coordinates
                    if not (c[d] >= 0 and c[d] < self.grid_shape[d]):
                        outside = 1
                    c[d] = ti.max(0, ti.min(c[d], self.grid_shape[d] - 1))
                if outside:
                    ti.atomic_add(self.escaped[None], 1)
                    ti.atomic_max(self.escaped_example[None], i)
                lin = self.linear(c)
                if self._is_moving(i):
                    ti.atomic_add(self.cell_moving[lin], 1)
                if not self._is_mould(i):
                    ti.atomic_add(self.cell_melt[lin], 1)
            self.particle_cell[i] = lin
            ti.atomic_add(self.cell_count[lin], 1)

    @ti.func
    def _scan(self):
        # level 1: exclusive scan inside each block, in parallel over blocks
        for b in range(self.num_blocks):
            s = 0
            end = ti.min((b + 1) * SCAN_BLOCK, self.num_bins)
            for k in range(b * SCAN_BLOCK, end):
                self.cell_start[k] = s
                s += self.cell_count[k]
            self.block_sum[b] = s
        # level 2: exclusive scan of the block sums (few), serially
        ti.loop_config(serialize=True)
        for b in range(1):
            s = 0
            for k in range(self.num_blocks):
                t = self.block_sum[k]
                self.block_sum[k] = s
                s += t
            self.cell_start[self.num_bins] = s
        # level 3: add the block offsets; cell_count becomes the scatter's cursor of the moving
        # particles, the other two those of the other melt (after the moving) and of the mould
        # (after all melt)
        for k in range(self.num_bins):
            self.cell_start[k] += self.block_sum[k // SCAN_BLOCK]
            self.cell_count[k] = 0
            self.cell_other_cursor[k] = 0
            self.cell_mould_cursor[k] = 0

    @ti.func
    def _is_moving(self, i):
        """A moving particle (code 0): counted in cell_moving, first in its cell (a retired
        particle's code is never 0)."""
        return self.fixed[i] == 0

    @ti.func
    def _is_mould(self, i):
        """A mould particle: last in its cell, after every melt particle."""
        return self.fixed[i] == self.mould_code

    @ti.func
    def _slot_in_cell(self, i, c, cursor_moving, cursor_other, cursor_mould):
        """Particle i's slot in cell c: its class's place (moving | other melt | mould) plus the
        class cursor handed in (what the scatter counted of that class before it)."""
        slot = self.cell_start[c] + cursor_moving
        if self._is_mould(i):
            slot = self.cell_start[c] + self.cell_melt[c] + cursor_mould
        elif not self._is_moving(i):
            slot = self.cell_start[c] + self.cell_moving[c] + cursor_other
        return slot

    @ti.func
    def _scatter_serial(self, n):
        ti.loop_config(serialize=True)
        for i in range(n):
            c = self.particle_cell[i]
            self.sorted_index[self._slot_in_cell(i, c, self.cell_count[c],
                                                 self.cell_other_cursor[c],
                                                 self.cell_mould_cursor[c])] = i
            if self._is_mould(i):
                self.cell_mould_cursor[c] += 1
            elif self._is_moving(i):
                self.cell_count[c] += 1
            else:
                self.cell_other_cursor[c] += 1

    @ti.func
    def _scatter_atomic(self, n):
        for i in range(n):
            c = self.particle_cell[i]
            k_moving, k_other, k_mould = 0, 0, 0
            if self._is_mould(i):
                k_mould = ti.atomic_add(self.cell_mould_cursor[c], 1)
            elif self._is_moving(i):
                k_moving = ti.atomic_add(self.cell_count[c], 1)
            else:
                k_other = ti.atomic_add(self.cell_other_cursor[c], 1)
            self.sorted_index[self._slot_in_cell(i, c, k_moving, k_other, k_mould)] = i

    @ti.func
    def _dilate(self):
        """cell_near_moving (cell_near_melt): 1 in every cell with a moving (a melt) particle in
        its 3^d block, so a mould particle learns whether liquid (melt) is near from one read
        instead of 3^d."""
        for c in range(self.num_bins):
            self.cell_near_moving[c] = 0
            self.cell_near_melt[c] = 0
        for c in ti.grouped(ti.ndrange(*self.shape)):
            lin = self.linear(c)
            if self.cell_melt[lin] > 0:
                moving = self.cell_moving[lin] > 0
                for off in ti.grouped(ti.ndrange(*([(-1, 2)] * self.dim))):
                    cc = c + off
                    if self._in_grid(cc):
                        near = self.linear(cc)
                        self.cell_near_melt[near] = 1
                        if moving:
                            self.cell_near_moving[near] = 1

    @ti.kernel
    def build(self, n: ti.i32):
        """Bin the first n particles and sort their indices by cell (one launch: each launch
        costs some 0.1 ms of Python, as much as a pass over a small mould)."""
        self._count(n)
        self._dilate()
        self._scan()
        if ti.static(self.deterministic):
            self._scatter_serial(n)
        else:
            self._scatter_atomic(n)

    @ti.kernel
    def reset_identity(self, n: ti.i32):
        """After particle data were reordered into sorted order, slot k holds particle k (and
        the grid's copy of the positions and each particle's cell follow them)."""
        for k in range(n):
            i = self.sorted_index[k]
            self.cell_tmp[k] = self.particle_cell[i]
        for k in range(n):
            self.sorted_index[k] = k
            self.particle_cell[k] = self.cell_tmp[k]
            self.refresh(k)

    # ------------------------------------------------------------- neighbours
    @ti.func
    def moving_near(self, i):
        """1 if a moving particle is in the 3^d cells around particle i (at the last build)."""
        return self.cell_near_moving[self.particle_cell[i]]

    @ti.func
    def melt_near(self, i):
        """1 if a melt particle (anything but mould) is in the 3^d cells around particle i."""
        return self.cell_near_melt[self.particle_cell[i]]

    @ti.func
    def _in_grid(self, c):
        inside = True
        for d in ti.static(range(self.dim)):
            if c[d] < 0 or c[d] >= self.grid_shape[d]:
                inside = False
        return inside

    @ti.func
    def _scan_range(self, i, xi, radius2, k0, k1, task: ti.template(), acc: ti.template()):
        for k in range(k0, k1):
            j = self.sorted_index[k]
            xij = xi - self.local[j]
            r2 = xij.dot(xij)
            if r2 < radius2 and j != i:
                task(i, j, xij, r2, acc)

    @ti.func
    def for_each_neighbour(self, i, radius, task: ti.template(), acc: ti.template()):
        """Call task(i, j, x_ij, r_ij^2, acc) for every particle j != i closer than radius to
        particle i, at the positions of the last build (x_ij and r_ij^2 in f32).

        radius must not exceed the cell size. `task` is a @ti.func; `acc` (a local vector) is
        passed by reference and accumulates whatever the task sums.
        """
        xi = self.local[i]
        c = self.cell_coord(xi)
        radius2 = radius * radius
        x_lo = ti.max(c[0] - 1, 0)
        x_hi = ti.min(c[0] + 1, self.grid_shape[0] - 1)
        if ti.static(self.dim == 2):
            for dy in range(-1, 2):
                cy = c[1] + dy
                if 0 <= cy < self.grid_shape[1]:
                    row = self.grid_shape[0] * cy
                    self._scan_range(i, xi, radius2, self.cell_start[row + x_lo],
                                     self.cell_start[row + x_hi + 1], task, acc)
        else:
            for dz in range(-1, 2):
                cz = c[2] + dz
                if 0 <= cz < self.grid_shape[2]:
                    for dy in range(-1, 2):
                        cy = c[1] + dy
                        if 0 <= cy < self.grid_shape[1]:
                            row = self.grid_shape[0] * (cy + self.grid_shape[1] * cz)
                            self._scan_range(i, xi, radius2, self.cell_start[row + x_lo],
                                             self.cell_start[row + x_hi + 1], task, acc)

    @ti.func
    def _for_each_of_class(self, i, radius, which: ti.template(), task: ti.template(),
                           acc: ti.template()):
        """As for_each_neighbour, over one class of each of the 3^d cells' slots (the build's
        order): which = 0 the moving particles, 1 all melt, 2 the mould."""
        xi = self.local[i]
        c = self.cell_coord(xi)
        radius2 = radius * radius
        for off in ti.grouped(ti.ndrange(*([(-1, 2)] * self.dim))):
            cc = c + off
            if self._in_grid(cc):
                lin = self.linear(cc)
                k0 = self.cell_start[lin]
                k1 = self.cell_start[lin + 1]
                if ti.static(which == 0):
                    k1 = k0 + self.cell_moving[lin]
                elif ti.static(which == 1):
                    k1 = k0 + self.cell_melt[lin]
                else:
                    k0 += self.cell_melt[lin]
                self._scan_range(i, xi, radius2, k0, k1, task, acc)

    @ti.func
    def for_each_moving_neighbour(self, i, radius, task: ti.template(), acc: ti.template()):
        """As for_each_neighbour, over the moving particles (the liquid) only."""
        self._for_each_of_class(i, radius, 0, task, acc)

    @ti.func
    def for_each_melt_neighbour(self, i, radius, task: ti.template(), acc: ti.template()):
        """As for_each_neighbour, over the melt (liquid, frozen, inlet: all but mould) only."""
        self._for_each_of_class(i, radius, 1, task, acc)

    @ti.func
    def for_each_mould_neighbour(self, i, radius, task: ti.template(), acc: ti.template()):
        """As for_each_neighbour, over the mould only."""
        self._for_each_of_class(i, radius, 2, task, acc)
