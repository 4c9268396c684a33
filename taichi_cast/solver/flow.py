"""The flow of weakly compressible SPH (physics.md eqs. 1-22): equation of state, density,
the rates of one fused neighbour pass, and the time integration.

- Time integration is the Verlet scheme of Monaghan (1989) as used by DualSPHysics (Crespo et al.
  2015, Comput. Phys. Commun. 187:204), which needs ONE force evaluation per step:
      v^{n+1} = v^{n-1} + 2 dt a^n,  rho^{n+1} = rho^{n-1} + 2 dt (d rho/dt)^n,
      x^{n+1} = x^n + dt v^n + dt^2 a^n / 2,
  with a plain Euler step (v^{n+1} = v^n + dt a^n, ...) every `verlet_euler_every` = 40 steps to
  keep the odd and even steps from drifting apart. (A forward-Euler update of v and rho from the
  same pass is unstable for the acoustic oscillation of weak compressibility; the leapfrog in time
  is neutrally stable for it.) The leapfrog is in turn unstable for dissipative terms, so those
  (the viscosity of eq. 17 and the density diffusion) enter lagged: the 2 dt jump from level n-1
  uses the dissipative rates evaluated at level n-1 (kept from the previous step), which is a
  forward-Euler step of 2 dt for them and stable under the viscous time-step limit.
- Time step: dt = min(cfl h / (c + |v|max)  [CFL, Monaghan 1992],
                      0.25 sqrt(h / |a|max)  [force limit, Monaghan 1989; Morris et al. 1997],
                      0.125 h^2 / nu_max     [viscous limit, Morris et al. 1997]).
- Viscosity: eq. (17)'s Cleary term with xi = 4.963 in 3D. The term reproduces mu lap(v) when
  2 xi = 2 (d + 2) (Monaghan 2005, Rep. Prog. Phys. 68:1703); Cleary's 4.963 is that value for
  d = 3 up to 1 %, so 2D uses xi = (d + 2) = 4. Monaghan's artificial viscosity alpha, when
  asked for, is the same term with the equivalent viscosity mu_art = rho_0 alpha h c / (2 xi) added
  to the physical mu: it damps the acoustic noise of weak compressibility.
- Turbulence: the melt keeps its own viscosity; what the particles cannot resolve is the
  sub-particle-scale (SPS) model of Dalrymple & Rogers (2006, Coastal Eng. 53:141) in its
  eddy-viscosity form, Smagorinsky's nu_t = (C_s dx)^2 |S|, |S| = sqrt(2 S_ab S_ab), C_s = 0.12
  (as DualSPHysics' laminar+SPS option). The strain rate comes from the velocity gradient
  grad v_i = sum_j (m_j / rho_j) (v_j - v_i) (x) grad_i W_ij gathered in the same fused pass and
  used one step later (kept in the state, so it follows the particle through a reorder); nu_t
  enters eq. (17)'s term with the melt's mu (the pair's harmonic mean), the isotropic part of
  the SPS stress is absorbed into the pressure, and its share of the viscous time-step limit is
  taken every step. Monaghan's artificial viscosity (below) is off by default.
- Walls meet each melt as that melt: the walls' table row is the first melt's, so for another
  melt a liquid-wall pair takes the wall's density from its pressure by that melt's eq. (21) and
  its mass as that density times the lattice volume; the wall's viscosity is the liquid's own.
- eta^2 = 0.01 h^2 as in physics.md.
- Weak compressibility makes acoustic noise; two standard measures keep it small. (a) The liquid
  starts in hydrostatic equilibrium (setup/layout.py). (b) With the continuity density (16), an
  optional density diffusion term (delta-SPH, Molteni & Colagrossi 2009, Comput. Phys. Commun.
  180:861) between liquid particles of one material, with the hydrostatic difference removed
  (Fourtakas et al. 2019, Comput. Fluids 190:346); sph.density_diffusion = delta.
- Density tied to the arrangement: the continuity density (16) is the time derivative of the
  neighbour sum (18), so it keeps for ever whatever gap a particle starts with; melt that enters
  as a stream (its neighbour sum short of rho0, its density rho0) stays that much too thin when
  it lands (issue 27: 17 % in a poured part). Every sph.density_reinit_every flow steps each
  liquid particle's density moves REINIT_RELAXATION of the way to the arrangement's,
  rho_sum = [sum_j m_j (rho0_i / rho0_j) W_ij + sum_walls rho_w V W_iw] / S, S the lattice's own
  kernel sum (setup/resolve.py): the walls count at the density their extrapolated pressure
  gives them (not their mass at rest, which biased a hydrostatic tank's pressure low). Where the
  support is full this is the plain sum, so loose melt inside the casting feels the tension that
  closes it up; where it is not (a free surface: the colour gradient |grad c| h above
  FULL_SUPPORT_GRADIENT) the sum is truncated and floored at rho0, so a surface carries no
  tension. Colagrossi & Landrini (2003, J. Comput. Phys. 191:448) re-initialise every 20-30
  steps with a Shepard filter, which smooths the density but keeps the gap; the plain sum
  closes it. The shift enters rho^(n-1) alike, so the Verlet scheme's two levels stay apart by
  the same amount.
- The flow feels solidification: the melt viscosity rises with f_s as a suspension's, the
  Krieger & Dougherty (1959, Trans. Soc. Rheol. 3:137) law mu = mu_l (1 - f_s / 0.64)^(-2.5 x 0.64),
  capped at f_s = critical_solid_fraction.
"""

import taichi as ti

from ..kinds import DT_LIMITS, FLUID, FROZEN, INLET, WALL
from ..setup.resolve import GAMMA, KD_EXPONENT, KD_FS_CAP, KD_PACKING, VARIABLE_H_CAP
from ..sph_kernel import dwdr_cubic, w_cubic
from .capillary import SurfaceTension
from .thermal import not_finite64

VERLET_EULER_EVERY = 40  # Crespo et al. (2015): an Euler step every 40 Verlet steps
# the density's re-initialisation (module docstring): each one closes this share of the gap
# between the continuity density and the arrangement's (2 % every 20 steps: an e-folding of some
# 1,000 steps). Replacing it whole (1.0) or a tenth at a time left a settled tank's pressure
# 13-30 % and 5 % off rho g h, against 3 % with none: a neighbour sum carries the particle-scale
# disorder of the packing, and c^2 turns 0.1 % of it into a fifth of the hydrostatic pressure;
# at 2 % the tank stays within 3.8 % and a 2D pour still compacts to 1.0003 rho0 in 1 s.
REINIT_RELAXATION = 0.02
# |grad c| h (c = the colour function of melt and walls) above which a particle's support is not
# full: 0.59 on a flat surface's top row, 0.058-0.071 on the row below (3D, 2D lattices), 0 from
# the third; a poured, disordered interior stays below 0.03 (95th percentile)
FULL_SUPPORT_GRADIENT = 0.05
# and a sum short of this share of rho0 is not a full support either, whatever its gradient: a
# lone particle (0.27 in 2D, 0.15 in 3D) or a droplet of a few has no gradient but no neighbours;
# loose melt inside a casting (0.8-0.9) and a free surface's top row (0.76) lie above
FULL_SUPPORT_SUM = 0.6
F32_EXPONENT = 0x7F800000   # the exponent bits of an IEEE 754 single
N_LIMITS = len(DT_LIMITS)
CUT_TO_FRAME = DT_LIMITS.index("frame")


@ti.func
def shorter(dt, bound, limit, which):
    """(dt, bound) or, where `limit` is shorter, (limit, which): ti.min's value, and its
    origin counted."""
    out_dt, out_bound = dt, bound
    if limit < dt:
        out_dt, out_bound = ti.cast(limit, ti.f64), which
    return out_dt, out_bound


@ti.func
def not_finite32(value):
    """NaN or infinite, from the bits (fast-math keeps integer tests)."""
    return (ti.bit_cast(ti.cast(value, ti.f32), ti.u32) & F32_EXPONENT) == F32_EXPONENT


@ti.data_oriented
class Flow:
    def __init__(self, fields, grid, exits, inflow, res, switches, launch_by_pass=False):
        """launch_by_pass: the force passes one launch each (forces(): for the kernel
        profiler), not fused into one."""
        self.f = fields
        self.grid = grid
        self.exits = exits
        self.inflow = inflow
        self.sw = switches
        self.launch_by_pass = bool(launch_by_pass)
        self.dim = fields.dim
        self.h0 = float(res.h0)
        self.xi = float(res.xi)
        self.eta2 = float(res.eta2)
        self.sound_speed = float(res.sound_speed)
        self.repulsion_D = float(res.repulsion_D)
        self.r0 = res.repulsion_r0
        self.delta = res.delta
        self.delta_hc = res.delta_hc
        self.max_support = float(res.cell_size)
        self.dt_cfl_c = res.dt_cfl_c
        self.dt_visc = res.dt_visc
        self.dt_heat = res.dt_heat
        self.gravity = ti.Vector(res.gravity, dt=ti.f32)
        self.sps_coefficient = float(res.sps_coefficient)
        self.nu_max = float(res.nu_max)
        self.wall_material = len(res.materials.names) - 1    # the walls' row of the table
        self.particle_volume = float(res.particle_volume)
        self.lattice_sum = float(res.lattice_sum)
        self.dt_capillary = res.dt_capillary
        # the melt's surface tension (capillary.py), where the case asks for it
        self.surface = SurfaceTension(fields, res) if switches.surface_tension else None
        vec = fields.vec
        # what the force pass carries per particle i through its neighbour loop: the sums
        # (conservative and dissipative parts apart, see the time integration) and i's own values
        # (and, with the eddy viscosity, the velocity gradient)
        members = dict(a=vec, drho=ti.f32, a_diss=vec, drho_diss=ti.f32, v=vec, rho=ti.f32,
                       p_rho2=ti.f32, mu=ti.f32, rho0=ti.f32, wall_scale=ti.f32, kind=ti.i32,
                       material=ti.i32)
        if switches.sps:
            members["grad_v"] = ti.types.matrix(self.dim, self.dim, ti.f32)
        if switches.reinit:
            members["rho_sum"] = ti.f32
            members["colour"] = vec
        if switches.surface_tension:
            members.update(SurfaceTension.pair_members(vec))
        self.pair_acc_t = ti.types.struct(**members)

    # ------------------------------------------------------------ per-particle terms
    @ti.func
    def tait_pressure(self, rho, m):
        """Tait equation of state, eqs. (21)-(22): p = B ((rho / rho0)^7 - 1)."""
        ratio = rho / self.f.mat.rho0[m]
        r2 = ratio * ratio
        return self.f.mat.B[m] * (r2 * r2 * r2 * ratio - 1.0)

    @ti.func
    def suspension_viscosity(self, mu, fs, m):
        """Krieger-Dougherty (1959): mu (1 - f_s / 0.64)^(-2.5 x 0.64), f_s capped at the
        critical solid fraction and short of the packing fraction, where the law is infinite
        (the same cap as the viscous time-step limit's, setup/resolve.py)."""
        fs_c = ti.min(ti.min(fs, self.f.mat.fs_crit[m]), KD_FS_CAP)
        return mu * ti.pow(1.0 - fs_c / KD_PACKING, -KD_EXPONENT)

    @ti.func
    def eddy_viscosity(self, rho, strain):
        """Smagorinsky eddy viscosity of the SPS model (Dalrymple & Rogers 2006, eqs. 8-9):
        mu_t = rho (C_s dx)^2 |S|."""
        return rho * self.sps_coefficient * strain

    @ti.func
    def strain_rate(self, grad_v):
        """|S| = sqrt(2 S_ab S_ab) with S = (grad v + grad v^T) / 2."""
        S = 0.5 * (grad_v + grad_v.transpose())
        return ti.sqrt(2.0 * (S * S).sum())

    @ti.func
    def smoothing_length(self, ratio):
        """Variable smoothing length, eq. (20): h = h0 (rho0 / rho)^(1/d) (the caller caps it
        at VARIABLE_H_CAP h0, the support the grid is sized for)."""
        return self.h0 * ti.pow(1.0 / ratio, 1.0 / self.dim)

    @ti.func
    def wall_density_as(self, rho0_i, material_i, p_j):
        """A wall's density as melt i sees it: from its pressure by that melt's eq. (21)."""
        return rho0_i * ti.pow(1.0 + p_j / self.f.mat.B[material_i], 1.0 / GAMMA)

    @ti.func
    def arrangement_mass(self, kind_j, mj, rho_j, rho0_i, material_j):
        """What neighbour j weighs in particle i's neighbour sum (eq. 18, module docstring): a
        wall its lattice volume at its current density (rho_j as melt i sees it), any melt its
        mass scaled to melt i's rest density (two melts side by side are each at rest)."""
        weight = mj * (rho0_i / self.f.mat.rho0[material_j])
        if kind_j == WALL:
            weight = rho_j * self.particle_volume
        return weight

    @ti.func
    def arrangement_density(self, mass_sum, colour, rho0, h):
        """The density particle i's neighbours give it (module docstring): the neighbour sum
        over the lattice's own (eq. 18 / S) where its support is full, floored at rho0 where it
        is not (a free surface: |grad c| h above FULL_SUPPORT_GRADIENT, which a lattice's
        second row from the surface already is below)."""
        rho = mass_sum / self.lattice_sum
        if not self.full_support(rho, colour, rho0, h):
            rho = ti.max(rho, rho0)
        return rho

    @ti.func
    def full_support(self, rho_sum, colour, rho0, h):
        """No free surface within the support: the colour gradient small and the sum not far
        short (FULL_SUPPORT_GRADIENT, FULL_SUPPORT_SUM)."""
        return colour.norm() * h <= FULL_SUPPORT_GRADIENT * rho0 and \
            rho_sum >= FULL_SUPPORT_SUM * rho0

    # ------------------------------------------------------------ pair terms
    @ti.func
    def continuity(self, mj, vij, grad):
        """Continuity density rate, eq. (16): sum_j m_j v_ij . grad_i W_ij."""
        return mj * vij.dot(grad)

    @ti.func
    def density_diffusion(self, rho_i, rho_j, rho0_i, mj, xij, r2, grad):
        """delta-SPH (Molteni & Colagrossi 2009) with the hydrostatic part removed (Fourtakas
        et al. 2019): delta h c 2 [(rho_j - rho_i) - (rho_j - rho_i)_h] (r_ji . grad W) /
        (r^2 + eta^2) m_j / rho_j, (rho_j - rho_i)_h = rho0 g . (x_j - x_i) / c^2."""
        drho_h = rho0_i * self.gravity.dot(-xij) / (self.sound_speed ** 2)
        psi = 2.0 * ((rho_j - rho_i) - drho_h)
        return self.delta_hc * psi * (-xij).dot(grad) / (r2 + self.eta2) * mj / rho_j

    @ti.func
    def pressure_force(self, mj, p_rho2_i, p_rho2_j, grad):
        """Symmetric pressure term, eq. (17) first sum / eq. (13):
        -m_j (p_i / rho_i^2 + p_j / rho_j^2) grad_i W_ij."""
        return -mj * (p_rho2_i + p_rho2_j) * grad

    @ti.func
    def cleary_viscosity(self, mj, rho_i, rho_j, mu_ij, vij, xij, r2, grad):
        """Cleary viscosity, eq. (17) second sum: m_j / (rho_i rho_j) xi mu_ij (v_ij . r_ij) /
        (r^2 + eta^2) grad_i W_ij, mu_ij = 2 mu_i mu_j / (mu_i + mu_j) times 2."""
        return (mj / (rho_i * rho_j) * self.xi * mu_ij * vij.dot(xij)
                / (r2 + self.eta2)) * grad

    @ti.func
    def wall_repulsion(self, r, r2, xij):
        """Monaghan (1994, J. Comput. Phys. 110:399, sect. 4) Lennard-Jones wall force,
        p1 = 12, p2 = 4: D [(r0/r)^12 - (r0/r)^4] r_vec / r^2 for r < r0, D = (c/10)^2,
        r0 = 0.9 dx: a particle squeezing between the wall particles of the lattice passes dx / 2
        from two of them in 2D (midway) and 0.71 dx from four in 3D (a face centre), where
        r0 = dx / 2 gave no force at all (a 2 m/s jet then went through a 3-layer floor at the
        default sound speed); liquid at rest, about dx from the wall, feels none."""
        s = self.r0 / r
        s2 = s * s
        s4 = s2 * s2
        return self.repulsion_D * (s4 * s4 * s4 - s4) / r2 * xij

    # ------------------------------------------------------------ passes
    def forces(self, n: int, boundary):
        """P3-P5 of a flow step:
        P3 pressure, viscosity, smoothing length (eqs. 20-22) [P3b summation density, eqs. 18/19,
        and the pressure again]; P4 the walls' pressure from the liquid (Adami et al. 2012);
        P5 d rho/dt and dv/dt (eqs. 16-17).
        In one launch: each launch costs some 0.1 ms, more than a pass over a small mould. With
        the kernel profiler on (--profile) one launch per pass, so that each is timed apart."""
        if not self.launch_by_pass:
            self._forces(n, boundary)
            return
        self.equation_of_state(n, 0)
        if self.sw.density_mode != 0:
            self.density(n)
            self.equation_of_state(n, 1)
        if self.sw.extrapolated_walls:
            boundary.wall_pressure(n)
        self.rates(n)

    @ti.kernel
    def _forces(self, n: ti.i32, boundary: ti.template()):
        self._equation_of_state_pass(n, 0)
        if ti.static(self.sw.density_mode != 0):
            self._density_pass(n)
            self._equation_of_state_pass(n, 1)
        if ti.static(self.sw.extrapolated_walls):
            boundary.wall_pressure_pass(n)
        self._rates_pass(n)

    @ti.kernel
    def equation_of_state(self, n: ti.i32, take_summed: ti.i32):
        self._equation_of_state_pass(n, take_summed)

    @ti.kernel
    def density(self, n: ti.i32):
        self._density_pass(n)

    @ti.kernel
    def rates(self, n: ti.i32):
        self._rates_pass(n)

    @ti.func
    def _equation_of_state_pass(self, n, take_summed):
        """Pressure (eqs. 21-22), viscosity (with solidification and the eddy viscosity of the
        last strain rate) and smoothing length (eq. 20)."""
        self.f.health.nu_t_max[None] = 0.0
        for i in range(n):
            m = self.f.props.material[i]
            rho = self.f.state.rho[i]
            if ti.static(self.sw.density_mode != 0):
                if take_summed and self.f.props.kind[i] == FLUID:
                    rho = self.f.work.rho_sum[i]
                    self.f.state.rho[i] = rho
            # extrapolated walls (and frozen melt, the inlet buffer) take p from the liquid in
            # the next pass (boundary.py)
            if ti.static(not self.sw.extrapolated_walls) or self.f.props.kind[i] == FLUID:
                p = self.tait_pressure(rho, m)
                self.f.work.p[i] = p
                self.f.work.p_rho2[i] = p / (rho * rho)
            mu = self.f.mat.mu[m]
            if ti.static(self.sw.solidifying):
                if self.f.props.kind[i] != WALL:
                    mu = self.suspension_viscosity(mu, self.f.state.fs[i], m)
            mu_t = 0.0
            if ti.static(self.sw.sps):
                if self.f.props.kind[i] == FLUID:
                    mu_t = self.eddy_viscosity(rho, self.f.state.strain[i])
                    ti.atomic_max(self.f.health.nu_t_max[None], mu_t / rho)
            self.f.work.mu_t[i] = mu_t
            self.f.work.mu[i] = mu + self.f.mat.mu_art[m] + mu_t
            h = self.h0
            if ti.static(self.sw.variable_h):
                h = self.smoothing_length(rho / self.f.mat.rho0[m])
                if h > VARIABLE_H_CAP * self.h0:
                    h = VARIABLE_H_CAP * self.h0
                    ti.atomic_add(self.f.health.h_capped[None], 1)
            self.f.work.h[i] = h

    @ti.func
    def _density_task(self, i, j, xij, r2, acc: ti.template()):
        """acc[0] += m_j W_ij (eq. 18); acc[1] += (m_j / rho_j) W_ij (denominator of eq. 19)."""
        h = self.f.pair_h(i, j)
        if r2 < 4.0 * h * h:
            use = True
            if ti.static(self.sw.density_mode == 2):
                use = self.f.props.material[j] == self.f.props.material[i]   # eq. (19): same material
            if use:
                w = w_cubic(ti.sqrt(r2), h, self.dim)
                acc[0] += self.f.props.mass[j] * w
                acc[1] += self.f.props.mass[j] / self.f.state.rho[j] * w

    @ti.func
    def _density_pass(self, n):
        """Summation density, eq. (18), or its Shepard-normalised form, eq. (19)."""
        for i in range(n):
            if self.f.props.kind[i] == FLUID:
                h = self.f.work.h[i]
                w0 = w_cubic(0.0, h, self.dim)
                acc = ti.Vector([self.f.props.mass[i] * w0,
                                 self.f.props.mass[i] / self.f.state.rho[i] * w0])
                self.grid.for_each_neighbour(i, self.max_support,
                                             self._density_task, acc)
                if ti.static(self.sw.density_mode == 1):
                    self.f.work.rho_sum[i] = acc[0]                      # eq. (18)
                else:
                    self.f.work.rho_sum[i] = acc[0] / acc[1]             # eq. (19)

    @ti.func
    def _rates_task(self, i, j, xij, r2, acc: ti.template()):
        """One pair's contributions to acc.a (dv_i/dt, eq. 17) and acc.drho (d rho_i/dt, eq. 16).

        acc also carries particle i's own values, loaded once per particle rather than per pair.
        """
        h = self.f.pair_h(i, j)
        kind_j = self.f.props.kind[j]
        if (acc.kind == FLUID or kind_j == FLUID) and r2 > 1e-12 * h * h:
            r = ti.sqrt(r2)
            grad = xij * (dwdr_cubic(r, h, self.dim) / r)                # eq. (9)
            vij = acc.v - self.f.state.v[j]
            mj = self.f.props.mass[j]
            rho_j = self.f.state.rho[j]
            p_rho2_j = self.f.work.p_rho2[j]
            if kind_j == WALL and acc.kind == FLUID and acc.wall_scale != 1.0:
                # a melt other than the one the walls were given: the wall as this melt
                # (module docstring), its density from its pressure by this melt's eq. (21)
                p_j = self.f.work.p[j]
                rho_j = self.wall_density_as(acc.rho0, acc.material, p_j)
                mj = rho_j * self.particle_volume
                p_rho2_j = p_j / (rho_j * rho_j)
            if ti.static(self.sw.reinit):
                if acc.kind == FLUID:
                    mass_j = self.arrangement_mass(kind_j, mj, rho_j, acc.rho0,
                                                   self.f.props.material[j])
                    acc.rho_sum += mass_j * w_cubic(r, h, self.dim)      # eq. (18)
                    acc.colour += mass_j * grad                          # rho0 grad c
            acc.drho += self.continuity(mj, vij, grad)                   # eq. (16)
            if ti.static(self.sw.density_mode == 0 and self.delta > 0.0):
                if acc.kind == FLUID and kind_j == FLUID and \
                        acc.material == self.f.props.material[j]:
                    acc.drho_diss += self.density_diffusion(acc.rho, rho_j, acc.rho0, mj, xij,
                                                            r2, grad)
            if acc.kind == FLUID:
                if ti.static(self.sw.sps):
                    acc.grad_v += (mj / rho_j) * (-vij).outer_product(grad)
                if ti.static(self.sw.surface_tension):
                    self.surface.sums(kind_j, j, r, h, grad, acc)
                f = self.pressure_force(mj, acc.p_rho2, p_rho2_j, grad)
                # harmonic mean of mu; a wall takes the liquid's own
                mu_ij = 2.0 * acc.mu
                if ti.static(not self.sw.uniform_mu):
                    if kind_j != WALL:
                        mu_j = self.f.work.mu[j]
                        mu_ij = 4.0 * acc.mu * mu_j / (acc.mu + mu_j + 1e-30)
                acc.a_diss += self.cleary_viscosity(mj, acc.rho, rho_j, mu_ij, vij, xij, r2, grad)
                if kind_j == WALL and r < self.r0:
                    f += self.wall_repulsion(r, r2, xij)
                acc.a += f

    @ti.func
    def _rates_pass(self, n):
        """ONE neighbour pass: d rho/dt (eq. 16, + delta-SPH) and dv/dt (eq. 17: pressure,
        Cleary viscosity, gravity, wall repulsion); the largest speed and acceleration."""
        self.f.health.a_max[None] = 0.0
        self.f.health.v_max[None] = 0.0
        for i in range(n):
            kind_i = self.f.props.kind[i]
            # a wall particle's density changes only through liquid near it, and only dynamic
            # boundary particles need that change (extrapolated walls take it from the boundary)
            scan = kind_i == FLUID
            if ti.static(not self.sw.extrapolated_walls):
                if not scan:
                    scan = self.grid.moving_near(i) > 0
            zero = ti.Vector.zero(ti.f32, self.dim)
            a, a_diss, drho, drho_diss = zero, zero, 0.0, 0.0
            if scan:                # (the rest, most of the mould, only has its rates zeroed)
                m = self.f.props.material[i]
                rho0 = self.f.mat.rho0[m]
                acc = self.pair_acc_t(a=zero, drho=0.0, a_diss=zero, drho_diss=0.0,
                                      v=self.f.state.v[i], rho=self.f.state.rho[i],
                                      p_rho2=self.f.work.p_rho2[i], mu=self.f.work.mu[i],
                                      rho0=rho0,
                                      wall_scale=rho0 / self.f.mat.rho0[self.wall_material],
                                      kind=kind_i, material=m)
                if ti.static(self.sw.reinit):
                    acc.rho_sum = self.f.props.mass[i] * w_cubic(0.0, self.f.work.h[i], self.dim)
                if ti.static(self.sw.surface_tension):
                    acc.st_nhat = self.f.state.normal[i]
                self.grid.for_each_neighbour(i, self.max_support, self._rates_task, acc)
                if ti.static(self.sw.reinit):
                    if kind_i == FLUID:
                        self.f.work.rho_sum[i] = self.arrangement_density(
                            acc.rho_sum, acc.colour, rho0, self.f.work.h[i])
                drho, drho_diss = acc.drho, acc.drho_diss
                if kind_i == FLUID:
                    a = acc.a + self.gravity                            # F_i of eq. (17)
                    if ti.static(self.sw.surface_tension):
                        a += self.surface.force(i, m, acc)
                    a_diss = acc.a_diss
                    ti.atomic_max(self.f.health.a_max[None], (a + a_diss).norm())
                    ti.atomic_max(self.f.health.v_max[None], acc.v.norm())
                    if ti.static(self.sw.sps):
                        self.f.state.strain[i] = self.strain_rate(acc.grad_v)
            self.f.work.a[i] = a
            self.f.work.a_diss[i] = a_diss
            self.f.work.drho[i] = drho
            self.f.work.drho_diss[i] = drho_diss

    @ti.func
    def time_step(self, t_target):
        """The smallest of the CFL, force, viscous and diffusion limits, never past t_target;
        which of them set it is counted in tally.dt_bound (kinds.DT_LIMITS' order: run.json
        numerics.time_step)."""
        h0 = self.h0
        v_top = ti.max(self.f.health.v_max[None], self.f.inlet_speed[None])
        dt = ti.cast(self.dt_cfl_c / (self.sound_speed + v_top), ti.f64)           # CFL
        bound = 0
        if self.f.health.a_max[None] > 0.0:
            dt, bound = shorter(dt, bound, 0.25 * ti.sqrt(h0 / self.f.health.a_max[None]), 1)
        dt, bound = shorter(dt, bound, self.dt_visc, 2)                          # viscous limit
        if ti.static(self.sw.sps):                                  # with the eddy viscosity
            dt, bound = shorter(dt, bound, 0.125 * h0 * h0 / (self.nu_max +
                                                               self.f.health.nu_t_max[None]), 3)
        dt, bound = shorter(dt, bound, self.dt_heat, 4)                          # diffusion limit
        if ti.static(self.sw.surface_tension):     # capillary waves (Brackbill et al. 1992)
            dt, bound = shorter(dt, bound, self.dt_capillary, 5)
        ti.atomic_min(self.f.health.dt_free_min[None], dt)   # the watchdog's time-step collapse
        remaining = t_target - self.f.clock.t[None]
        if remaining < dt:
            dt = remaining
            bound = CUT_TO_FRAME                             # cut to land on a frame
        for k in ti.static(range(N_LIMITS)):
            if bound == k:
                self.f.tally.dt_bound[None][k] += 1
        return dt

    @ti.func
    def non_finite(self, x, v, rho):
        """1 when a coordinate (f64), a velocity component or the density (f32) is NaN or
        infinite. Taichi compiles with fast-math, which folds `x != x` away, so the test reads
        the bit pattern: a float whose exponent bits are all set is NaN or infinite."""
        bad = 0
        for d in ti.static(range(self.dim)):
            if not_finite64(x[d]) or not_finite32(v[d]):
                bad = 1
        if not_finite32(rho):
            bad = 1
        return bad

    @ti.kernel
    def integrate(self, n: ti.i32, t_target: ti.f64, euler: ti.i32, reinit: ti.i32) -> ti.f64:
        """Verlet kick-drift (module docstring) with the dissipative rates lagged; the inlet
        buffer moves at its speed; melt that left (exits.py) is retired; reinit: the liquid's
        density re-initialised from its arrangement (module docstring). Returns the new time
        (read with the launch, not by another)."""
        dt = self.time_step(t_target)
        self.f.clock.dt[None] = dt
        self.f.clock.t[None] += dt
        for i in range(n):
            kind = self.f.props.kind[i]
            # extrapolated walls keep their place and take their density from the liquid
            # (boundary.py): nothing to integrate
            if ti.static(not self.sw.extrapolated_walls) or kind != WALL:
                dtf = ti.cast(self.f.clock.dt[None], ti.f32)
                # Verlet: from level n-1 with 2 dt, or (every few steps) an Euler step from level n
                base_dt = 2.0 * dtf
                if euler:
                    base_dt = dtf
                rho = self.f.state.rho[i]
                # conservative rates from level n, dissipative ones lagged (level n-1) on
                # Verlet steps
                drho_diss = self.f.work.drho_diss[i]
                drho_diss_base = self.f.state.drho_diss_prev[i] if not euler else drho_diss
                rho_base = self.f.state.rho_prev[i] if not euler else rho
                drho = self.f.work.drho[i] + drho_diss_base
                rho_new = rho
                rho_level_n = rho
                if kind == FLUID:
                    if ti.static(self.sw.density_mode == 0):
                        rho_new = rho_base + base_dt * drho                          # eq. (16)
                        if ti.static(self.sw.reinit):
                            if reinit:
                                shift = REINIT_RELAXATION * (self.f.work.rho_sum[i] - rho)
                                rho_new += shift
                                rho_level_n = rho + shift
                elif ti.static(not self.sw.extrapolated_walls):
                    # walls and frozen melt as dynamic boundary particles
                    rho_new = ti.max(rho_base + base_dt * drho,
                                     self.f.mat.rho0[self.f.props.material[i]])
                self.f.state.rho_prev[i] = rho_level_n
                self.f.state.rho[i] = rho_new
                self.f.state.drho_diss_prev[i] = drho_diss
                if ti.static(self.sw.has_inlet):
                    if kind == INLET:
                        self.inflow.move_buffer(i, dtf)
                if kind == FLUID:
                    v = self.f.state.v[i]
                    a_diss = self.f.work.a_diss[i]
                    a_diss_base = self.f.state.a_diss_prev[i] if not euler else a_diss
                    v_base = self.f.state.v_prev[i] if not euler else v
                    v_new = v_base + base_dt * (self.f.work.a[i] + a_diss_base)
                    # the step's displacement in f32, added to the f64 position (fields.py)
                    dx = dtf * v + 0.5 * dtf * dtf * (self.f.work.a[i] + a_diss)
                    x = self.f.state.x[i] + ti.cast(dx, ti.f64)
                    self.f.state.v_prev[i] = v
                    self.f.state.v[i] = v_new
                    self.f.state.a_diss_prev[i] = a_diss
                    self.f.state.x[i] = x
                    if ti.static(self.sw.surface_tension):
                        self.f.state.normal[i] = self.f.work.surface_normal[i]
                        self.f.state.curvature[i] = self.f.work.surface_curvature[i]
                    if self.non_finite(x, v_new, rho_new):
                        ti.atomic_add(self.f.health.nan_count[None], 1)
                    else:
                        gone = self.exits.leave(i, x, v_new)
                        if ti.static(self.sw.density_mode != 1) and gone == 0:
                            rho0_i = self.f.mat.rho0[self.f.props.material[i]]
                            ti.atomic_max(self.f.health.rho_dev[None],
                                          ti.abs(rho_new / rho0_i - 1.0))
        return self.f.clock.t[None]

    @ti.kernel
    def zero_velocities(self, n: ti.i32) -> ti.f64:
        """Stop the flow (heat-only stage); returns the kinetic energy removed."""
        ke = ti.cast(0.0, ti.f64)
        for i in range(n):
            if self.f.props.kind[i] == FLUID:
                v = self.f.state.v[i]
                ke += 0.5 * ti.cast(self.f.props.mass[i] * v.dot(v), ti.f64)
                self.f.state.v[i] = ti.Vector.zero(ti.f32, self.dim)
                self.f.state.v_prev[i] = ti.Vector.zero(ti.f32, self.dim)
        return ke

    @ti.func
    def _arrangement_task(self, i, j, xij, r2, acc: ti.template()):
        """acc[0] the neighbour sum, acc[1:] rho0 grad c (module docstring), of melt particle i."""
        h = self.f.pair_h(i, j)
        kind_j = self.f.props.kind[j]
        if r2 < 4.0 * h * h and r2 > 1e-12 * h * h and (kind_j == WALL or kind_j == FLUID
                                                        or kind_j == FROZEN):
            r = ti.sqrt(r2)
            m = self.f.props.material[i]
            rho0 = self.f.mat.rho0[m]
            rho_j = self.f.state.rho[j]
            if kind_j == WALL and rho0 != self.f.mat.rho0[self.wall_material]:
                rho_j = self.wall_density_as(rho0, m, self.f.work.p[j])
            mass_j = self.arrangement_mass(kind_j, self.f.props.mass[j], rho_j, rho0,
                                           self.f.props.material[j])
            acc[0] += mass_j * w_cubic(r, h, self.dim)
            grad = xij * (dwdr_cubic(r, h, self.dim) / r)
            for d in ti.static(range(self.dim)):
                acc[1 + d] += mass_j * grad[d]

    @ti.kernel
    def arrangement(self, n: ti.i32, ratio: ti.types.ndarray(), full: ti.types.ndarray()):
        """Per melt particle (memory order; others 0): its neighbour sum over the lattice's and
        rho0 (1 for melt as dense as a lattice at rest: issue 27's compaction) and whether its
        support is full (no free surface within it)."""
        for i in range(n):
            kind = self.f.props.kind[i]
            ratio[i] = 0.0
            full[i] = 0
            if kind == FLUID or kind == FROZEN:
                h = self.f.work.h[i]
                acc = ti.Vector.zero(ti.f32, self.dim + 1)
                acc[0] = self.f.props.mass[i] * w_cubic(0.0, h, self.dim)
                self.grid.for_each_neighbour(i, self.max_support, self._arrangement_task, acc)
                rho0 = self.f.mat.rho0[self.f.props.material[i]]
                colour = ti.Vector([acc[1 + d] for d in ti.static(range(self.dim))])
                rho_sum = acc[0] / self.lattice_sum
                ratio[i] = rho_sum / rho0
                if self.full_support(rho_sum, colour, rho0, h):
                    full[i] = 1

    @ti.func
    def _count_task(self, i, j, xij, r2, acc: ti.template()):
        h = self.f.pair_h(i, j)
        if r2 < 4.0 * h * h:
            acc[0] += 1

    @ti.kernel
    def neighbour_counts(self, n: ti.i32, out: ti.types.ndarray()):
        """Neighbours inside the support of each particle (memory order)."""
        for i in range(n):
            acc = ti.Vector([0])
            self.grid.for_each_neighbour(i, self.max_support,
                                         self._count_task, acc)
            out[i] = acc[0]
