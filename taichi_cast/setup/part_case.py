"""A ready case from a part's STL (`taichi-cast case PART.stl`): spacing, gating, pour and mould
chosen the way a foundry engineer would start, written as a commented case file.

What it decides, in order, and from what:
- the spacing: from a particle budget for the part (dx = (V / N)^(1/3)) or given; sections thinner
  than 3 spacings are named (a morphological opening of the sampled part by a ball 3 spacings
  across removes exactly them);
- the pour: a fill time from a foundry rule (gravity: t = K sqrt(m); die: the NADCA fill-time
  equation) or given, so a mass flow (gravity) or a shot profile (die);
- the gating: where the part's own top opening (the highest lattice layer, as the mould module
  leaves it open) is wide enough for the stream, the inlet pours there; otherwise a pouring basin
  and sprue (gravity) or a biscuit and gate (die) are generated on the highest top section wide
  enough to take them (or at --gate) and fused to the part with manifold3d into a new STL next to
  the case. The user's file is never changed;
- the mould: as thick as the heat penetrates it while the casting solidifies (sqrt(alpha t_s),
  t_s from Chvorinov's rule in sand or from the interface coefficient in a die), at least the
  kernel support; interface coefficient and exterior by material.
Gravity is along -z: the part is poured as it lies in its STL (mould.rotate turns it).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..case.materials import FLUID_PRESETS, PRESETS, default_interface_htc
from ..errors import CaseError
from .mould import LATTICE_OFFSET, UNITS, inside_mask, load_mesh

G = 9.81
DEFAULT_PARTICLES = 8000        # particles in the part: a pour of a few seconds in minutes to
                                # tens of minutes on 2 CPU cores
THROUGHPUT = 3.0e6              # particle-steps/s for the wall-time estimate (measured: 3.5e6 to
                                # 4.1e6 pouring coffee_cup and bearing_block on 2 CPU cores)
# gravity pouring time t = K sqrt(m): the textbook rule for castings poured vertically
# (t = K sqrt(W), W the poured mass in kg, K = 1.8 s/kg^0.5 for thin-walled shell-moulded
# castings up to 450 kg; e.g. P.N. Rao, Manufacturing Technology, gating design). A rule of
# thumb, not a law: --fill-time overrides it.
POUR_K = 1.8
# the NADCA fill-time equation for die casting: t = K T (T_i - T_f + S Z) / (T_f - T_d), with K
# 0.0346 s/mm for an H13 die, T the typical wall thickness (mm), S the solid fraction the melt
# may reach at the end of the fill (%, 25 for thin-walled aluminium), Z 4.8 degC/% for aluminium.
NADCA_K, NADCA_S, NADCA_Z = 0.0346, 25.0, 4.8
CAMPBELL_SPEED = 0.5            # m/s, critical ingate speed for aluminium (Campbell, Castings)
SPRUE_DISCHARGE = 0.6           # discharge coefficient of a short sprue; sized with margin so
                                # the SPH flow (wall friction, a few particles across) keeps up
MIN_CHANNEL_CELLS = 4           # a channel narrower than 4 spacings hardly flows in SPH
WALL_GAP_CELLS = 1.5            # the melt keeps about half a spacing off each wall (repulsion at
                                # 0.9 dx): channels get 1.5 spacings more than the flow needs
SHOT_SLOW, SHOT_FAST_PLUNGER = 0.3, 3.0    # m/s: slow phase; the plunger speed sizing the sleeve
GATE_SPEED = 30.0               # m/s, a die's gate speed target (industrial 20-60 m/s)
PROCESSES = ("gravity", "die")
MOULDS = ("silica_sand", "h13_steel")


@dataclass
class PartOptions:
    stl: str
    out: str
    units: str = "mm"
    process: str = "gravity"
    melt: str = "a356"
    pour_temperature: float | None = None
    mould: str | None = None
    mould_temperature: float | None = None
    particles: int | None = None
    spacing: float | None = None
    gate: tuple | None = None            # (x, y, z) m: where the gating lands on the part
    fill_time: float | None = None
    gating: str = "auto"                 # auto | generated | part
    command: str | None = None           # the command line, written into the case's header


@dataclass
class PartCase:
    """What `make_case` decided: the facts printed (and --json), the case text and the STL."""
    facts: dict
    case_text: str
    casting_stl: Path | None = None      # the fused part + gating, when one was generated


# ------------------------------------------------------------------ the part on the lattice
def _lattice(mesh, dx: float, margin_cells: int = 2):
    lo, hi = mesh.bounds
    origin = lo - margin_cells * dx + LATTICE_OFFSET * dx
    shape = np.ceil((hi + margin_cells * dx - origin) / dx).astype(int)
    if int(np.prod(shape)) > 200_000_000:
        raise CaseError(f"the part at spacing {dx:.3g} m needs a lattice of {np.prod(shape):.3g} "
                        f"points: give a larger --spacing or fewer --particles")
    return inside_mask(mesh.vertices, mesh.faces, origin, shape, dx), origin


def thin_sections(cavity: np.ndarray, origin, dx: float) -> dict:
    """The cavity cells in sections thinner than 3 spacings: those a ball 3 spacings across
    (offsets up to 1.5 dx) cannot reach while staying inside (a morphological opening)."""
    from scipy import ndimage
    r = np.arange(-1, 2)
    ball = (sum(g ** 2 for g in np.meshgrid(r, r, r, indexing="ij")) <= 2.25)
    thin = cavity & ~ndimage.binary_opening(cavity, structure=ball)
    n = int(thin.sum())
    depth_all = ndimage.distance_transform_edt(cavity)
    out = {"cells": n, "fraction": n / max(int(cavity.sum()), 1),
           "max_inscribed_m": float(depth_all.max()) * dx}
    if n:
        pts = origin + (np.argwhere(thin) + 0.5) * dx
        out["bbox_m"] = [pts.min(axis=0).tolist(), pts.max(axis=0).tolist()]
        depth = depth_all[thin]
        out["typical_thickness_m"] = float(2.0 * np.median(depth) * dx)
    return out


def _top_heights(cavity: np.ndarray) -> np.ndarray:
    """Per (x, y) column, the index of its highest cavity cell (-1 where none)."""
    nz = cavity.shape[2]
    has = cavity.any(axis=2)
    top = nz - 1 - np.argmax(cavity[:, :, ::-1], axis=2)
    return np.where(has, top, -1)


def _disc(radius_cells: float) -> np.ndarray:
    r = int(math.ceil(radius_cells))
    a = np.arange(-r, r + 1)
    return (a[:, None] ** 2 + a[None, :] ** 2) <= radius_cells ** 2 + 1e-9


def part_opening(cavity: np.ndarray, origin, dx: float):
    """The part's own opening: the cavity cells of its highest layer (what the mould module leaves
    open). Returns (centre xy m, inscribed radius m, top surface z m, area m^2) of its widest
    piece."""
    from scipy import ndimage
    top = _top_heights(cavity)
    k = int(top.max())
    layer = cavity[:, :, k]
    inner = ndimage.distance_transform_edt(np.pad(layer, 1))[1:-1, 1:-1]
    i, j = np.unravel_index(int(np.argmax(inner)), inner.shape)
    centre = origin[:2] + (np.array([i, j]) + 0.5) * dx
    return centre, float(inner[i, j]) * dx, float(origin[2] + (k + 1) * dx), float(layer.sum()) * dx ** 2


def landing(cavity: np.ndarray, origin, dx: float, radius: float, gate_xy=None):
    """Where a vertical channel of this radius comes down onto the part: the column whose
    neighbourhood (the channel's footprint) is all part near the top, highest first. Returns
    (centre xy m, z of the lowest top under the footprint m, z of the highest m) or None."""
    from scipy import ndimage
    top = _top_heights(cavity).astype(float)
    disc = _disc(radius / dx)
    filled = np.where(top >= 0, top, -1e9)
    lowest = ndimage.minimum_filter(filled, footprint=disc, mode="constant", cval=-1e9)
    highest = ndimage.maximum_filter(filled, footprint=disc, mode="constant", cval=-1e9)
    # a flat enough landing: the footprint's tops within its diameter (slopes up to 45 deg), the
    # channel reaching into the part by one spacing and the part at least two spacings deep there
    depth = ndimage.distance_transform_edt(cavity)
    col_depth = depth.max(axis=2)
    ok = (lowest > -1e8) & (highest - lowest <= max(2.0, 2 * radius / dx)) & (col_depth >= 1.0)
    if gate_xy is not None:
        ij = np.floor((np.asarray(gate_xy[:2]) - origin[:2]) / dx).astype(int)
        if np.any(ij < 0) or np.any(ij >= top.shape) or top[tuple(ij)] < 0:
            return None
        if not ok[tuple(ij)]:
            return None
        i, j = ij
    else:
        if not ok.any():
            return None
        # highest landing; among equals the thickest column, then the one nearest the centroid
        cand = np.argwhere(ok & (lowest == lowest[ok].max()))
        cen = np.argwhere(cavity).mean(axis=0)[:2]
        score = [(-col_depth[tuple(c)], float(np.sum((c - cen) ** 2))) for c in cand]
        i, j = cand[min(range(len(cand)), key=lambda q: score[q])]
    xy = origin[:2] + (np.array([i, j]) + 0.5) * dx
    z_low = origin[2] + (lowest[i, j] + 0.5) * dx
    z_high = origin[2] + (highest[i, j] + 1.0) * dx
    return xy, float(z_low), float(z_high)


# ------------------------------------------------------------------ physics estimates
def freezing_time(melt, mould_mat, mould_name: str, modulus: float, T_pour: float,
                  T_mould: float, htc: float | None) -> tuple[float, str]:
    """Time for a section of modulus V/A (m) to solidify, s, and the rule used: in sand,
    Chvorinov's rule with its constant from the properties (t = pi/4 (rho L' / (T_m - T_0))^2
    M^2 / (k rho c)_mould, L' the latent heat plus the superheat); in a metal die the interface
    resistance controls (t = rho L' M / (h (T_m - T_0)))."""
    L_eff = melt.latent_heat + melt.specific_heat * max(T_pour - melt.liquidus, 0.0)
    dT = max(melt.liquidus - T_mould, 1.0)
    if mould_name == "silica_sand" or not htc:
        kpc = mould_mat.conductivity * mould_mat.density * mould_mat.specific_heat
        t = math.pi / 4.0 * (melt.density * L_eff / dT) ** 2 * modulus ** 2 / kpc
        return t, "Chvorinov's rule, constant from the melt's and the sand's properties"
    t = melt.density * L_eff * modulus / (htc * dT)
    return t, f"interface-controlled freezing with h = {htc:g} W/m2K"


def pour_time(process: str, mass: float, melt, T_pour: float, wall_mm: float,
              T_mould: float) -> tuple[float, str]:
    if process == "gravity":
        return POUR_K * math.sqrt(mass), f"t = K sqrt(m), K = {POUR_K} s/kg^0.5, m = {mass:.3g} kg"
    T_f = 0.5 * (melt.liquidus + melt.solidus)
    t = NADCA_K * wall_mm * (T_pour - T_f + NADCA_S * NADCA_Z) / max(T_f - T_mould, 1.0)
    return t, (f"NADCA fill-time equation, wall {wall_mm:.3g} mm, {NADCA_S:g} % solid at the end, "
               f"die at {T_mould:g} C")


# ------------------------------------------------------------------ gating geometry
def _manifold(mesh):
    import manifold3d as mf
    m = mf.Manifold(mf.Mesh(vert_properties=np.asarray(mesh.vertices, np.float32),
                            tri_verts=np.asarray(mesh.faces, np.uint32)))
    if m.status() != mf.Error.NoError:
        raise CaseError(f"the part's mesh cannot be fused with gating ({m.status()}): it is not a "
                        f"closed manifold; repair it in CAD (or give --gating part)")
    return m


def _cylinder(cx, cy, z0, z1, d_bottom, d_top=None, segments=48):
    import manifold3d as mf
    d_top = d_bottom if d_top is None else d_top
    return mf.Manifold.cylinder(z1 - z0, d_bottom / 2.0, d_top / 2.0, segments).translate(
        (cx, cy, z0))


def fuse(mesh, pieces, path: Path, factor: float):
    """The part united with the gating pieces (metres), written to `path` in the part's units."""
    import manifold3d as mf
    import trimesh
    solid = mf.Manifold.batch_boolean([_manifold(mesh)] + pieces, mf.OpType.Add)
    if solid.status() != mf.Error.NoError:
        raise CaseError(f"fusing the gating to the part failed ({solid.status()})")
    out = solid.to_mesh()
    fused = trimesh.Trimesh(vertices=np.asarray(out.vert_properties)[:, :3] / factor,
                            faces=np.asarray(out.tri_verts))
    fused.export(str(path), file_type="stl")
    return fused


# ------------------------------------------------------------------ the case
def _fmt(v: float, digits: int = 4) -> str:
    return f"{float(f'{v:.{digits}g}'):g}"


def _vec(v) -> str:
    return "[" + ", ".join(_fmt(a, 6) for a in v) + "]"


def _check_options(o: PartOptions):
    if o.process not in PROCESSES:
        raise CaseError(f"--process {o.process}: give gravity or die")
    if o.melt not in FLUID_PRESETS or o.melt == "water":
        raise CaseError(f"--melt {o.melt}: give a melt preset "
                        f"({', '.join(m for m in FLUID_PRESETS if m != 'water')})")
    if o.mould is not None and o.mould not in MOULDS:
        raise CaseError(f"--mould {o.mould}: give {' or '.join(MOULDS)}")
    if o.particles is not None and o.spacing is not None:
        raise CaseError("give --particles (a budget) or --spacing (m), not both")
    if o.gating not in ("auto", "generated", "part"):
        raise CaseError(f"--gating {o.gating}: give auto, generated or part")
    if o.units not in UNITS:
        raise CaseError(f"--units {o.units}: give one of {', '.join(UNITS)}")


def make_case(o: PartOptions) -> PartCase:
    """Plan and write the case for a part (and the fused STL when gating is generated)."""
    _check_options(o)
    part_path = Path(o.stl)
    out = Path(o.out)
    if out.suffix != ".toml":
        raise CaseError(f"--out {out}: give the case file to write, ending in .toml")
    if not out.parent.exists():
        raise CaseError(f"--out {out}: the folder {out.parent} does not exist")
    mesh, report = load_mesh(part_path, o.units)
    factor = UNITS[o.units]
    melt = PRESETS[o.melt]
    mould_name = o.mould or ("silica_sand" if o.process == "gravity" else "h13_steel")
    mould_mat = PRESETS[mould_name]
    T_pour = o.pour_temperature if o.pour_temperature is not None else \
        float(round(melt.liquidus + (100.0 if o.process == "gravity" else 65.0), -1))
    if T_pour <= melt.liquidus:
        raise CaseError(f"--pour-temperature {T_pour:g} C is not above the liquidus of {o.melt} "
                        f"({melt.liquidus:g} C): the melt would be poured partly solid")
    T_mould = o.mould_temperature if o.mould_temperature is not None else (
        25.0 if mould_name == "silica_sand" else (300.0 if o.process == "gravity" else 200.0))
    warnings = list(report.warnings)
    volume = float(mesh.volume)
    mass = melt.density * volume
    modulus = volume / float(mesh.area)
    # ---- spacing
    if o.spacing is not None:
        dx = float(o.spacing)
        why_dx = "given (--spacing)"
    else:
        budget = o.particles or DEFAULT_PARTICLES
        dx = float(f"{(volume / budget) ** (1.0 / 3.0):.3g}")
        why_dx = f"(V / N)^(1/3) for a budget of N = {budget:,} particles in the part"
    if min(mesh.extents) < 3 * dx:
        raise CaseError(f"the part is {min(mesh.extents) * 1e3:.3g} mm on its thinnest axis, "
                        f"less than 3 spacings of {dx * 1e3:.3g} mm: give a finer --spacing or "
                        f"more --particles (or check --units)")
    cavity, origin = _lattice(mesh, dx)
    if not cavity.any():
        raise CaseError(f"no lattice point falls inside the part at spacing {dx:.3g} m: give a "
                        f"finer --spacing or more --particles")
    thin = thin_sections(cavity, origin, dx)
    if thin["fraction"] > 0.02:
        a, b = (np.round(np.asarray(v) * 1e3, 1).tolist() for v in thin["bbox_m"])
        finer = thin.get("typical_thickness_m", dx) / 3.0
        warnings.append(
            f"{thin['fraction']:.0%} of the part lies in sections thinner than 3 spacings "
            f"({3 * dx * 1e3:.3g} mm; typically {thin.get('typical_thickness_m', 0) * 1e3:.2g} mm "
            f"thick), within {a} .. {b} mm: there the melt is one or two particles across and its "
            f"flow and freezing are coarse; --spacing {finer:.2g} resolves them "
            f"(about {int(cavity.sum() * (dx / finer) ** 3):,} particles)")
    wall_mm = 2.0 * modulus * 1e3           # a plate's thickness is twice its modulus
    # ---- the pour
    if o.fill_time is not None:
        t_fill, why_fill = float(o.fill_time), "given (--fill-time)"
    else:
        t_fill, why_fill = pour_time(o.process, mass, melt, T_pour, wall_mm, T_mould)
    htc, htc_source = default_interface_htc(mould_name, melt)
    t_solid, why_solid = freezing_time(melt, mould_mat, mould_name, modulus, T_pour, T_mould, htc)
    thin_modulus = max(dx, thin.get("typical_thickness_m", 0.0) / 2.0) if thin["cells"] else None
    if thin_modulus is not None and o.process == "gravity":
        t_thin, _ = freezing_time(melt, mould_mat, mould_name, thin_modulus, T_pour, T_mould, htc)
        if t_thin < t_fill:
            warnings.append(f"the thinnest sections (modulus about {thin_modulus * 1e3:.2g} mm) "
                            f"freeze in about {t_thin:.2g} s, before the {t_fill:.3g} s fill "
                            f"ends: misrun and cold-shut risk (a faster pour: --fill-time)")
    q_volume = volume / t_fill               # m^3/s through the gating
    # ---- gating
    op_centre, op_radius, op_z, op_area = part_opening(cavity, origin, dx)
    stream_r = max(math.sqrt(q_volume / (math.pi * 1.0)), 1.5 * dx)    # ~1 m/s stream
    use_part = (o.gating == "part" or (o.gating == "auto" and o.gate is None and o.process ==
                                       "gravity" and op_radius >= stream_r + 1.5 * dx))
    if o.gating == "part" and op_radius < 2.5 * dx:
        raise CaseError(f"--gating part: the part's top opening is only {2 * op_radius * 1e3:.2g} "
                        f"mm wide at spacing {dx * 1e3:.3g} mm, too narrow for an inlet: let the "
                        f"gating be generated (--gating auto)")
    if use_part:
        r_in = float(min(stream_r, op_radius - 1.0 * dx))
        r_in = max(r_in, 1.5 * dx)
        inlet_centre = [op_centre[0], op_centre[1], op_z + 2.0 * dx]
        gating = {"kind": "part opening", "opening_area_m2": op_area,
                  "opening_width_m": 2 * op_radius}
        ingate_speed = math.sqrt(2 * G * (inlet_centre[2] - op_z + dx))
        casting_stl, casting_mesh = part_path, mesh
    else:
        pieces, gating, inlet_centre, r_in, ingate_speed = _generate_gating(
            o, cavity, origin, dx, q_volume)
        casting_stl = out.with_name(out.stem + "_casting.stl")
        casting_mesh = fuse(mesh, pieces, casting_stl, factor)
    drop = inlet_centre[2] - mesh.bounds[0][2]       # from the inlet to the part's bottom
    # the fused mesh is in the file's units, the part's mesh in metres
    gated_volume = volume if use_part else float(casting_mesh.volume) * factor ** 3
    q_mass = melt.density * gated_volume / t_fill
    if o.process == "gravity" and ingate_speed > CAMPBELL_SPEED:
        warnings.append(f"the melt enters the part at about {ingate_speed:.2g} m/s, above the "
                        f"{CAMPBELL_SPEED} m/s critical ingate speed (Campbell): its surface will "
                        f"fold in oxide; a bottom-gated system would keep it below")
    # ---- the mould: twice the penetration depth sqrt(alpha t) of the casting's freezing time,
    # where the erfc profile of a semi-infinite mould has fallen to 16 % of the interface's rise
    # (sqrt(alpha t) alone left coffee_cup's sand 8.7 mm thick: soaked through, it held the heat
    # and the cup was still 527 C on average after 140 s, against Chvorinov's 46 s)
    alpha = mould_mat.conductivity / (mould_mat.density * mould_mat.specific_heat)
    penetration = 2.0 * math.sqrt(alpha * t_solid)
    layers = max(3, int(math.ceil(penetration / dx - 1e-9)))
    if layers > 12:
        warnings.append(f"the heat penetrates {penetration * 1e3:.3g} mm of mould during "
                        f"solidification ({layers} layers at this spacing); the mould is cut at "
                        f"12 layers ({12 * dx * 1e3:.3g} mm) with a convective exterior beyond")
        layers = 12
    thickness = layers * dx
    v_max = math.sqrt(2 * G * drop) + (gating.get("gate_speed") or 0.0)
    v_in = q_mass / (melt.density * math.pi * r_in ** 2)
    v_max = max(v_max, v_in)
    # the end time is only a cap (the run stops when all is solid): the thickest section freezes
    # last, the gating's (a basin d x h: modulus about d h / (4 h + d)) or the part's thickest
    # (inscribed radius r: modulus about r / 2, between a plate's r and a sphere's r / 3)
    m_thick = max(modulus, thin.get("max_inscribed_m", 0.0) / 2.0,
                  _gating_modulus(gating))
    t_last, _ = freezing_time(melt, mould_mat, mould_name, m_thick, T_pour, T_mould, htc)
    end_time = float(f"{max(4.0 * t_last + 2 * t_fill, 10 * t_fill):.2g}")
    name = out.stem
    rel_stl = os.path.relpath(casting_stl.resolve(), out.parent.resolve())
    text = _case_text(
        o=o, name=name, part=part_path, dx=dx, why_dx=why_dx, v_max=v_max, inlet_centre=inlet_centre,
        r_in=r_in, q_mass=q_mass, T_pour=T_pour, t_fill=t_fill, why_fill=why_fill, gating=gating,
        stl=rel_stl, mould_name=mould_name, T_mould=T_mould, thickness=thickness,
        penetration=penetration, t_solid=t_solid, why_solid=why_solid, htc=htc,
        htc_source=htc_source, end_time=end_time, mass=mass, volume=volume)
    out.write_text(text)
    counts = _check_written(out, t_fill)
    facts = {
        "case": str(out), "stl": str(casting_stl), "part_stl": str(part_path),
        "spacing_m": dx, "spacing_rule": why_dx, "part_particles": int(cavity.sum()),
        "mass_kg": mass, "poured_mass_kg": melt.density * gated_volume,
        "modulus_m": modulus, "gating": gating["kind"], "gating_detail": gating,
        "inlet_centre_m": [float(v) for v in inlet_centre], "inlet_normal": [0.0, 0.0, -1.0],
        "inlet_radius_m": r_in, "mass_flow_rate_kg_s": q_mass if o.process == "gravity" else None,
        "expected_fill_time_s": t_fill, "fill_time_rule": why_fill,
        "ingate_speed_m_s": ingate_speed, "freezing_time_estimate_s": t_solid,
        "freezing_rule": why_solid, "mould": mould_name, "mould_thickness_m": thickness,
        "mould_layers": layers, "pour_temperature_c": T_pour, "mould_temperature_c": T_mould,
        "thin_sections": thin, "warnings": warnings + counts.pop("warnings"),
    }
    facts.update(counts)
    return PartCase(facts=facts, case_text=text, casting_stl=None if use_part else casting_stl)


def case_for_part(stl, out, **options) -> dict:
    """Write the case `taichi-cast case STL --out OUT` writes (options as PartOptions: units,
    process, melt, particles, fill_time, ...) and return its facts (what the command prints;
    facts["case"] is the case file)."""
    return make_case(PartOptions(stl=str(stl), out=str(out), **options)).facts


def _check_written(path: Path, t_fill: float) -> dict:
    """Load the written case as `taichi-cast run` will, sample its mould, and estimate the fill's
    steps and wall time."""
    from ..case import load_case
    from .layout import build_layout
    from .resolve import prepare, resolve, resolve_materials
    case, sampled = prepare(load_case(str(path)))
    res = resolve(case)
    resolve_materials(case, res)
    build_layout(case, res, sampled)          # the inlet and mould checks a run makes first
    dt = min(res.dt_cfl_c / (res.sound_speed + res.max_expected_speed), res.dt_visc)
    steps = int(math.ceil(t_fill / dt))
    cavity, wall = int(sampled.cavity.sum()), int(sampled.wall.sum())
    return {"cavity_particles": cavity, "mould_particles": wall,
            "time_step_s": dt, "fill_steps": steps,
            "fill_wall_s_estimate": steps * (cavity + wall) / THROUGHPUT,
            "warnings": list(sampled.report.warnings) + list(res.warnings)}


def _generate_gating(o: PartOptions, cavity, origin, dx, q_volume):
    """Pieces (manifold3d solids, m) of a basin + sprue (gravity) or biscuit + gate (die) on the
    part's highest top section wide enough for them, or at o.gate."""
    min_d = MIN_CHANNEL_CELLS * dx
    top_z = float(origin[2] + (_top_heights(cavity).max() + 1) * dx)     # the part's top
    if o.process == "gravity":
        h_sprue = max(0.03, 6 * dx)
        d_flow = 0.0
        for _ in range(3):         # the basin's depth depends on the diameter: settle both
            d = max(d_flow, min_d)
            h_basin = max(d, 4 * dx)
            v_s = math.sqrt(2 * G * (h_sprue + 0.5 * h_basin))
            d_flow = math.sqrt(4 * q_volume / (math.pi * SPRUE_DISCHARGE * v_s))
        # the flow's diameter plus the gap the melt keeps from a wall (about half a spacing each
        # side), at least 4 spacings; up to the next 0.5 mm. (Sized without the gap, a 4.6-cell
        # sprue choked on coffee_cup at 4.3 mm and its basin overflowed at 13 % full.)
        d = math.ceil(max(d_flow + WALL_GAP_CELLS * dx, min_d) * 2e3) / 2e3
        land = landing(cavity, origin, dx, d / 2, o.gate)
        if land is None:
            raise _no_landing(o, d, dx)
        (cx, cy), z_low, z_high = land
        z0 = z_low - dx                        # one spacing into the part everywhere under it
        # the basin's mouth is the casting's highest layer, so it is the mould's one opening
        z1 = max(z_high + h_sprue, top_z + 2 * dx - h_basin)
        d_basin = max(2 * d, d + 4 * dx)
        pieces = [_cylinder(cx, cy, z0, z1 + 0.1 * dx, d),
                  _cylinder(cx, cy, z1, z1 + h_basin, d_basin)]
        r_in = max(min(d / 2, d_basin / 2 - 1.5 * dx), 1.5 * dx)
        inlet = [cx, cy, z1 + h_basin + 2.0 * dx]
        speed = math.sqrt(2 * G * (inlet[2] - z_high))
        gating = {"kind": "generated", "system": "pouring basin and sprue",
                  "sprue_diameter_m": d, "sprue_height_m": z1 - z_high,
                  "basin_diameter_m": d_basin, "basin_depth_m": h_basin,
                  "sprue_diameter_for_the_flow_m": d_flow, "landing_xy_m": [cx, cy],
                  "landing_z_m": z_high}
        return pieces, gating, inlet, r_in, speed
    # die: a biscuit the plunger pushes down into a gate on the part's top
    d_gate_flow = math.sqrt(4 * q_volume / (math.pi * GATE_SPEED))
    d_gate = math.ceil(max(d_gate_flow + WALL_GAP_CELLS * dx, min_d) * 2e3) / 2e3
    d_plunger = math.ceil(max(math.sqrt(4 * q_volume / (math.pi * SHOT_FAST_PLUNGER)),
                              d_gate + 4 * dx, 6 * dx) * 2e3) / 2e3
    land = landing(cavity, origin, dx, d_gate / 2, o.gate)
    if land is None:
        raise _no_landing(o, d_gate, dx)
    (cx, cy), z_low, z_high = land
    l_gate = max(4 * dx, 0.01)
    h_biscuit = max(0.5 * d_plunger, 6 * dx)
    z1 = max(z_high + l_gate, top_z + 2 * dx - h_biscuit)
    pieces = [_cylinder(cx, cy, z_low - dx, z1 + 0.1 * dx, d_gate),
              _cylinder(cx, cy, z1, z1 + h_biscuit, d_plunger)]
    gate_speed = q_volume / (math.pi * d_gate ** 2 / 4)
    gating = {"kind": "generated", "system": "biscuit and gate", "gate_diameter_m": d_gate,
              "gate_length_m": l_gate, "plunger_diameter_m": d_plunger,
              "biscuit_height_m": h_biscuit, "gate_speed": gate_speed,
              "landing_xy_m": [cx, cy], "landing_z_m": z_high,
              "biscuit_volume_m3": math.pi * d_plunger ** 2 / 4 * h_biscuit,
              "gate_volume_m3": math.pi * d_gate ** 2 / 4 * l_gate}
    # the plunger face seals the biscuit: the inlet is its whole top, pushing down
    inlet = [cx, cy, z1 + h_biscuit]
    # half a spacing inside the biscuit's wall: every inlet point pours into its cavity
    return pieces, gating, inlet, d_plunger / 2 - 0.5 * dx, gate_speed


def _gating_modulus(g: dict) -> float:
    """V / A of the generated basin (diameter d, depth h: d h / (4 h + d)) or biscuit, and of
    the sprue or gate (a long cylinder: d / 4); 0 for the part's own opening."""
    if g.get("kind") != "generated":
        return 0.0
    if "basin_diameter_m" in g:
        d, h = g["basin_diameter_m"], g["basin_depth_m"]
        return max(d * h / (4 * h + d), g["sprue_diameter_m"] / 4)
    d, h = g["plunger_diameter_m"], g["biscuit_height_m"]
    return max(d * h / (4 * h + d), g["gate_diameter_m"] / 4)


def _no_landing(o, d, dx):
    if o.gate is not None:
        return CaseError(
            f"--gate {list(o.gate)}: a channel {d * 1e3:.3g} mm wide cannot land on the part "
            f"there (the column misses the part, or its top is not flat within the channel's "
            f"width); give a point over a flat top section, or leave --gate out")
    return CaseError(
        f"no top section of the part is wide and flat enough for a {d * 1e3:.3g} mm sprue at "
        f"spacing {dx * 1e3:.3g} mm: give --gate X,Y,Z over the section to pour into, a finer "
        f"--spacing, or a part with its gating")


def _case_text(*, o, name, part, dx, why_dx, v_max, inlet_centre, r_in, q_mass, T_pour, t_fill,
               why_fill, gating, stl, mould_name, T_mould, thickness, penetration, t_solid,
               why_solid, htc, htc_source, end_time, mass, volume) -> str:
    gravity = o.process == "gravity"
    lines = [
        f"# {name}: {'gravity pour' if gravity else 'pressure die casting'} of {part.name} "
        f"({volume * 1e6:.4g} cm3, {mass:.3g} kg of {o.melt}) in {mould_name}, written by "
        f"`taichi-cast case` (edit freely).",
        f"# gating: {gating['kind']}"
        + (f" ({gating['system']}, fused to the part in {Path(stl).name})"
           if gating["kind"] == "generated" else " (the inlet pours into the part's own top "
                                                  "opening)"),
    ] + ([f"# made by: {o.command}"] if o.command else []) + [
        "schema = 1",
        f'name = "{name}"',
        "dim = 3",
        f"end_time = {_fmt(end_time)}          # a cap: the run ends when the casting is solid",
        "",
        "[sph]",
        f"spacing = {_fmt(dx)}          # {why_dx}",
        f"max_expected_speed = {_fmt(v_max * 1.1, 3)}   # free fall from the inlet to the part's "
        f"bottom (+10 %): sets the sound speed",
        "",
        "[inlet]",
        'shape = "disc"',
        f"centre = {_vec(inlet_centre)}   # m",
        "normal = [0.0, 0.0, -1.0]",
        f"radius = {_fmt(r_in)}",
        f'material = "{o.melt}"',
        f"temperature = {_fmt(T_pour)}",
    ]
    if gravity:
        lines += [f"mass_flow_rate = {_fmt(q_mass)}   # kg/s: the casting and its gating in "
                  f"{_fmt(t_fill, 3)} s ({why_fill})",
                  'stop = "filled"']
    else:
        a_p = math.pi * r_in ** 2
        v_fast = volume / (a_p * t_fill)
        travel_slow = (gating["biscuit_volume_m3"] + gating["gate_volume_m3"]) / a_p
        travel_end = travel_slow + volume / a_p
        lines += ['stop = "filled"', "", "[inlet.shot]",
                  f"plunger_diameter = {_fmt(2 * r_in)}",
                  "# by plunger travel: slow until the biscuit and gate are full, fast through the "
                  f"cavity ({_fmt(t_fill, 3)} s: {why_fill}), braking at the end",
                  'profile_by = "position"',
                  f"profile = [[0.0, {SHOT_SLOW}], [{_fmt(travel_slow)}, {SHOT_SLOW}], "
                  f"[{_fmt(travel_slow + 0.5 * dx)}, {_fmt(v_fast)}], "
                  f"[{_fmt(travel_slow + 0.9 * (travel_end - travel_slow))}, {_fmt(v_fast)}], "
                  f"[{_fmt(travel_end)}, {_fmt(0.3 * v_fast)}]]"]
    lines += [
        "",
        "[process]",
        'until = "solidified"',
        "fill_threshold = 0.95",
        "",
        "[mould]",
        f'stl = "{Path(stl).as_posix()}"',
        f'units = "{o.units}"',
        'role = "cavity"',
        f"thickness = {_fmt(thickness)}     # sqrt(alpha t) = {penetration * 1e3:.3g} mm in "
        f"{t_solid:.3g} s of freezing ({why_solid}), at least 3 spacings",
        f'material = "{mould_name}"',
        f"temperature = {_fmt(T_mould)}",
    ]
    if mould_name == "silica_sand":
        lines += ['exterior = "convection"', "exterior_temperature = 25.0",
                  "exterior_htc = 10.0       # still air"]
    else:
        lines += ['exterior = "fixed"', f"exterior_temperature = {_fmt(T_mould)}   # the die's "
                  f"bulk and cooling hold its outside"]
    lines += [f"# interface_htc: by material, {htc:g} W/m2K ({htc_source})" if htc else
              "# interface_htc: perfect contact",
              "",
              "[thermal]",
              "rest_time = 0.05",
              f"max_flow_time = {_fmt(1.5 * t_fill + (0.5 if gravity else 0.02), 3)}   # then "
              f"heat only",
              "",
              "[render]",
              'png = "key"     # PNGs of the end of fill, mid-solidification and the last '
              'frame beside each video; "all" is every frame (hundreds of MB in 3D), "none" none',
              "",
              "[output]",
              f"fps = {_fmt(max(60.0 / t_fill, 10.0), 3)}",
              f"heat_frame_interval = {_fmt(max(t_solid / 40.0, 0.01), 2)}",
              ""]
    return "\n".join(lines)
