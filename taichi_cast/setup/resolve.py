"""Every number derived from a case before anything is allocated: spacing, smoothing length,
support and cell size, sound speed (eq. 22's c >= 10 v), wall layers, the Cleary coefficient
xi of eq. (17), eta^2, the repulsion strength, the interface constant of the contact
resistance, and the particle counts and memory a case will need (estimate)."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from ..case import Case
from ..case.models import INTERFACE_TABLES
from ..errors import CaseError, ResourceError
from ..memory import bytes_per_particle, neighbour_grid_bytes
from ..case.materials import (PhaseLaw, TableError, TableLaw, default_interface_htc,
                              material_law)
from ..sph_kernel import SUPPORT_FACTOR, dwdr_numpy, w_numpy
from . import lattice
from .inflow import plan_inlet

XI_3D = 4.963          # Cleary's viscosity scaling coefficient, eq. (17)
VARIABLE_H_CAP = 1.2   # variable h is capped at 1.2 h0; the grid is sized for that support
MAX_CELLS = 200_000_000
GAMMA = 7.0            # Tait exponent for liquid metal and water, eq. (21)
KD_PACKING = 0.64      # Krieger-Dougherty maximum packing fraction
KD_EXPONENT = 2.5 * KD_PACKING
# the solid fraction at which the suspension viscosity stops rising: just short of the packing,
# where the law is infinite; a critical_solid_fraction above it (0.64 - 1 are valid: a melt
# that stays mobile until nearly solid) flows with the viscosity of this fraction, 1585 mu_l
KD_FS_CAP = 0.99 * KD_PACKING
HEAT_EVERY_MAX = 10    # conduction pass at least every 10 flow steps
# mould-mould conduction at least every 5 conduction passes in the flow stage (solver/thermal.py):
# in 5 passes of a pour (50 flow steps, 1 ms in gravity_plate) heat diffuses 0.08 mm into an H13
# die, a twenty-fifth of a spacing. Measured (2D, 1 mm, A356 at 700 C on H13 at 20 C in perfect
# contact, 0.1 s, then a pass over every pair): against every pass, the die's hottest particle
# 1.2 K cooler of a 292 K rise every 5 passes, 2.5 K every 10 (the melt's mean 0.02 / 0.03 K of a
# 54 K drop); a melt freezing on a plate (tests/test_thermal.py) stops at 86 mm every 1, 2 and 5
# passes, at 67 mm every 10
MOULD_PASSES_MAX = 5
TOUCH_RADIUS = 1.5     # in dx: a melt particle this close to solid is attached to it


def _available_memory() -> int:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


@dataclass
class MaterialTable:
    """Per material index (the fluid materials in order of first appearance, then the walls),
    the values the kernels read: reference density, physical viscosity, the artificial
    viscosity's equivalent, the Tait constant B of eq. (22), the H(T) law of eq. (23), the
    density that carries a particle's heat and the critical solid fraction."""
    names: list
    rho0: np.ndarray
    mu: np.ndarray
    mu_art: np.ndarray
    B: np.ndarray
    laws: list
    rho_th: np.ndarray
    fs_crit: np.ndarray
    emissivity: np.ndarray = None     # of a melt's free surface (thermal.free_surface_loss)
    # each melt's surface tension, N/m, with sph.surface_tension (zero without, and for walls)
    sigma: np.ndarray = None


@dataclass
class Resolved:
    """Every number derived from the case (written into case.resolved.toml and run.json)."""
    dx: float
    h0: float
    support: float
    cell_size: float
    sound_speed: float
    max_expected_speed: float
    wall_layers: int
    gravity: list
    xi: float
    eta2: float
    repulsion_D: float
    thermal_active: bool = False
    warnings: list = field(default_factory=list)
    # from the materials (resolve_materials)
    materials: MaterialTable | None = None
    mould_thermal: bool = False        # the mould conducts heat (a [mould] with a material)
    law_nodes: bool = False            # H(T) laws as node tables (thermal.properties = 'tables')
    surface_loss: bool = False         # melt free surfaces lose heat (thermal.free_surface_loss)
    surface_kappa: float = 1.0         # V |grad c| of a flat face's top row, per dx^(d-1)
    solidifying: bool = False          # some melt can freeze
    kd_factor_max: float = 1.0         # largest Krieger-Dougherty viscosity factor
    uniform_mu: bool = True            # one viscosity everywhere: eq. (17) needs no mean
    dt_cfl_c: float = 0.0              # cfl h0: the CFL limit is dt_cfl_c / (c + |v|max)
    dt_visc: float = 1e30              # viscous limit 0.125 h^2 / nu_max (Morris et al. 1997)
    dt_heat: float = 1e30              # diffusion limit of every material
    heat_every: int = 1                # flow steps per conduction pass
    mould_passes: int = 1              # conduction passes per mould-mould pass (flow stage)
    interface_C: float = 0.0           # C of the contact resistance (interface_constant)
    interface_htc: float = 0.0         # metal/mould h_c, W/m^2/K (0: perfect contact)
    interface_htc_source: str = ""     # given, or the default's source
    interface_points: tuple = None     # ((T, h), ...) where interface_htc is a table h(T)
    # the kernels' other constants
    repulsion_r0: float = 0.0          # Monaghan (1994) wall repulsion range, 0.9 dx
    delta: float = 0.0                 # delta-SPH coefficient (sph.density_diffusion)
    delta_hc: float = 0.0              # delta h c of the density diffusion term
    touch_r2: float = 0.0              # (1.5 dx)^2: melt this close to solid touches it
    particle_volume: float = 0.0       # dx^d, a mould particle's volume
    sps_coefficient: float = 0.0       # (C_s dx)^2 of the Smagorinsky eddy viscosity (0: off)
    nu_max: float = 0.0                # largest kinematic viscosity without the eddy part
    reinit_every: int = 0              # flow steps between density re-initialisations (0 off)
    lattice_sum: float = 1.0           # dx^d sum_k W(|k| dx, h0): eq. (18) on the lattice / rho0
    surface_tension: bool = False      # sph.surface_tension: the continuum surface force
    dt_capillary: float = 1e30         # capillary-wave limit 0.25 sqrt(rho h^3 / (2 pi sigma))
    # the melt's contact angle on the mould, degrees (its material's contact_angle, with
    # sph.surface_tension): the contact line force; None: walls not wetted (capillary.py)
    contact_angle: float | None = None
    # the case's own numbers that the solvers and the read-outs use (resolve_case_numbers), so
    # that a solver is built from resolved numbers and fields only, never from the case
    domain_lower: tuple = ()           # the domain box (an STL mould's: its sampled lattice), m
    domain_upper: tuple = ()
    cfl: float = 0.0                   # sph.cfl
    box_walls: bool = False            # domain.walls = "box"
    outlet_names: tuple = ()           # outlet k's name (outletK where it has none)
    outlet_lower: tuple = ()           # outlet k's box, m
    outlet_upper: tuple = ()
    fill_threshold: float = 1.0        # process.fill_threshold
    cold_shut_margin: float = 0.0      # defects.cold_shut_margin, K
    inlet_temperature: float = 0.0     # the poured melt's temperature, deg C
    inlet_area: float = 0.0            # the inlet's nominal area, m^2 (m in 2D)
    exterior_temperature: float = 20.0  # the mould's outer faces: the surroundings, deg C
    exterior_htc: float = 0.0          # their heat-transfer coefficient, W/m^2/K
    ambient_temperature: float = 20.0  # the air over the melt's free surface, deg C
    free_surface_htc: float = 0.0      # its convection coefficient, W/m^2/K


def _box_corners(lower, upper) -> np.ndarray:
    """The 2^d corners of an axis-aligned box, one per row."""
    grids = np.meshgrid(*[[a, b] for a, b in zip(lower, upper)], indexing="ij")
    return np.stack([g.ravel() for g in grids], axis=1)


def lattice_kernel_sum(dim: int, ratio: float) -> float:
    """sum_k W(|k| dx, h) dx^d over the particle lattice, h = ratio dx: what eq. (18) gives, over
    rho0, for a particle inside a lattice at rest (0.9999 in 2D, 0.9973 in 3D at h = 1.3 dx);
    the re-initialised density divides by it, so that the lattice is exactly at rest."""
    reach = int(math.ceil(SUPPORT_FACTOR * ratio))
    k = np.arange(-reach, reach + 1, dtype=np.float64)
    grids = np.meshgrid(*([k] * dim), indexing="ij")
    r = np.sqrt(sum(g ** 2 for g in grids)).ravel()
    return float(w_numpy(r, ratio, dim).sum())


def resolve(case: Case) -> Resolved:
    dim = case.dim
    dx = case.sph.spacing
    h0 = case.sph.smoothing_ratio * dx
    support = SUPPORT_FACTOR * h0
    cell = support * (VARIABLE_H_CAP if case.sph.variable_h else 1.0)
    g = case.gravity_vector()
    gmag = float(np.linalg.norm(g))
    # the deepest liquid measured along gravity, from the domain's lowest point in that direction
    v_in = inlet_speed(case)
    if gmag > 0:
        gdir = np.asarray(g) / gmag
        bottom = float(np.max(_box_corners(case.domain.lower, case.domain.upper) @ gdir))
        tops = [float(np.min(_box_corners(blk.lower, blk.upper) @ gdir)) for blk in case.fluid]
        if case.inlet is not None:
            tops.append(float(np.asarray(case.inlet.centre) @ gdir))
        height = max(bottom - min(tops), 0.0)
    else:
        height = 0.0
    # the fastest the melt gets: falling from its highest point, plus the inlet speed
    v_expected = case.sph.max_expected_speed or math.sqrt(v_in ** 2 + 2.0 * gmag * height)
    v_init = max((float(np.linalg.norm(b.velocity)) for b in case.fluid if b.velocity), default=0.0)
    v_expected = max(v_expected, v_init, v_in, 1e-3)
    if case.sph.surface_tension:
        # a capillary wave at the particle scale, sqrt(sigma / (rho h)), sets the speed of a
        # droplet with no fall to drive it
        v_expected = max([v_expected] + [math.sqrt(m.surface_tension / (m.density * h0))
                                         for m in case.fluid_materials()])
    c = case.sph.sound_speed or 10.0 * v_expected
    layers = case.domain.wall_layers or default_wall_layers(case)
    xi = XI_3D if dim == 3 else float(dim + 2)
    temps = {case.block_temperature(b) for b in case.fluid}
    thermal_mould = case.mould is not None and case.mould.material is not None
    if thermal_mould:
        temps.add(case.mould.temperature)
    # heat moves where there is a mould, a difference of temperature or an air the case asks
    # to lose it to (free_surface_loss unset is on wherever heat moves anyway: a water dam
    # break does not start computing heat)
    thermal_active = case.thermal.enabled and (thermal_mould or len(temps) > 1
                                               or case.thermal.free_surface_loss is True)
    warnings = []
    if c < 10.0 * v_expected * (1 - 1e-9):
        what = ("the shot's fastest gate speed" if case.inlet is not None and case.inlet.shot
                is not None and v_in >= 0.5 * v_expected else "the expected speed")
        c_need = 10.0 * v_expected
        dt_now = case.sph.cfl * h0 / (c + v_expected)
        dt_need = case.sph.cfl * h0 / (c_need + v_expected)
        warnings.append(
            f"sph.sound_speed = {c:.3g} m/s is less than 10 x {what} ({v_expected:.3g} m/s): "
            f"the density may vary by more than 1 % (weak compressibility, eq. 22, needs "
            f"c >= 10 v). Raising it to {c_need:.3g} m/s (or leaving it unset) makes the time "
            f"step {dt_now / dt_need:.2g} x shorter ({dt_need:.2g} s instead of {dt_now:.2g} s).")
    delta = float(case.sph.density_diffusion)
    res = Resolved(dx=dx, h0=h0, support=support, cell_size=cell, sound_speed=c,
                   max_expected_speed=v_expected, wall_layers=layers, gravity=g, xi=xi,
                   eta2=0.01 * h0 * h0, repulsion_D=(c / 10.0) ** 2,
                   thermal_active=thermal_active, warnings=warnings,
                   repulsion_r0=0.9 * dx, delta=delta, delta_hc=delta * h0 * c,
                   touch_r2=float((TOUCH_RADIUS * dx) ** 2), particle_volume=float(dx ** dim),
                   sps_coefficient=(float((case.sph.smagorinsky_constant * dx) ** 2)
                                    if case.sph.turbulence == "sps" else 0.0),
                   reinit_every=(int(case.sph.density_reinit_every)
                                 if case.sph.density == "continuity" else 0),
                   lattice_sum=lattice_kernel_sum(dim, h0 / dx))
    resolve_materials(case, res)
    resolve_case_numbers(case, res)
    return res


def resolve_case_numbers(case: Case, res: Resolved):
    """The case's own numbers that the solvers and read-outs need, copied once into Resolved."""
    res.domain_lower = tuple(float(v) for v in case.domain.lower)
    res.domain_upper = tuple(float(v) for v in case.domain.upper)
    res.box_walls = case.domain.walls == "box"
    res.cfl = float(case.sph.cfl)
    res.outlet_names = tuple(o.name or f"outlet{k}" for k, o in enumerate(case.outlet))
    res.outlet_lower = tuple(tuple(float(v) for v in o.lower) for o in case.outlet)
    res.outlet_upper = tuple(tuple(float(v) for v in o.upper) for o in case.outlet)
    res.fill_threshold = float(case.process.fill_threshold)
    res.cold_shut_margin = float(case.defects.cold_shut_margin)
    if case.inlet is not None:
        res.inlet_temperature = float(case.inlet.temperature)
        res.inlet_area = inlet_area(case)
    if res.mould_thermal:
        res.exterior_temperature = float(case.mould.exterior_temperature)
        res.exterior_htc = float(case.mould.exterior_htc or 0.0)
    res.ambient_temperature = float(case.thermal.ambient_temperature)
    res.free_surface_htc = float(case.thermal.free_surface_htc)


def resolve_materials(case: Case, res: Resolved):
    """The per-material table and what follows from it: the H(T) laws, the time-step limits
    (viscous, with the largest viscosity solidification can give; diffusion) and the conduction
    cadence."""
    mats = case.fluid_materials()
    mould = case.mould if case.mould is not None and case.mould.material is not None else None
    res.mould_thermal = bool(res.thermal_active and mould is not None)
    tables = case.thermal.properties == "tables"

    def law_of(m, as_mould=False):
        try:
            return material_law(m, tables, as_mould=as_mould)
        except TableError as err:
            raise CaseError(f"materials.{m.name}: {err}") from None
    laws: list = [law_of(m) for m in mats]
    rho_th = [m.density for m in mats]
    if mould is not None:
        mmat = case.material(mould.material)
        laws.append(law_of(mmat, as_mould=True))
        rho_th.append(mmat.density)
    else:
        # no [mould]: adiabatic walls, k = 0 makes every pair conductance with them vanish
        laws.append(PhaseLaw(1000.0, 1000.0, 1000.0, 0.0, 0.0, 1e6, 1e6, 0.0))
        rho_th.append(1.0)
    rho_th = np.array(rho_th)
    # the solver takes every law as nodes where any is tabulated (thermal.py, `nodes`)
    res.law_nodes = any(isinstance(law, TableLaw) for law in laws)
    fs_crit = np.array([m.critical_solid_fraction for m in mats] + [1.0])
    res.solidifying = res.thermal_active and any(m.solidifies for m in mats)
    fs_cap = float(np.max(fs_crit[:-1]))
    res.kd_factor_max = (1.0 - min(fs_cap, KD_FS_CAP) / KD_PACKING) ** (-KD_EXPONENT)
    h2 = res.h0 ** 2
    limits = [rho_th[k] * law.c_min * h2 / law.k_max for k, law in enumerate(laws) if law.k_max > 0]
    res.dt_heat = (case.thermal.diffusion_number * min(limits)
                   if (res.thermal_active and limits) else 1e30)
    res.interface_C = interface_constant(case.dim, res.dx, res.h0)
    if mould is not None:
        if case.mould.interface_htc in INTERFACE_TABLES:
            T, h = interface_table(case.mould.interface_htc)
            res.interface_points = tuple(zip(map(float, T), map(float, h)))
        res.interface_htc, res.interface_htc_source = _interface_htc(case, mats[0],
                                                                     res.interface_points)
    # mechanical properties per material: walls take the (first) liquid's rho0 so that the
    # dynamic boundary pressure balances it (Crespo et al. 2007)
    rho0 = np.array([m.density for m in mats] + [mats[0].density])
    mu = np.array([m.viscosity for m in mats] + [mats[0].viscosity])
    alpha = case.sph.artificial_viscosity
    mu_art = np.array([r * alpha * res.h0 * res.sound_speed / (2.0 * res.xi) for r in rho0])
    # the viscous limit with the largest viscosity solidification can give (eq. 17 term)
    mu_top = mu * (res.kd_factor_max if res.thermal_active else 1.0)
    nu_max = float(np.max((mu_top + mu_art) / rho0))
    # the eddy viscosity varies from particle to particle: the harmonic mean is needed
    res.uniform_mu = bool(np.all(mu == mu[0]) and np.all(mu_art == mu_art[0])
                          and not res.solidifying and res.sps_coefficient == 0.0)
    res.nu_max = nu_max
    # the eddy viscosity's share of the viscous limit is added per step (flow.time_step)
    res.dt_visc = 0.125 * res.h0 ** 2 / nu_max if nu_max > 0 else 1e30
    res.dt_cfl_c = case.sph.cfl * res.h0
    dt_flow_max = min(res.dt_cfl_c / res.sound_speed, res.dt_visc)
    res.heat_every = max(1, min(HEAT_EVERY_MAX, int(res.dt_heat // dt_flow_max)))
    if res.mould_thermal and laws[-1].k_max > 0:
        # the mould's pairs among themselves on the mould's own diffusion limit (thermal.py)
        dt_mould = case.thermal.diffusion_number * rho_th[-1] * laws[-1].c_min * h2 / laws[-1].k_max
        res.mould_passes = max(1, min(MOULD_PASSES_MAX,
                                      int(dt_mould // (res.heat_every * dt_flow_max))))
    res.materials = MaterialTable(
        names=[m.name for m in mats] + ["wall"], rho0=rho0, mu=mu, mu_art=mu_art,
        B=res.sound_speed ** 2 * rho0 / GAMMA, laws=laws, rho_th=rho_th,            # eq. (22)
        fs_crit=fs_crit, emissivity=np.array([m.emissivity for m in mats] + [0.0]))
    resolve_surface_tension(case, res, mats)
    res.surface_loss = bool(res.thermal_active and case.thermal.free_surface_loss is not False)
    # (the free-surface loss and the surface force measure a face by it)
    res.surface_kappa = free_surface_factor(case.dim, res.h0 / res.dx)


def resolve_surface_tension(case: Case, res: Resolved, mats):
    """sph.surface_tension: each melt's sigma and the capillary time-step limit (docs/model.md,
    'Surface tension'), or zeros."""
    res.materials.sigma = np.zeros(len(mats) + 1)
    res.surface_tension = bool(case.sph.surface_tension)
    if not res.surface_tension:
        return
    sigma = np.array([m.surface_tension for m in mats])
    for m, value in zip(mats, sigma):
        if not value > 0.0:
            raise CaseError(f"materials.{m.name} has no surface_tension, and "
                            f"sph.surface_tension = true needs it: give materials.{m.name}."
                            f"surface_tension in N/m (A356 0.87, steel about 1.6, water 0.0728), "
                            f"or set sph.surface_tension = false")
    res.materials.sigma[:-1] = sigma
    res.dt_capillary = 0.25 * math.sqrt(float(np.min(res.materials.rho0[:-1])) * res.h0 ** 3
                                        / (2.0 * math.pi * float(np.max(sigma))))
    if case.mould is not None and case.mould.material is not None:
        angle = case.material(case.mould.material).contact_angle
        res.contact_angle = None if angle is None else float(angle)


SURFACE_COLOUR = 0.95   # melt whose colour sum (neighbour volumes x W, walls included) is below
                        # this is on a free surface: a flat face's top row has 0.76, the row
                        # under it 0.99+ at h = 1.3 dx


def free_surface_factor(dim: int, h_over_dx: float) -> float:
    """The colour gradient's surface measure on the particles: V_i |grad c_i| summed over a flat
    free face's top row is this fraction of the face's area (0.45 at h = 1.3 dx, in 2D and 3D):
    the colour falls from 1 to 0 across the face, and the particles sample only its inner half.
    The solver divides by it, so that a particle's share of the free surface is
    V_i |grad c_i| / kappa (orientation-free, unlike counting surface particles). Computed on a
    half-space lattice with eq. (7)'s kernel, as the solver sums it."""
    h = float(h_over_dx)
    n = int(math.ceil(2 * h)) + 1
    g = np.arange(-n, n + 1, dtype=float)
    lateral = np.stack(np.meshgrid(*([g] * (dim - 1)), indexing="ij"), -1).reshape(-1, dim - 1)
    depth = -np.arange(0, 2 * n + 1, dtype=float)                   # rows 0, -1, -2, ...
    pts = np.concatenate([np.column_stack([lateral, np.full(len(lateral), z)]) for z in depth])
    r = np.linalg.norm(pts, axis=1)                 # from the top row's particle at the origin
    ok = r > 0
    grad_normal = np.sum(-pts[ok, -1] / r[ok] * dwdr_numpy(r[ok], h, dim))
    return abs(float(grad_normal))


def inlet_speed(case: Case) -> float:
    """Speed through the inlet, m/s (0 without an inlet); a mass flow rate is turned into a speed
    with the inlet's lattice area in `Inlet` (this is the nominal value for the time step)."""
    inl = case.inlet
    if inl is None:
        return 0.0
    if inl.velocity is not None:
        return float(inl.velocity)
    if inl.head is not None:
        return math.sqrt(2.0 * float(np.linalg.norm(case.gravity_vector())) * inl.head)
    if inl.shot is not None:
        # the fastest gate speed of the profile (nominal gate area)
        return inl.shot.max_plunger_speed * inl.shot.plunger_area(case.dim) / inlet_area(case)
    rho0 = case.material(inl.material).density
    return float(inl.mass_flow_rate / (rho0 * inlet_area(case)))


def inlet_area(case: Case) -> float:
    inl = case.inlet
    if case.dim == 2:
        return 2.0 * inl.radius if inl.shape == "disc" else float(inl.size[0])
    return math.pi * inl.radius ** 2 if inl.shape == "disc" else float(np.prod(inl.size))


def default_wall_layers(case: Case) -> int:
    """Wall layers that cover the kernel support (of the largest variable h)."""
    ratio = SUPPORT_FACTOR * case.sph.smoothing_ratio * (VARIABLE_H_CAP if case.sph.variable_h
                                                         else 1.0)
    return int(math.ceil(ratio - 1e-9))


def prepare(case: Case, use_cache: bool = True, log=None):
    """(case, sampled mould or None): with an STL mould, the mould is sampled onto the lattice
    and the case's domain becomes the sampled lattice box, without box walls."""
    m = case.mould
    if m is None or m.stl is None:
        return case, None
    from pathlib import Path

    from . import mould as mould_mod
    dx = case.sph.spacing
    layers = m.layers(dx, (case.domain.wall_layers if case.domain and case.domain.wall_layers
                           else default_wall_layers(case)))
    sampled = mould_mod.sample(m, Path.cwd(), case.dim, dx, layers, use_cache=use_cache, log=log)
    if log and not sampled.cached:
        log(f"mould: sampled {Path(m.stl).name} in {sampled.seconds:.2f} s: "
            f"{int(sampled.cavity.sum()):,} cavity and {int(sampled.wall.sum()):,} mould points")
    from ..case import Domain
    dom = Domain(lower=[float(v) for v in sampled.origin],
                 upper=[float(v) for v in sampled.upper], walls="none", wall_layers=layers)
    derived = case.model_copy(update={"domain": dom})
    for k, blk in enumerate(case.fluid):
        lo, hi = np.asarray(blk.lower), np.asarray(blk.upper)
        pts = lattice.block_lattice_indices(dom.lower, dom.upper, dx, blk.lower, blk.upper)
        if len(pts) == 0 or not sampled.cavity[tuple(pts.T)].any():
            raise mould_mod.MouldError(
                f"fluid[{k}] [{lo.tolist()} .. {hi.tolist()}] holds no point of the cavity of "
                f"{Path(m.stl).name} (sampled box {np.round(sampled.origin, 4).tolist()} .. "
                f"{np.round(sampled.upper, 4).tolist()} m): place the block inside the casting.")
    return derived, sampled


def _interface_htc(case: Case, melt, points=None) -> tuple[float, str]:
    """The metal/mould coefficient: as given, "perfect" (0 here), a table's value at the melt's
    liquidus (`points`, the table's (T, h) read by the caller), or the default for the mould
    material (a [materials] entry takes its base preset's) and the first melt."""
    given = case.mould.interface_htc
    if given == "perfect":
        return 0.0, "perfect contact (mould.interface_htc = \"perfect\")"
    if points is not None:                     # a table h(T): its value at the liquidus here
        T, h = np.array(points).T
        at = melt.liquidus if melt.liquidus is not None else float(T[0])
        return float(np.interp(at, T, h)), (f"wwarriner {given}.txt, h(T of the melt) from "
                                            f"{h.min():g} to {h.max():g} W/m^2/K; "
                                            f"{np.interp(at, T, h):g} at the liquidus")
    if given is not None:
        return float(given), "mould.interface_htc"
    name = case.mould.material
    spec = case.materials.get(name) if case.materials else None
    preset = spec.base if spec is not None else name
    h, why = default_interface_htc(preset, melt)
    return (0.0 if h is None else h), why


def interface_table(name: str) -> tuple[np.ndarray, np.ndarray]:
    """(T deg C, h W/m^2/K) of a bundled interface table (mould.interface_htc = its name)."""
    from ..case.materials import read_table
    return read_table(name, columns=("h",))["h"]


def interface_constant(dim: int, dx: float, h: float) -> float:
    """C of the interfacial resistance (module docstring): 2 sum over lattice offsets across a
    lattice plane of o_n dx^(d+1) |W'(r)|."""
    m = int(math.ceil(SUPPORT_FACTOR * h / dx)) + 1
    axes = np.meshgrid(*[np.arange(-m, m + 1)] * dim, indexing="ij")
    o = np.stack([a.ravel() for a in axes], axis=1).astype(float)
    o = o[o[:, -1] > 0]
    r = np.linalg.norm(o, axis=1) * dx
    return float(2.0 * np.sum(o[:, -1] * dx ** (dim + 1) * np.abs(dwdr_numpy(r, h, dim))))


def estimate(case: Case, sampled=None) -> dict:
    """Particle counts and memory, computed without allocating anything."""
    if case.domain is None:
        case, sampled = prepare(case)
    res = resolve(case)
    lo, hi, dx = case.domain.lower, case.domain.upper, res.dx
    n_fluid = _count_fluid(case)
    n_wall = (lattice.count_box_wall_points(lo, hi, dx, res.wall_layers, case.domain.wall_faces)
              if case.domain.walls == "box" else 0)
    if sampled is not None:
        n_fluid = min(n_fluid, int(sampled.cavity.sum()))
        n_wall = int(sampled.wall.sum())
    if case.inlet is not None:
        cavity = (int(sampled.cavity.sum()) if sampled is not None
                  else int(np.prod(lattice.domain_cells(lo, hi, dx))))
        plan = plan_inlet(case, dx, case.material(case.inlet.material).density, lo,
                          res.wall_layers, max(cavity - n_fluid, 0),
                          float(np.linalg.norm(res.gravity)))
        n_fluid += plan.pool
    margin = res.wall_layers * dx + res.cell_size
    cells = 1
    for a, b in zip(lo, hi):
        cells *= int(math.ceil((b - a + 2 * margin) / res.cell_size))
    mem = ((n_fluid + n_wall) * bytes_per_particle(res.surface_tension)
           + neighbour_grid_bytes(cells, n_fluid + n_wall))
    return {"particles_fluid": n_fluid, "particles_wall": n_wall, "cells": cells,
            "memory_bytes": int(mem)}


def _count_fluid(case: Case) -> int:
    """Lattice points of all fluid blocks; overlapping blocks share points, so this is an upper
    bound, which is what the memory check needs."""
    lo, hi, dx = case.domain.lower, case.domain.upper, case.sph.spacing
    return sum(lattice.count_block_points(lo, hi, dx, b.lower, b.upper) for b in case.fluid)


def check_resources(case: Case, res: Resolved):
    """Refuse a case that would not fit in memory or in the neighbour grid, naming the spacing
    that would."""
    est = estimate(case)
    avail = _available_memory()
    if est["memory_bytes"] > 0.8 * avail:
        n = est["particles_fluid"] + est["particles_wall"]
        factor = (est["memory_bytes"] / (0.5 * avail)) ** (1.0 / case.dim)
        raise ResourceError(
            f"{n:,} particles would need about {est['memory_bytes'] / 2**30:.1f} GiB, more than "
            f"the {avail / 2**30:.1f} GiB available: raise sph.spacing to at least "
            f"{res.dx * factor:.3g} m (now {res.dx:.3g} m).")
    if est["cells"] > MAX_CELLS:
        raise ResourceError(
            f"the neighbour grid would need {est['cells']:.3g} cells (domain / support radius "
            f"{res.cell_size:.3g} m), more than {MAX_CELLS:.0e}: shrink the domain or raise "
            f"sph.spacing.")


@dataclass(frozen=True)
class Switches:
    """What the kernels specialise on at compile time (ti.static), in one visible record."""
    dim: int
    density_mode: int              # 0 continuity (16), 1 summation (18), 2 Shepard (19)
    variable_h: bool               # eq. (20)
    extrapolated_walls: bool       # Adami et al. (2012) wall pressure, else dynamic boundary
    uniform_mu: bool               # one viscosity: eq. (17) needs no harmonic mean
    thermal_active: bool           # heat is conducted at all
    mould_thermal: bool            # the mould conducts
    solidifying: bool              # melt can freeze (and its viscosity rises)
    law_nodes: bool                # H(T) on node tables (temperature-dependent properties)
    surface_loss: bool             # melt free surfaces lose heat to the ambient
    sps: bool                      # the Smagorinsky eddy viscosity (sph.turbulence = 'sps')
    surface_tension: bool          # the continuum surface force (sph.surface_tension)
    reinit: bool                   # the continuity density re-initialised from the arrangement
    exterior_mode: int             # the mould's outer surface: 0 adiabatic, 1 fixed, 2 convection
    has_inlet: bool
    rim_spill: bool                # an STL opening: melt over the rim beside it has spilled
    top_open: bool                 # melt leaving through the top face has spilled

    @classmethod
    def build(cls, case: Case, res: Resolved, layout) -> "Switches":
        exterior = 0
        if res.mould_thermal:
            exterior = {"adiabatic": 0, "fixed": 1, "convection": 2}[case.mould.exterior]
        return cls(
            dim=case.dim,
            density_mode={"continuity": 0, "summation": 1, "shepard": 2}[case.sph.density],
            variable_h=bool(case.sph.variable_h),
            extrapolated_walls=case.sph.boundary == "extrapolated",
            uniform_mu=res.uniform_mu, thermal_active=res.thermal_active,
            mould_thermal=res.mould_thermal, solidifying=res.solidifying,
            law_nodes=res.law_nodes, surface_loss=res.surface_loss,
            sps=res.sps_coefficient > 0.0, reinit=res.reinit_every > 0,
            surface_tension=res.surface_tension,
            exterior_mode=exterior, has_inlet=layout.inlet is not None,
            rim_spill=layout.spill.rim_spill, top_open=layout.spill.top_open)
