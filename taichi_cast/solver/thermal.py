"""Heat and solidification (physics.md eqs. 23-24; case/materials.py has H(T)).

- Conduction is eq. (24) between every pair, melt-melt, melt-mould and mould-mould, written with
  the particle volume V_j = m_j / rho_j (dx^d for a mould particle):
      dH_i/dt = (1 / rho_i) sum_j V_j (4 k_i k_j / (k_i + k_j)) (T_i - T_j) (r_ij . grad_i W_ij)
                / (r_ij^2 + eta^2),
  rho_i being the mould material's density for a mould particle. The pair sums are antisymmetric,
  so sum_i m_i H_i is conserved to rounding; H is kept in f64.
- An interfacial heat-transfer coefficient h_c (mould.interface_htc) puts a contact resistance
  1/h_c in series with a melt-mould pair's own conduction path: the pair conductivity becomes
      k_ij = 1 / (1 / k_harm + C / (h_c r_ij)),   k_harm = 2 k_i k_j / (k_i + k_j),
  where C = 2 sum_{lattice offsets o, o_n > 0} o_n dx^(d+1) |W'(|o| dx)| is computed once for the
  lattice (setup/resolve.py interface_constant), so that with perfectly conducting sides the
  flux through a flat lattice-aligned interface is exactly h_c (T_metal - T_mould) per unit area
  (C -> 1.5 in 3D, 4/pi in 2D for a fine lattice).
- The mould's outer surface (wall particles with lattice faces that are neither wall nor cavity)
  is adiabatic, held at a fixed temperature, or loses q = h_ext (T - T_ext) per unit area of its
  exposed faces (mould.exterior); the heat that crosses it is counted (enthalpy balance).
- Conduction is dissipative, so it is integrated apart from the Verlet flow step: forward Euler
  for H over the time since the last conduction pass, which runs every `heat_every` flow steps,
  the largest number (at most 10) whose accumulated time stays below the diffusion limit
  dt <= diffusion_number * rho c_p h^2 / k of every material.
- In the flow stage the mould's pairs among themselves are summed on the mould's own cadence
  (issue 17: they were 85 % of the pass and change slowly): every conduction pass takes the pairs
  with melt on either side (melt-melt, melt-mould; a mould particle scans only the melt slots of
  its cells, and only where melt is near), and every `mould_passes`-th pass, the largest number
  (at most 5, setup/resolve.py) whose time stays below the mould's own diffusion limit, also the
  mould-mould pairs over the time since their last pass (clock.t_heat_mould), with the mould's
  exterior condition. Each pair still enters both of its particles in the same pass, so the sum
  of m H stays conserved; what lags is heat spreading inside the mould, by less than a tenth of
  a spacing.
  A pass over all pairs (the heat-only stage, the switch to it) takes each group over its own
  time since it last ran, so any pass brings every particle up to now.
- A melt particle whose f_s reaches the critical solid fraction while it touches solid (a wall
  or frozen particle closer than 1.5 dx) freezes: its kind becomes FROZEN, it stops where it is
  (its velocity, whose momentum is given to the mould and counted, is zeroed; mass unchanged),
  keeps conducting and acts as a wall for the liquid. A particle above the critical fraction
  that touches no solid keeps flowing with the capped viscosity until it does (free-floating
  crystals). Frozen particles do not remelt.
"""

from types import SimpleNamespace

import numpy as np
import taichi as ti

from ..kinds import FLUID, FROZEN, VENTED, WALL
from ..setup.resolve import SURFACE_COLOUR
from ..sph_kernel import dwdr_cubic, w_cubic

# which pairs a conduction pass sums (module docstring)
PAIRS_ALL = 0          # every pair
PAIRS_MELT = 1         # pairs with melt on either side
PAIRS_MOULD = 2        # mould-mould pairs
STEFAN_BOLTZMANN = 5.670374419e-8   # W/m^2/K^4 (CODATA 2018)
F64_EXPONENT = 0x7FF0000000000000   # the exponent bits of an IEEE 754 double: all set, not finite


@ti.func
def not_finite64(value):
    """NaN or infinite, from the bits (Taichi's fast-math folds `H != H` away)."""
    e = ti.u64(F64_EXPONENT)
    return (ti.bit_cast(value, ti.u64) & e) == e


@ti.data_oriented
class Thermal:
    def __init__(self, fields, grid, res, switches):
        self.f = fields
        self.grid = grid
        self.sw = switches
        self.dim = fields.dim
        self.dx = float(res.dx)
        self.eta2 = float(res.eta2)
        self.max_support = float(res.cell_size)
        self.cell_volume = res.particle_volume
        self.touch_r2 = res.touch_r2
        self.dt_heat = res.dt_heat
        self.interface_C = res.interface_C
        self.heat_every = res.heat_every
        self.mould_passes = res.mould_passes
        self.T_ext = 20.0
        self.h_ext = 0.0
        self.interface_htc = 0.0
        # a temperature-dependent h_c (mould.interface_htc = a table): its points, compiled in
        self.htc_points = None
        if switches.mould_thermal:
            self.T_ext = float(res.exterior_temperature)
            self.h_ext = float(res.exterior_htc)
            self.interface_htc = float(res.interface_htc)
            self.htc_points = res.interface_points
        self.htc_table = self.htc_points is not None
        self._lists = SimpleNamespace(tried=False, ready=False, pairs=0)   # build_lists
        # melt particles with f_s < 1 after the last pass that counted them (tally.liquid_left,
        # handed back by that pass's launch so that 'all solid?' costs no read of its own)
        self.liquid_left = -1
        vec = fields.vec
        # the conduction pass's per-particle carry: sums and i's own values
        # (dH: the pairs with melt; dH_mould: mould-mould pairs, over their own time)
        # (colour, cgrad: the colour field and its gradient, for the free surface's heat loss)
        self.heat_acc_t = ti.types.struct(dH=ti.f32, dH_mould=ti.f32, grad=vec, solid=ti.i32,
                                          T=ti.f32, k=ti.f32, wall=ti.i32, colour=ti.f32,
                                          cgrad=vec)
        # the free surface's loss: the air's temperature and convection, the surface measure
        self.T_amb = float(res.ambient_temperature)
        self.h_amb = float(res.free_surface_htc)
        self.surface_kappa = float(res.surface_kappa)
        self.h = float(res.h0)

    def flow_pass(self, n: int, flow_steps: int):
        """Conduction in a flow step (module docstring): every heat_every steps the pairs with
        melt, every mould_passes-th of those also the mould's among themselves."""
        if not self.sw.thermal_active or flow_steps % self.heat_every:
            return
        if (flow_steps // self.heat_every) % self.mould_passes == 0:
            self.catch_up(n)                                    # every pair
        else:
            self.liquid_left = self._conduct(n, PAIRS_MELT, False)

    # ------------------------------------------------------------ H(T), eq. (23)
    @ti.func
    def _node_below(self, table: ti.template(), m, value):
        """The last node k (0 .. n-2) of material m with table[m, k] <= value (bisection; the
        first segment below the table, the last above it)."""
        lo, hi = 0, self.f.mat.n_nodes[m] - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if table[m, mid] <= value:
                lo = mid
            else:
                hi = mid
        return lo

    @ti.func
    def enthalpy_of(self, T, m):
        """H(T) of material m (case/materials.enthalpy), f64."""
        H = ti.cast(0.0, ti.f64)
        if ti.static(self.sw.law_nodes):
            # on the nodes (case/materials._nodes_enthalpy), beyond them c_lo / c_hi
            T0, H0 = self.f.node_T[m, 0], self.f.node_H[m, 0]
            last = self.f.mat.n_nodes[m] - 1
            if T < T0:
                H = H0 + self.f.mat.c_lo[m] * (T - T0)
            elif T > self.f.node_T[m, last]:
                H = self.f.node_H[m, last] + self.f.mat.c_hi[m] * (T - self.f.node_T[m, last])
            else:
                k = self._node_below(self.f.node_T, m, T)
                Ta, Tb = self.f.node_T[m, k], self.f.node_T[m, k + 1]
                Ha, Hb = self.f.node_H[m, k], self.f.node_H[m, k + 1]
                H = Hb
                if Tb > Ta:
                    H = Ha + (Hb - Ha) * (T - Ta) / (Tb - Ta)
        else:
            Ts, Tl = self.f.mat.Ts[m], self.f.mat.Tl[m]
            Hs, Hl = self.f.mat.Hs[m], self.f.mat.Hl[m]
            H = self.f.mat.cs[m] * T
            if T >= Tl:
                H = Hl + self.f.mat.cl[m] * (T - Tl)
            elif T > Ts:
                H = Hs + (Hl - Hs) * (T - Ts) / (Tl - Ts)
        return H

    @ti.func
    def state_on_nodes(self, H, m):
        """(T, f_s, k) from H on material m's nodes (case/materials._nodes_state): the exact
        inverse of enthalpy_of there."""
        k = self._node_below(self.f.node_H, m, H)
        Ha, Hb = self.f.node_H[m, k], self.f.node_H[m, k + 1]
        w = ti.min(ti.max((H - Ha) / (Hb - Ha), 0.0), 1.0)
        T = self.f.node_T[m, k] + w * (self.f.node_T[m, k + 1] - self.f.node_T[m, k])
        fs = self.f.node_fs[m, k] + w * (self.f.node_fs[m, k + 1] - self.f.node_fs[m, k])
        cond = self.f.node_k[m, k] + ti.cast(w, ti.f32) * (self.f.node_k[m, k + 1]
                                                          - self.f.node_k[m, k])
        last = self.f.mat.n_nodes[m] - 1
        if H < self.f.node_H[m, 0]:
            T = self.f.node_T[m, 0] + (H - self.f.node_H[m, 0]) / self.f.mat.c_lo[m]
        elif H > self.f.node_H[m, last]:
            T = self.f.node_T[m, last] + (H - self.f.node_H[m, last]) / self.f.mat.c_hi[m]
        return T, fs, cond

    @ti.func
    def temperature_of(self, H, m):
        """The exact inverse (T, f_s) of H(T) (case/materials.temperature_and_solid_fraction)."""
        Hs, Hl = self.f.mat.Hs[m], self.f.mat.Hl[m]
        T = ti.cast(0.0, ti.f64)
        fs = ti.cast(1.0, ti.f64)
        if H <= Hs:
            T = H / self.f.mat.cs[m]
        elif H >= Hl:
            T = self.f.mat.Tl[m] + (H - Hl) / self.f.mat.cl[m]
            fs = 0.0
        else:
            liquid = (H - Hs) / (Hl - Hs)
            T = self.f.mat.Ts[m] + liquid * (self.f.mat.Tl[m] - self.f.mat.Ts[m])
            fs = 1.0 - liquid
        return ti.Vector([T, fs], dt=ti.f64)

    # ------------------------------------------------------------ pair terms
    @ti.func
    def interface_htc_at(self, T_melt):
        """h_c: the constant, or the table's value at the melt's temperature (linear between its
        points, held beyond them; the points are compiled into the kernel)."""
        h_c = self.interface_htc
        if ti.static(self.htc_table):
            pts = ti.static(self.htc_points)
            h_c = pts[0][1]
            for k in ti.static(range(len(pts) - 1)):
                if T_melt > pts[k][0]:
                    w = ti.min((T_melt - pts[k][0]) / (pts[k + 1][0] - pts[k][0]), 1.0)
                    h_c = pts[k][1] + w * (pts[k + 1][1] - pts[k][1])
        return h_c

    @ti.func
    def pair_conductivity(self, k_i, k_j, r, across_interface, T_melt):
        """Harmonic mean of k (eq. 24's 4 k_i k_j / (k_i + k_j) = 2 k_ij); across the melt-mould
        interface with the contact resistance C / (h_c r) in series (h_c at the melt side's
        temperature where it is a table)."""
        k_ij = 2.0 * k_i * k_j / (k_i + k_j + 1e-30)
        if ti.static(self.interface_htc > 0.0):
            if across_interface and k_ij > 0.0:
                k_ij = 1.0 / (1.0 / k_ij + self.interface_C / (self.interface_htc_at(T_melt) * r))
        return k_ij

    @ti.func
    def conduction(self, v_j, k_ij, T_i, T_j, r, dw, r2):
        """One pair's term of eq. (24) times rho_i:
        V_j 4 k_i k_j / (k_i + k_j) (T_i - T_j) r.grad W / (r^2 + eta^2)."""
        return v_j * 2.0 * k_ij * (T_i - T_j) * r * dw / (r2 + self.eta2)

    @ti.func
    def _heat_task(self, i, j, xij, r2, acc: ti.template()):
        """One pair's term of eq. (24), of the SPH temperature gradient, and of solid contact."""
        h = self.f.pair_h(i, j)
        if self._in_support(r2, h):
            r = ti.sqrt(r2)
            dw = dwdr_cubic(r, h, self.dim)
            kind_j = self.f.props.kind[j]
            wall_j = 1 if kind_j == WALL else 0
            T_j = self.f.state.T[j]
            T_melt = T_j if wall_j == 0 else acc.T      # across the interface: the melt's side
            k_ij = self.pair_conductivity(acc.k, self.f.work.k[j], r, wall_j != acc.wall, T_melt)
            v_j = self.cell_volume
            if wall_j == 0:
                v_j = self.f.props.mass[j] / self.f.state.rho[j]
            term = self.conduction(v_j, k_ij, acc.T, T_j, r, dw, r2)
            if wall_j == 1 and acc.wall == 1:
                acc.dH_mould += term
            else:
                acc.dH += term
            acc.grad += (v_j * (T_j - acc.T) * dw / r) * xij
            if kind_j != FLUID and r2 < self.touch_r2:
                acc.solid += 1
            if ti.static(self.sw.surface_loss):
                acc.colour += v_j * w_cubic(r, h, self.dim)
                acc.cgrad += (v_j * dw / r) * xij

    # ------------------------------------------------------------ per-particle updates
    @ti.func
    def free_surface_loss(self, i, m, acc, volume):
        """dH/dt (J/kg/s, < 0) of melt on a free surface: its share of the surface, A_i =
        V_i |grad c_i| / kappa (resolve.free_surface_factor; c the colour field over melt and
        mould, so melt against the mould has none), times radiation eps sigma (T^4 - T_amb^4)
        and convection h (T - T_amb), over its mass."""
        loss = 0.0
        colour = acc.colour + volume * w_cubic(0.0, self.h, self.dim)
        if colour < SURFACE_COLOUR:
            area = volume * acc.cgrad.norm() / self.surface_kappa
            T_k, T_amb_k = acc.T + 273.15, self.T_amb + 273.15
            q = self.f.mat.emis[m] * STEFAN_BOLTZMANN * (T_k ** 4 - T_amb_k ** 4) \
                + self.h_amb * (acc.T - self.T_amb)
            loss = -q * area / self.f.props.mass[i]
        return loss

    @ti.func
    def exterior_flux(self, i, m, H, dt):
        """The mould's outer surface (mould.exterior): H after dt of a fixed temperature or of
        q = h_ext (T - T_ext) per exposed face; the heat gained is counted."""
        faces = self.f.props.exposed[i]
        m_th = ti.cast(self.f.mat.rho_th[m] * self.cell_volume, ti.f64)
        H_new = H
        if ti.static(self.sw.exterior_mode == 1):
            H_new = self.enthalpy_of(ti.cast(self.T_ext, ti.f64), m)
        else:
            q = self.h_ext * faces * (self.f.state.T[i] - self.T_ext) / (
                self.f.mat.rho_th[m] * self.dx)
            H_new = H - dt * q
        ti.atomic_add(self.f.tally.e_exterior[None], m_th * (H_new - H))
        return H_new

    @ti.func
    def conductivity_of(self, fs, m):
        """The constant law's k = f_s k_s + (1 - f_s) k_l."""
        return fs * self.f.mat.ks[m] + (1.0 - fs) * self.f.mat.kl[m]

    @ti.func
    def set_phase(self, i, m, H):
        """T and f_s from H (eq. 23 inverted), k from f_s (on nodes: k(T) of the table)."""
        self.f.state.H[i] = H
        if ti.static(self.sw.law_nodes):
            T, fs, cond = self.state_on_nodes(H, m)
            self.f.state.T[i] = ti.cast(T, ti.f32)
            self.f.state.fs[i] = ti.cast(fs, ti.f32)
            self.f.work.k[i] = cond
        else:
            Tfs = self.temperature_of(H, m)
            fs = ti.cast(Tfs[1], ti.f32)
            self.f.state.T[i] = ti.cast(Tfs[0], ti.f32)
            self.f.state.fs[i] = fs
            self.f.work.k[i] = self.conductivity_of(fs, m)
        if not_finite64(H):
            ti.atomic_add(self.f.health.nan_count[None], 1)

    @ti.func
    def freeze(self, i, t_now):
        """Melt at the critical solid fraction touching solid becomes rigid in place: mass kept,
        its momentum handed to the mould (and counted)."""
        mass = ti.cast(self.f.props.mass[i], ti.f64)
        v = self.f.state.v[i]
        for d in ti.static(range(self.dim)):
            ti.atomic_add(self.f.tally.momentum_frozen[None][d], mass * v[d])
        self.f.props.kind[i] = FROZEN
        self.f.state.v[i] = ti.Vector.zero(ti.f32, self.dim)
        self.f.state.v_prev[i] = ti.Vector.zero(ti.f32, self.dim)
        self.f.record.t_frozen[i] = ti.cast(t_now, ti.f32)
        ti.atomic_add(self.f.tally.frozen_count[None], 1)

    # ------------------------------------------------------------ heat-only neighbour lists
    # In the heat-only stage nothing moves, so each particle's neighbours are found once: the
    # grid's candidates (3^d cells, some 475 in 3D at support 2.6 dx) are scanned a last time and
    # the ~75 inside the support kept, in the grid's order, with their x_ij. The conduction pass
    # then walks that list with the same pair task, so it sums the same terms in the same order
    # (the heat-only stage gives the same numbers with or without lists).
    LIST_BYTES_MAX = 2 * 1024 ** 3

    def build_lists(self, n: int) -> bool:
        """Neighbour lists for the heat-only stage (after the last grid build); False where they
        would take more than LIST_BYTES_MAX (the pass then scans the grid as in the flow). They
        live in a plain namespace, not a component, so a checkpoint does not carry them: they
        are rebuilt from the grid it restores, at the next heat-only step."""
        lists = SimpleNamespace(tried=True, ready=False, pairs=0)
        self._lists = lists
        lists.start = ti.field(ti.i32, shape=n + 1)
        self._count_pairs(n)
        counts = lists.start.to_numpy()[:n].astype(np.int64)
        pairs = int(counts.sum())
        if pairs * 4 * (1 + self.dim) > self.LIST_BYTES_MAX or pairs >= 2 ** 31:
            return False
        starts = np.zeros(n + 1, dtype=np.int32)
        np.cumsum(counts, out=starts[1:])
        lists.start.from_numpy(starts)
        lists.j = ti.field(ti.i32, shape=max(pairs, 1))
        lists.x = ti.Vector.field(self.dim, ti.f32, shape=max(pairs, 1))
        self._fill_pairs(n)
        lists.ready, lists.pairs = True, pairs
        return True

    @property
    def lists_tried(self) -> bool:
        return self._lists.tried

    @property
    def listed(self) -> bool:
        return self._lists.ready

    @ti.func
    def _in_support(self, r2, h):
        """The pairs eq. (24) sums (and the lists keep): inside the support, not coincident."""
        return r2 < 4.0 * h * h and r2 > 1e-12 * h * h

    @ti.func
    def _count_task(self, i, j, xij, r2, acc: ti.template()):
        if self._in_support(r2, self.f.pair_h(i, j)):
            acc[0] += 1

    @ti.func
    def _fill_task(self, i, j, xij, r2, acc: ti.template()):
        if self._in_support(r2, self.f.pair_h(i, j)):
            self._lists.j[acc[0]] = j
            self._lists.x[acc[0]] = xij
            acc[0] += 1

    @ti.kernel
    def _count_pairs(self, n: ti.i32):
        for i in range(n):
            acc = ti.Vector([0])
            if self._conducts(self.f.props.kind[i]):
                self.grid.for_each_neighbour(i, self.max_support, self._count_task, acc)
            self._lists.start[i] = acc[0]

    @ti.kernel
    def _fill_pairs(self, n: ti.i32):
        for i in range(n):
            if self._conducts(self.f.props.kind[i]):
                acc = ti.Vector([self._lists.start[i]])
                self.grid.for_each_neighbour(i, self.max_support, self._fill_task, acc)

    @ti.func
    def _for_each_listed(self, i, task: ti.template(), acc: ti.template()):
        for k in range(self._lists.start[i], self._lists.start[i + 1]):
            xij = self._lists.x[k]
            task(i, self._lists.j[k], xij, xij.dot(xij), acc)

    @ti.func
    def _conducts(self, kind):
        return kind < VENTED and (kind != WALL or ti.static(self.sw.mould_thermal))

    # ------------------------------------------------------------ passes
    def conduct(self, n: int):
        """Eq. (24) over every pair, each group over the time since it last ran (module
        docstring); in the heat-only stage over the neighbour lists once they are built."""
        self.liquid_left = self._conduct(n, PAIRS_ALL, self.listed)

    def catch_up(self, n: int):
        """Every pair brought up to now with the flow stage's own passes (its mould passes, the
        switch to the heat-only stage): each variant of the pass costs some 0.3 s of compilation
        per run."""
        if self.mould_passes == 1:
            self.conduct(n)
        else:
            self.liquid_left = self._conduct(n, PAIRS_MELT, False)
            self._conduct(n, PAIRS_MOULD, False)

    @ti.func
    def _takes_part(self, i, kind, pairs: ti.template()):
        """Particle i in a pass over `pairs`: with PAIRS_MELT every melt particle and the mould
        with melt in its cells' block; with PAIRS_MOULD the mould."""
        part = self._conducts(kind)
        if ti.static(pairs == PAIRS_MELT):
            part = part and (kind != WALL or self.grid.melt_near(i) > 0)
        elif ti.static(pairs == PAIRS_MOULD):
            part = part and kind == WALL
        return part

    @ti.kernel
    def _conduct(self, n: ti.i32, pairs: ti.template(), listed: ti.template()) -> ti.i32:
        """Rates of eq. (24) for the pairs asked for, then forward-Euler H over the time since
        they last ran, the exterior condition (with the mould's pairs), T and f_s from H,
        freezing and the solidification records (with the melt's). Returns the melt particles
        left with f_s < 1 (counted where the melt's pairs are)."""
        t_now = self.f.clock.t[None]
        dt = t_now - self.f.clock.t_heat[None]
        dt_mould = t_now - self.f.clock.t_heat_mould[None]
        if ti.static(pairs != PAIRS_MOULD):
            self.f.clock.t_heat[None] = t_now
            self.f.tally.liquid_left[None] = 0
        if ti.static(pairs != PAIRS_MELT):
            self.f.clock.t_heat_mould[None] = t_now
        for i in range(n):
            kind = self.f.props.kind[i]
            if self._takes_part(i, kind, pairs):
                m = self.f.props.material[i]
                wall_i = 1 if kind == WALL else 0
                acc = self.heat_acc_t(dH=0.0, dH_mould=0.0, grad=ti.Vector.zero(ti.f32, self.dim),
                                      solid=0, T=self.f.state.T[i], k=self.f.work.k[i],
                                      wall=wall_i, colour=0.0,
                                      cgrad=ti.Vector.zero(ti.f32, self.dim))
                if ti.static(listed):
                    self._for_each_listed(i, self._heat_task, acc)
                elif ti.static(pairs == PAIRS_MOULD):
                    self.grid.for_each_mould_neighbour(i, self.max_support, self._heat_task, acc)
                elif ti.static(pairs == PAIRS_MELT):
                    if wall_i == 1:
                        self.grid.for_each_melt_neighbour(i, self.max_support, self._heat_task,
                                                          acc)
                    else:
                        self.grid.for_each_neighbour(i, self.max_support, self._heat_task, acc)
                else:
                    self.grid.for_each_neighbour(i, self.max_support, self._heat_task, acc)
                rho_th = self.f.state.rho[i]
                if wall_i == 1:
                    rho_th = self.f.mat.rho_th[m]
                self.f.work.dH[i] = acc.dH / rho_th
                self.f.work.dH_mould[i] = acc.dH_mould / rho_th
                if ti.static(self.sw.surface_loss and pairs != PAIRS_MOULD):
                    if kind == FLUID or kind == FROZEN:
                        loss = self.free_surface_loss(i, m, acc,
                                                      self.f.props.mass[i] / self.f.state.rho[i])
                        self.f.work.dH[i] += loss
                        ti.atomic_add(self.f.tally.e_surface[None],
                                      ti.cast(self.f.props.mass[i], ti.f64) * dt * loss)
                if ti.static(pairs != PAIRS_MOULD):
                    self.f.work.gradT[i] = acc.grad
                    self.f.work.solid_nbrs[i] = acc.solid
        for i in range(n):
            kind = self.f.props.kind[i]
            if self._takes_part(i, kind, pairs):
                m = self.f.props.material[i]
                dH = self.f.work.dH[i]
                H = self.f.state.H[i] + dt * dH + dt_mould * self.f.work.dH_mould[i]
                if ti.static(self.sw.exterior_mode != 0 and pairs != PAIRS_MELT):
                    if kind == WALL and self.f.props.exposed[i] > 0:
                        H = self.exterior_flux(i, m, H, dt_mould)
                self.set_phase(i, m, H)
                if kind != WALL:
                    fs = self.f.state.fs[i]
                    if fs < 1.0:
                        ti.atomic_add(self.f.tally.liquid_left[None], 1)
                    if ti.static(self.sw.solidifying):
                        if kind == FLUID and fs >= self.f.mat.fs_crit[m] and \
                                self.f.work.solid_nbrs[i] > 0:
                            self.freeze(i, t_now)
                        if self.f.record.t_solid[i] < 0.0 and fs >= 1.0:
                            self.f.record.t_solid[i] = ti.cast(t_now, ti.f32)
                            self.f.record.gradient[i] = self.f.work.gradT[i].norm()
                            self.f.record.cooling_rate[i] = ti.max(
                                -dH / ti.cast(self.f.mat.cs[m], ti.f32), 0.0)
        return self.f.tally.liquid_left[None]

    @ti.kernel
    def refresh_conductivity(self, n: ti.i32):
        """k of every particle from its own H, after a reorder: `work` is not sorted, so each
        slot's k would otherwise be the particle's that sat there before until its next pass;
        walls that never conduct (no [mould] material) then held some melt particle's k and
        melt leaked heat into them (enthalpy off by 3e-4 in 10 steps), and mould far from the
        melt, conducting only every mould_passes-th pass, used a neighbour's."""
        for i in range(n):
            m = self.f.props.material[i]
            if ti.static(self.sw.law_nodes):
                _, _, cond = self.state_on_nodes(self.f.state.H[i], m)
                self.f.work.k[i] = cond
            else:
                self.f.work.k[i] = self.conductivity_of(self.f.state.fs[i], m)

    def update_phase(self, n: int):
        """T, f_s and k from H (at set-up)."""
        self.liquid_left = self._update_phase(n)

    @ti.kernel
    def _update_phase(self, n: ti.i32) -> ti.i32:
        self.f.tally.liquid_left[None] = 0
        for i in range(n):
            self.set_phase(i, self.f.props.material[i], self.f.state.H[i])
            kind = self.f.props.kind[i]
            if kind != WALL and kind < VENTED and self.f.state.fs[i] < 1.0:
                ti.atomic_add(self.f.tally.liquid_left[None], 1)
        return self.f.tally.liquid_left[None]

    @ti.kernel
    def heat_time(self, t_target: ti.f64) -> ti.f64:
        """The heat-only stage's time step: the diffusion limit. Returns the new time."""
        dt = ti.cast(self.dt_heat, ti.f64)
        remaining = t_target - self.f.clock.t[None]
        if remaining < dt:
            dt = remaining
        self.f.clock.dt[None] = dt
        self.f.clock.t[None] += dt
        return self.f.clock.t[None]
