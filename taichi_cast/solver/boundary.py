"""Walls: particles on the fluid lattice continued outside the domain. They keep their position
and push the liquid with their pressure in eq. (17). Two ways to give them that pressure
(sph.boundary):
  'extrapolated' (default; Adami, Hu & Adams 2012, J. Comput. Phys. 231:7057, eq. 27): each wall
  particle near liquid takes the kernel-weighted mean of the liquid's pressure plus the hydrostatic
  difference, p_w = sum_f (p_f + rho_f g . (x_w - x_f)) W_wf / sum_f W_wf (floored at 0, so walls
  never pull liquid), and its density from eq. (21) inverted. The liquid then rests at its own
  spacing from the wall, which matters for heat: melt-mould conduction (eq. 24) acts over that
  distance. This pass computes it.
  'dynamic' (Crespo, Gomez-Gesteira & Dalrymple 2007, Comput. Mater. Continua 5:173): the wall
  density evolves by eq. (16) (floored at rho_0, in flow.integrate) and gives the pressure by
  eq. (21). A dry wall starts at rho_0 and adds the passing liquid's density on top, so thin
  films ride about 2 dx above it; kept for comparison.
On top, the Lennard-Jones repulsion of Monaghan (1994) acts between a fluid and a wall particle
closer than 0.9 dx (flow.wall_repulsion), so no fluid particle crosses a wall. Frozen melt does
not repel this way: it freezes where liquid may already be closer than r0, and a sudden
repulsion would kick that liquid; its pressure alone holds the liquid.
"""

import taichi as ti

from ..kinds import FLUID
from ..setup.resolve import GAMMA
from ..sph_kernel import w_cubic


@ti.data_oriented
class Boundary:
    def __init__(self, fields, grid, res):
        self.f = fields
        self.grid = grid
        self.dim = fields.dim
        self.max_support = float(res.cell_size)
        self.gravity = ti.Vector(res.gravity, dt=ti.f32)

    @ti.func
    def _wall_task(self, i, j, xij, r2, acc: ti.template()):
        """Adami et al. (2012) eq. (27) sums: liquid pressure plus hydrostatic difference."""
        if self.f.props.kind[j] == FLUID:
            h = self.f.pair_h(i, j)
            if r2 < 4.0 * h * h:
                w = w_cubic(ti.sqrt(r2), h, self.dim)
                acc[0] += (self.f.work.p[j] + self.f.state.rho[j] * self.gravity.dot(xij)) * w
                acc[1] += w

    @ti.kernel
    def wall_pressure(self, n: ti.i32):
        self.wall_pressure_pass(n)

    @ti.func
    def wall_pressure_pass(self, n):
        """Pressure and density of walls and frozen melt extrapolated from the liquid."""
        for i in range(n):
            if self.f.props.kind[i] != FLUID:
                p = 0.0
                if self.grid.moving_near(i) > 0:
                    acc = ti.Vector([0.0, 0.0])
                    self.grid.for_each_moving_neighbour(i, self.max_support, self._wall_task,
                                                        acc)
                    if acc[1] > 0.0:
                        p = ti.max(acc[0] / acc[1], 0.0)
                m = self.f.props.material[i]
                rho = self.f.mat.rho0[m]
                if p > 0.0:               # (most of the mould, with no liquid near, at rest)
                    rho *= ti.pow(p / self.f.mat.B[m] + 1.0, 1.0 / GAMMA)          # eq. (21)
                self.f.state.rho[i] = rho
                self.f.work.p[i] = p
                self.f.work.p_rho2[i] = p / (rho * rho)
