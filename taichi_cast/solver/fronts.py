"""Melt fronts meeting (cold shuts), a heuristic on the SPH free surface: surface particles
(kernel sum of neighbour volumes below SURFACE_SHEPARD) whose outward normals face each other
and that close in faster than FRONT_CLOSING of their speed. A meeting colder than liquidus +
margin (both particles) is a cold shut: the first time is kept per particle
(record.t_cold_shut). Checked every FRONT_EVERY flow steps."""

import taichi as ti

from ..kinds import FLUID, WALL
from ..sph_kernel import dwdr_cubic, w_cubic

FRONT_EVERY = 10       # flow steps between two checks for melt fronts meeting (cold shuts)
SURFACE_SHEPARD = 0.85 # a particle whose kernel sum of neighbour volumes is below this: surface
FRONT_FACING = -0.5    # two surface normals facing each other: n_i . n_j below this
FRONT_CLOSING = 0.25   # ... closing at more than this fraction of the faster one's speed


@ti.data_oriented
class Fronts:
    def __init__(self, fields, grid, res, switches):
        self.f = fields
        self.grid = grid
        self.sw = switches
        self.dim = fields.dim
        self.h0 = float(res.h0)
        self.max_support = float(res.cell_size)
        self.cell_volume = res.particle_volume
        self.margin = res.cold_shut_margin
        vec = fields.vec
        # the cold-shut check's carries: kernel sum and colour gradient; a front's meeting
        self.surf_acc_t = ti.types.struct(s=ti.f32, g=vec)
        self.front_acc_t = ti.types.struct(n=vec, v=vec, met=ti.i32, T_other=ti.f32)

    def due(self, flow_steps: int) -> bool:
        return self.sw.solidifying and flow_steps % FRONT_EVERY == 0

    def check(self, n: int):
        self.fronts(n, self.margin)

    @ti.func
    def _surface_task(self, i, j, xij, r2, acc: ti.template()):
        """Kernel sum of neighbour volumes (1 inside the liquid) and its gradient (the colour
        gradient, pointing into the liquid), over every particle but retired ones."""
        h = self.h0
        if r2 < 4.0 * h * h and r2 > 1e-12 * h * h:
            r = ti.sqrt(r2)
            vol = self.f.props.mass[j] / self.f.state.rho[j]
            if self.f.props.kind[j] == WALL:
                vol = self.cell_volume
            acc.s += vol * w_cubic(r, h, self.dim)
            acc.g += vol * xij * (dwdr_cubic(r, h, self.dim) / r)

    @ti.func
    def _front_task(self, i, j, xij, r2, acc: ti.template()):
        """Two surface particles facing each other and closing in: fronts meeting."""
        if self.f.props.kind[j] == FLUID and self.f.work.shepard[j] < SURFACE_SHEPARD:
            nj = self.f.work.normal[j]
            if acc.n.dot(nj) < FRONT_FACING:
                vij = acc.v - self.f.state.v[j]
                r = ti.sqrt(r2)
                closing = -vij.dot(xij) / r
                top = ti.max(acc.v.norm(), self.f.state.v[j].norm())
                if closing > FRONT_CLOSING * top and closing > 1e-3:
                    acc.met = 1
                    acc.T_other = ti.min(acc.T_other, self.f.state.T[j])

    @ti.kernel
    def fronts(self, n: ti.i32, margin: ti.f32):
        for i in range(n):
            if self.f.props.kind[i] == FLUID:
                acc = self.surf_acc_t(s=self.f.props.mass[i] / self.f.state.rho[i]
                                      * w_cubic(0.0, self.h0, self.dim),
                                      g=ti.Vector.zero(ti.f32, self.dim))
                self.grid.for_each_neighbour(i, self.max_support,
                                             self._surface_task, acc)
                self.f.work.shepard[i] = acc.s
                nrm = ti.Vector.zero(ti.f32, self.dim)
                gl = acc.g.norm()
                if gl > 0.0:
                    nrm = acc.g / gl          # into the liquid; facing fronts: opposite normals
                self.f.work.normal[i] = nrm
        for i in range(n):
            if self.f.props.kind[i] == FLUID and self.f.work.shepard[i] < SURFACE_SHEPARD:
                acc = self.front_acc_t(n=self.f.work.normal[i], v=self.f.state.v[i], met=0,
                                       T_other=1e30)
                self.grid.for_each_neighbour(i, self.max_support,
                                             self._front_task, acc)
                if acc.met:
                    ti.atomic_add(self.f.tally.front_meetings[None], 1)
                    m = self.f.props.material[i]
                    if ti.max(self.f.state.T[i], acc.T_other) < self.f.mat.Tl[m] + margin and \
                            self.f.record.t_cold_shut[i] < 0.0:
                        self.f.record.t_cold_shut[i] = ti.cast(self.f.clock.t[None], ti.f32)
