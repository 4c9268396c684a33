"""The case's pydantic models: plain validated data, no Taichi.

A case is a TOML file (load.py) validated into the models below; the Python API builds the same
models directly. SI units throughout, temperatures in degrees C, string choices, and a schema
version. Unknown keys are rejected with their path and the nearest valid name (load.py).
"""
from __future__ import annotations

import difflib
import math
from typing import Literal, Optional, Union

from pydantic import Field, field_validator, model_validator

from .base import FACES, SCHEMA_VERSION, _above_absolute_zero, _Strict  # noqa: F401
from .gating import Inlet, Outlet
from .materials import FLUID_PRESETS, PRESETS, Material, enthalpy, phase_law

INTERFACE_TABLES = ("al_sand_htc", "steel_sand_htc")    # taichi_cast/data/material_tables/

class Domain(_Strict):
    lower: list[float] = Field(description="lower corner of the box the liquid may occupy, m")
    upper: list[float] = Field(description="upper corner, m")
    walls: Literal["box", "none"] = Field(
        "box", description="'box' lines every face with wall particles just outside the box")
    wall_faces: Optional[list[Literal["-x", "+x", "-y", "+y", "-z", "+z"]]] = Field(
        None, description="faces of the box that get walls (default all), e.g. ['-z'] for a "
                          "floor only")
    wall_layers: Optional[int] = Field(
        None, ge=1, le=60,
        description="layers of wall particles; default covers the kernel support. A thermal "
                    "mould needs as many as the heat penetrates (sqrt(alpha t) / dx)")


class SPHSettings(_Strict):
    spacing: float = Field(gt=0, description="initial particle spacing dx, m")
    smoothing_ratio: float = Field(
        1.3, ge=0.9, le=2.5, description="h = smoothing_ratio * dx; support radius 2h")
    density: Literal["continuity", "summation", "shepard"] = Field(
        "continuity", description="eq. (16) | eq. (18) | eq. (19)")
    variable_h: bool = Field(False, description="h = h0 (rho0/rho)^(1/d), eq. (20)")
    boundary: Literal["extrapolated", "dynamic"] = Field(
        "extrapolated",
        description="wall pressure extrapolated from the liquid (Adami, Hu & Adams 2012) | "
                    "dynamic boundary particles (Crespo et al. 2007), which leave a gap of about "
                    "one spacing between liquid and wall")
    sound_speed: Optional[float] = Field(
        None, gt=0, description="numerical speed of sound c, m/s; default 10 x max expected speed")
    max_expected_speed: Optional[float] = Field(
        None, gt=0,
        description="largest flow speed expected, m/s; default sqrt(2 g H) of the liquid's height")
    artificial_viscosity: float = Field(
        0.0, ge=0.0, le=1.0,
        description="Monaghan alpha, added as an equivalent viscosity rho0 alpha h c / (2 xi) "
                    "in the eq. (17) term; 0 (the default) leaves the melt its own viscosity "
                    "and the turbulence model")
    turbulence: Literal["sps", "none"] = Field(
        "sps", description="'sps': Smagorinsky sub-particle-scale eddy viscosity "
                           "nu_t = (C_s dx)^2 |S| added to the melt's (Dalrymple & Rogers 2006) "
                           "| 'none': the melt's viscosity alone")
    smagorinsky_constant: float = Field(
        0.12, ge=0.0, le=0.5, description="C_s of the 'sps' model (0.12: Dalrymple & Rogers "
                                          "2006, DualSPHysics)")
    density_diffusion: float = Field(
        0.1, ge=0.0, le=1.0,
        description="delta-SPH coefficient delta for the continuity density; 0 = off")
    density_reinit_every: int = Field(
        20, ge=0, le=10000,
        description="every N flow steps the continuity density of each liquid particle moves "
                    "2 % of the way to the density its neighbours' arrangement gives (eq. 18 "
                    "over the lattice's own kernel sum, walls at their current density; floored "
                    "at rho0 at a free surface): poured and splashed melt then compacts to its "
                    "rest density instead of keeping the gap it entered with; 0 = off "
                    "(docs/model.md)")
    cfl: float = Field(0.25, gt=0.0, le=0.5, description="Courant number of the time step")
    surface_tension: bool = Field(
        False, description="the melt's surface tension (each melt's surface_tension) as a "
                           "continuum surface force on its free surface; the walls are not "
                           "wetted (a contact angle of 180 degrees; docs/model.md, 'Surface "
                           "tension')")
    sort_every: int = Field(
        8, ge=1, le=1000, description="reorder particle data by cell every N steps")


class MaterialSpec(_Strict):
    """A custom material, or a preset with some values changed (`base`)."""
    base: Optional[str] = Field(None, description="preset to start from: " + ", ".join(PRESETS))
    density: Optional[float] = Field(None, description="kg/m^3 (of the liquid for a melt)")
    viscosity: Optional[float] = Field(None, description="Pa s; > 0 makes it a melt")
    conductivity: Optional[float] = Field(None, description="W/m/K (of the liquid for a melt)")
    specific_heat: Optional[float] = Field(None, description="J/kg/K (of the liquid for a melt)")
    conductivity_solid: Optional[float] = Field(None, description="W/m/K of the solid")
    specific_heat_solid: Optional[float] = Field(None, description="J/kg/K of the solid")
    liquidus: Optional[float] = Field(None, description="deg C")
    solidus: Optional[float] = Field(None, description="deg C (= liquidus for a pure metal)")
    latent_heat: Optional[float] = Field(None, description="J/kg")
    critical_solid_fraction: Optional[float] = Field(
        None, description="f_s at which a melt particle touching solid becomes rigid")
    emissivity: Optional[float] = Field(
        None, description="total emissivity of the melt's free surface (thermal."
                          "free_surface_loss), 0-1")
    table: Optional[str] = Field(
        None, description="c_p(T), k(T), f_s(T) table for thermal.properties = 'tables': one of "
                          "the bundled a356, wcb, cf3mn, silica_dry, sand_const, or the path of "
                          "a tab-separated file of column pairs cp_t, cp, k_t, k, fs_t, fs")
    solidification_shrinkage: Optional[float] = Field(
        None, description="volume fraction lost from liquidus to solidus, 1 - rho_l / rho_s "
                          "(A356 0.054; 0: no shrinkage analysis)")
    feeding_solid_fraction: Optional[float] = Field(
        None, description="f_s up to which liquid flows to feed shrinkage (mass feeding, "
                          "about 0.7); a liquid region beyond it is cut off")
    surface_tension: Optional[float] = Field(
        None, ge=0, description="of a melt, N/m (A356 0.87; used with sph.surface_tension)")
    contact_angle: Optional[float] = Field(
        None, gt=0, le=180, description="of a mould material: a melt's contact angle on it, "
                                        "degrees, up to 120 (used with sph.surface_tension); "
                                        "none: the walls are not wetted, as sand by aluminium")

    @field_validator("base")
    @classmethod
    def _known_base(cls, v):
        if v is not None and v not in PRESETS:
            near = difflib.get_close_matches(v, PRESETS, n=1)
            hint = f" Did you mean '{near[0]}'?" if near else ""
            raise ValueError(f"unknown preset '{v}'; presets are {', '.join(PRESETS)}.{hint}")
        return v

    def build(self, name: str) -> Material:
        values = self.model_dump(exclude_none=True, exclude={"base"})
        if self.base is not None:
            return PRESETS[self.base].with_overrides(name=name, **values)
        if "density" not in values:
            raise ValueError(f"materials.{name} has no base preset, so it needs at least "
                             f"'density' (and conductivity, specific_heat)")
        return Material(name=name, **values)


class FluidBlock(_Strict):
    material: str = Field(description="a melt preset (" + ", ".join(FLUID_PRESETS)
                                      + ") or a [materials] entry with a viscosity")
    lower: list[float]
    upper: list[float]
    temperature: Optional[float] = Field(
        None, description="initial (pour) temperature, deg C; default 20 where the material "
                          "is liquid at 20 deg C")
    velocity: Optional[list[float]] = Field(None, description="initial velocity, m/s")
    density: Optional[float] = Field(None, gt=0, description="override of rho0, kg/m^3")
    viscosity: Optional[float] = Field(None, ge=0, description="override of mu, Pa s")

    @field_validator("temperature")
    @classmethod
    def _temperature(cls, v):
        return _above_absolute_zero(v)

    def resolved_material(self, case: "Case") -> Material:
        return case.material(self.material).with_overrides(density=self.density,
                                                           viscosity=self.viscosity)


class Section(_Strict):
    normal: Literal["x", "y", "z"] = Field(description="axis normal to the cutting plane")
    offset: float = Field(0.0, description="position of the plane along that axis, m (after "
                                           "units and transform)")


class Mould(_Strict):
    """The mould: its thermal description, and optionally its geometry from an STL file (without
    one, the box walls of [domain] are the mould)."""
    material: Optional[str] = Field(
        None, description="mould material: a preset (" + ", ".join(PRESETS)
                          + ") or a [materials] entry; none = adiabatic walls")
    temperature: float = Field(20.0, description="initial mould temperature, deg C")
    exterior: Literal["adiabatic", "fixed", "convection"] = Field(
        "adiabatic", description="outer surface: no flux | held at exterior_temperature | "
                                 "convection to exterior_temperature with exterior_htc")
    exterior_temperature: float = Field(20.0, description="ambient / fixed temperature, deg C")
    exterior_htc: Optional[float] = Field(
        None, gt=0, description="W/m^2/K, for exterior = 'convection' (still air ~5-25)")
    interface_htc: Optional[Union[float, Literal["perfect", "al_sand_htc", "steel_sand_htc"]]] = Field(
        None, description="metal/mould heat-transfer coefficient, W/m^2/K (sand ~400-800, "
                          "metal dies ~1000-5000), \"perfect\" for perfect contact, or a "
                          "temperature-dependent table h(T of the melt) from wwarriner: "
                          "\"al_sand_htc\" (400 W/m^2/K to 450 C, 800 from 650 C), "
                          "\"steel_sand_htc\" (104 to 1000 C, 380 at 1200, 940 from 1600); default "
                          "by mould material (silica_sand 500 for aluminium, steel/sand at the "
                          "melt's liquidus for steel and iron; h13_steel 1135), written to "
                          "case.resolved.toml")
    permeable: Optional[bool] = Field(
        None, description="air escapes through the mould wall (sand) or only through the "
                          "opening and outlets (a metal die); default: true for silica_sand and "
                          "materials based on it")
    # geometry from STL
    stl: Optional[str] = Field(None, description="STL file, relative to the case file")
    units: Literal["m", "mm", "in"] = Field("m", description="units of the STL's coordinates")
    role: Literal["cavity", "mould"] = Field(
        "cavity", description="'cavity': the STL is the casting, the mould is built around it; "
                              "'mould': the STL is the mould body with the cavity inside")
    scale: float = Field(1.0, gt=0, description="extra scale factor after units")
    rotate: list[float] = Field([0.0, 0.0, 0.0], description="degrees about x, then y, then z")
    translate: list[float] = Field([0.0, 0.0, 0.0], description="m, after rotation")
    wall_layers: Optional[int] = Field(
        None, ge=1, le=60, description="layers of mould particles around the cavity")
    thickness: Optional[float] = Field(
        None, gt=0, description="mould thickness, m (instead of wall_layers)")
    seed: Optional[list[float]] = Field(
        None, description="role = 'mould': a point inside the cavity, m (x, y, z)")
    opening: Literal["top", "none"] = Field(
        "top", description="role = 'cavity': leave the cavity's highest layer (the pouring cup's "
                           "mouth) open, or close the mould all round")
    section: Optional[Section] = Field(None, description="2D cases: the plane cut from the STL")
    repair: bool = Field(False, description="let trimesh fill holes of a mesh that is not "
                                            "watertight")

    @field_validator("rotate", "translate", "seed")
    @classmethod
    def _three(cls, v):
        if v is not None and len(v) != 3:
            raise ValueError(f"needs 3 components (x, y, z), got {len(v)}")
        return v

    @model_validator(mode="after")
    def _layers_or_thickness(self) -> "Mould":
        if self.wall_layers is not None and self.thickness is not None:
            raise ValueError("give mould.wall_layers or mould.thickness, not both")
        return self

    def layers(self, dx: float, default: int) -> int:
        if self.wall_layers is not None:
            return self.wall_layers
        if self.thickness is not None:
            return max(1, int(math.ceil(self.thickness / dx - 1e-9)))
        return default

    @field_validator("temperature", "exterior_temperature")
    @classmethod
    def _temperature(cls, v):
        return _above_absolute_zero(v)

    @field_validator("interface_htc", mode="before")
    @classmethod
    def _number_or_perfect(cls, v):
        if isinstance(v, str) and v not in ("perfect",) + INTERFACE_TABLES:
            raise ValueError(f"give a coefficient in W/m^2/K (a number), \"perfect\" for "
                             f"perfect contact or a table ({', '.join(INTERFACE_TABLES)}), not "
                             f"'{v}'")
        return v

    @field_validator("interface_htc")
    @classmethod
    def _positive_htc(cls, v):
        if isinstance(v, (int, float)) and v <= 0:
            raise ValueError("must be > 0 W/m^2/K (a coefficient of 0 would insulate the casting; "
                             "\"perfect\" gives perfect contact)")
        return v

    @model_validator(mode="after")
    def _needs_htc(self) -> "Mould":
        if self.exterior == "convection" and self.exterior_htc is None:
            raise ValueError("mould.exterior = 'convection' needs mould.exterior_htc (W/m^2/K, "
                             "for example 10 for still air)")
        return self


class Thermal(_Strict):
    enabled: bool = Field(True, description="heat conduction (eq. 24) and solidification")
    diffusion_number: float = Field(
        0.25, gt=0.0, le=0.25,
        description="dt <= diffusion_number * rho c_p h^2 / k; measured stable up to 0.8 and "
                    "unstable at 1.2 (3D plate_casting at 4 mm, 2D step_plate_2d at 1 mm): 0.25 "
                    "keeps a margin over 3, within 0.13 K of 0.1 after 60 s")
    heat_only: Literal["after_rest", "from_start", "never"] = Field(
        "after_rest", description="when flow stops and only conduction is computed, with the "
                                  "diffusion time step: once the melt has come to rest (or at "
                                  "max_flow_time), from the start (instant fill), or never")
    rest_speed: float = Field(0.05, gt=0.0, description="melt at rest below this speed, m/s")
    rest_time: float = Field(0.1, ge=0.0, description="... for this long, s")
    max_flow_time: Optional[float] = Field(
        None, gt=0.0, description="switch to heat-only at this time even if still moving, s")
    stop_when_solid: bool = Field(True, description="end the run once all melt is solid")
    free_surface_loss: Optional[bool] = Field(
        None, description="melt on a free surface (not against the mould) loses heat to the "
                          "ambient: radiation (the material's emissivity) and convection "
                          "(free_surface_htc), counted in the enthalpy balance. Unset: on "
                          "wherever heat is computed (a mould with a material, melts at "
                          "different temperatures); true: on, and heat is computed for a melt "
                          "on its own too; false: off")
    ambient_temperature: float = Field(20.0, description="the air above free surfaces, deg C")
    free_surface_htc: float = Field(
        10.0, ge=0.0, description="convection from a free surface to the air, W/m^2/K "
                                  "(natural convection in air: 5-25, Incropera ch. 9)")
    properties: Literal["constant", "tables"] = Field(
        "tables", description="'tables': every material with a `table` (the presets a356, "
                              "wcb_steel and silica_sand: the sourced wwarriner tables) takes "
                              "c_p(T), k(T) and f_s(T) from it, the latent heat within c_p "
                              "(taichi_cast/case/materials.py); 'constant': the constant "
                              "values and the linear freezing range (what the analytic "
                              "solutions of docs/validation.md assume)")


class Defects(_Strict):
    cold_shut_margin: float = Field(
        10.0, ge=0.0, description="two melt fronts that meet colder than liquidus + this (K) are "
                                  "a cold shut")


class Process(_Strict):
    until: Literal["end_time", "filled", "solidified"] = Field(
        "end_time", description="end the run at end_time, when the cavity is full, or when all "
                                "melt is solid")
    fill_threshold: float = Field(0.98, gt=0.5, le=1.0,
                                  description="fill fraction counted as full")


class Output(_Strict):
    fps: float = Field(50.0, gt=0, le=100000, description="snapshot frames per simulated second")
    min_frames: int = Field(
        24, ge=1, le=10000, description="a run to end_time has at least this many flow frames "
                                        "(fps is raised for a short end_time)")
    heat_frame_interval: float = Field(
        1.0, gt=0, description="simulated seconds between frames in the heat-only stage")
    checkpoint_interval: Optional[float] = Field(
        None, gt=0, description="simulated seconds between checkpoints (taken at frames)")
    checkpoint_wall_interval: float = Field(
        120.0, gt=0, description="wall-clock seconds between checkpoints (taken at frames)")


class Render(_Strict):
    """Pictures and videos written at the end of `taichi-cast run` (taichi_cast/post/pictures.py)."""
    enabled: bool = Field(True, description="render when the run ends (--no-render skips it)")
    size: list[int] = Field([1280, 720], description="[width, height] in pixels, even")
    camera: Literal["iso", "front", "side", "top", "custom"] = Field(
        "iso", description="camera preset from the bounding box (2D: front, orthographic), or "
                           "'custom' with eye / target / up / fov_deg")
    eye: Optional[list[float]] = Field(None, description="custom camera position, m")
    target: Optional[list[float]] = Field(None, description="custom camera look-at point, m")
    up: list[float] = Field([0.0, 0.0, 1.0], description="custom camera up direction")
    fov_deg: float = Field(35.0, gt=1.0, lt=170.0, description="custom camera field of view")
    clip: Optional[list[list[float]]] = Field(
        None, description="[[point], [normal]]: mould particles on the normal's side of this "
                          "plane are not drawn (cuts the mould open); default: the automatic "
                          "cutaway facing the camera")
    modes: list[Literal["temperature", "fill", "solid_fraction", "speed"]] = Field(
        ["temperature", "fill"], description="one video per colour mode")
    fps: float = Field(30.0, gt=0, le=240, description="video frames per second")
    png: Literal["key", "all", "none"] = Field(
        "key", description="PNGs beside each video, in png_<mode>/: 'key' only the key frames "
                           "(end_of_fill.png, mid_solidification.png, last.png), 'all' every "
                           "frame (frame_00000.png ...), 'none'; true / false mean all / none")
    paraview: bool = Field(True, description="ParaView series (paraview/melt.pvd, mould.pvd)")
    style: Literal["auto", "particles", "surface"] = Field(
        "auto", description="the melt as particles, or as its reconstructed surface "
                            "(splashsurf; 2D: one filled region); 'auto': the surface in 3D "
                            "where a frame costs at most 0.5 s here, particles otherwise (the "
                            "choice and its reason in run.json)")
    surface_mesh: bool = Field(
        False, description="also every frame's melt surface as a mesh in surface/ (3D runs)")
    surface_format: Literal["vtk", "obj", "ply"] = Field(
        "vtk", description="surface meshes: 'vtk' (ParaView, with T, fs, fill and solid times, "
                           "and the series surface/melt.pvd), 'ply' (Blender, with the values), "
                           "'obj' (geometry)")

    @model_validator(mode="after")
    def _custom_camera(self) -> "Render":
        if self.camera == "custom" and (self.eye is None or self.target is None):
            raise ValueError("render.camera = 'custom' needs render.eye and render.target "
                             "(m, 3 values each)")
        for name in ("eye", "target", "up"):
            v = getattr(self, name)
            if v is not None and len(v) != 3:
                raise ValueError(f"render.{name} has {len(v)} values; give x, y, z")
        if self.clip is not None and (len(self.clip) != 2 or any(len(r) != 3 for r in self.clip)
                                      or not any(self.clip[1])):
            raise ValueError("render.clip is [[x, y, z], [nx, ny, nz]]: a point of the plane "
                             "and a non-zero normal (m)")
        return self

    @field_validator("png", mode="before")
    @classmethod
    def _png_choice(cls, v):
        # png was a bool until issue 18 (true, the default then: every frame, some 250 MB for
        # the 2D demo); case files written then keep their meaning
        if isinstance(v, bool):
            return "all" if v else "none"
        if v not in ("key", "all", "none"):
            raise ValueError("give 'key' (the key frames: end of fill, mid-solidification, the "
                             "last; the default), 'all' (every frame) or 'none'; true / false "
                             "also mean all / none")
        return v

    @field_validator("size")
    @classmethod
    def _even(cls, v):
        if len(v) != 2 or min(v) < 16 or v[0] % 2 or v[1] % 2:
            raise ValueError(f"render.size {v}: give [width, height], even numbers of at least "
                             f"16 pixels (H.264 needs even sizes), e.g. [1280, 720]")
        return v


class Case(_Strict):
    schema_version: int = Field(SCHEMA_VERSION, alias="schema")
    name: str = Field(min_length=1)
    dim: Literal[2, 3] = 3
    end_time: float = Field(gt=0, description="simulated time to run, s")
    gravity: Optional[list[float]] = Field(
        None, description="m/s^2; default -9.81 along the last axis")
    domain: Optional[Domain] = Field(
        None, description="required unless [mould] has an stl (then it is the STL's box)")
    sph: SPHSettings
    fluid: list[FluidBlock] = Field(default_factory=list)
    inlet: Optional[Inlet] = Field(None, description="where melt is poured or injected")
    outlet: list[Outlet] = Field(default_factory=list,
                                 description="vents and overflow exits where melt may leave")
    defects: Defects = Defects()
    process: Process = Process()
    materials: dict[str, MaterialSpec] = Field(
        default_factory=dict, description="custom materials by name, usable as fluid or mould")
    mould: Optional[Mould] = Field(None, description="thermal mould; without it walls are "
                                                     "adiabatic")
    thermal: Thermal = Thermal()
    output: Output = Output()
    render: Render = Render()

    @field_validator("schema_version")
    @classmethod
    def _schema(cls, v: int) -> int:
        if v != SCHEMA_VERSION:
            raise ValueError(f"schema {v} is not supported; this version reads schema = {SCHEMA_VERSION}")
        return v

    @model_validator(mode="after")
    def _geometry(self) -> "Case":
        d = self.dim

        def vec(name: str, value, length=d):
            if value is not None and len(value) != length:
                raise ValueError(f"{name} has {len(value)} components but dim = {d}; give {d}")

        stl = self.mould is not None and self.mould.stl is not None
        if stl and d == 2 and self.mould.section is None:
            raise ValueError("a 2D case with mould.stl needs mould.section, the plane to cut from "
                             "the STL, e.g. section = {normal = \"y\", offset = 0.0}")
        if stl and self.mould.role == "mould" and self.mould.seed is None:
            raise ValueError("mould.role = 'mould' needs mould.seed, a point inside the cavity "
                             "(x, y, z in m)")
        if not self.fluid and self.inlet is None:
            raise ValueError("the case has no melt: add a [[fluid]] block or an [inlet]")
        for k, blk in enumerate(self.fluid):
            vec(f"fluid[{k}].lower", blk.lower)
            vec(f"fluid[{k}].upper", blk.upper)
            vec(f"fluid[{k}].velocity", blk.velocity)
        vec("gravity", self.gravity)
        if self.inlet is not None:
            vec("inlet.centre", self.inlet.centre)
            vec("inlet.normal", self.inlet.normal)
            if self.inlet.shape == "rectangle":
                vec("inlet.size", self.inlet.size, d - 1)
        for k, out in enumerate(self.outlet):
            vec(f"outlet[{k}].lower", out.lower)
            vec(f"outlet[{k}].upper", out.upper)
            if any(a >= b for a, b in zip(out.lower, out.upper)):
                raise ValueError(f"outlet[{k}].lower {out.lower} must be below outlet[{k}].upper "
                                 f"{out.upper} on every axis")
        if self.domain is None:
            if not stl:
                raise ValueError("missing key 'domain': add a [domain] table (lower, upper), or "
                                 "give [mould] stl")
            return self
        vec("domain.lower", self.domain.lower)
        vec("domain.upper", self.domain.upper)
        lo, hi = self.domain.lower, self.domain.upper
        if any(a >= b for a, b in zip(lo, hi)):
            raise ValueError(f"domain.lower {lo} must be below domain.upper {hi} on every axis")
        dx = self.sph.spacing
        if min(b - a for a, b in zip(lo, hi)) < 2 * dx:
            raise ValueError(f"the domain is thinner than 2 x sph.spacing ({dx} m) on some axis: "
                             f"use a smaller spacing or a larger domain")
        tol = 1e-9 * max(abs(v) for v in lo + hi) + 1e-12
        for k, blk in enumerate(self.fluid):
            if any(a >= b for a, b in zip(blk.lower, blk.upper)):
                raise ValueError(f"fluid[{k}].lower {blk.lower} must be below fluid[{k}].upper "
                                 f"{blk.upper} on every axis")
            if any(a < l - tol for a, l in zip(blk.lower, lo)) or \
                    any(b > u + tol for b, u in zip(blk.upper, hi)):
                raise ValueError(f"fluid[{k}] [{blk.lower} .. {blk.upper}] reaches outside the "
                                 f"domain [{lo} .. {hi}]: move the block or enlarge the domain")
            if any(b - a < dx * (1 - 1e-9) for a, b in zip(blk.lower, blk.upper)):
                raise ValueError(f"fluid[{k}] is thinner than one particle spacing ({dx} m) on "
                                 f"some axis, so it would hold no particles: enlarge it or reduce "
                                 f"sph.spacing")
        if self.domain.wall_faces is not None:
            bad = [f for f in self.domain.wall_faces if FACES.index(f) >= 2 * d]
            if bad:
                raise ValueError(f"domain.wall_faces {bad} do not exist in {d}D; use "
                                 f"{list(FACES[:2 * d])}")
        return self

    @model_validator(mode="after")
    def _materials_and_temperatures(self) -> "Case":
        problems = []
        for name, spec in self.materials.items():
            try:
                mat = spec.build(name)
            except ValueError as err:
                problems.append(str(err))
                continue
            problems += [f"materials.{name}.{p}" for p in mat.problems()]
        if problems:
            raise ValueError("; ".join(problems))
        melts = sorted(set(FLUID_PRESETS) | {n for n, s in self.materials.items()
                                             if self.material(n).is_melt})

        def check_melt(where: str, name: str, T, overrides=None):
            """The melt named at `where` exists, is liquid, and is liquid at T."""
            found = self.material(name, missing_ok=True)
            if found is None or not found.is_melt:
                near = difflib.get_close_matches(name, melts, n=1)
                hint = f" Did you mean '{near[0]}'?" if near else ""
                what = "is not a liquid (no viscosity)" if found is not None else "is unknown"
                raise ValueError(f"{where}.material = '{name}' {what}; melts are "
                                 f"{', '.join(melts)} or a [materials] entry with a viscosity."
                                 f"{hint}")
            mat = found.with_overrides(**(overrides or {}))
            if not mat.solidifies:
                return
            if T is None:
                if 20.0 <= mat.liquidus:
                    raise ValueError(
                        f"{where}.temperature is missing: give the pour temperature of "
                        f"{mat.name} in deg C (its liquidus is {mat.liquidus:g} deg C; "
                        f"foundries pour some 50-150 deg C above it)")
                return
            law = phase_law(mat)
            H = float(enthalpy(law, T))
            fs = 1.0 - min(max((H - law.H_s) / max(law.H_l - law.H_s, 1e-300), 0.0), 1.0)
            if T < mat.solidus or fs >= mat.critical_solid_fraction:
                raise ValueError(
                    f"{where}.temperature = {T:g} deg C: {mat.name} would start "
                    f"{'solid' if T < mat.solidus else 'already rigid'} (solidus "
                    f"{mat.solidus:g}, liquidus {mat.liquidus:g} deg C); pour above the "
                    f"liquidus")

        for k, blk in enumerate(self.fluid):
            check_melt(f"fluid[{k}]", blk.material, blk.temperature,
                       {"density": blk.density, "viscosity": blk.viscosity})
        if self.inlet is not None:
            check_melt("inlet", self.inlet.material, self.inlet.temperature)
        if self.mould is not None and self.mould.material is not None and \
                self.material(self.mould.material, missing_ok=True) is None:
            names = sorted(set(PRESETS) | set(self.materials))
            near = difflib.get_close_matches(self.mould.material, names, n=1)
            hint = f" Did you mean '{near[0]}'?" if near else ""
            raise ValueError(f"mould.material = '{self.mould.material}' is unknown; use one of "
                             f"{', '.join(names)}.{hint}")
        return self

    # ----------------------------------------------------------- derived values
    def gravity_vector(self) -> list[float]:
        if self.gravity is not None:
            return list(self.gravity)
        g = [0.0] * self.dim
        g[-1] = -9.81
        return g

    def material(self, name: str, missing_ok: bool = False) -> Material | None:
        """A [materials] entry or a preset, by name."""
        if name in self.materials:
            return self.materials[name].build(name)
        if name in PRESETS:
            return PRESETS[name]
        if missing_ok:
            return None
        raise KeyError(name)

    def mould_permeable(self) -> bool:
        """Can air leave through the mould wall? Sand can, a metal die cannot."""
        m = self.mould
        if m is None or m.material is None:
            return False
        if m.permeable is not None:
            return m.permeable
        spec = self.materials.get(m.material)
        name = spec.base if spec is not None and spec.base else m.material
        return name == "silica_sand"

    def fluid_materials(self) -> list[Material]:
        """Distinct fluid materials in order of first appearance."""
        seen: dict[Material, None] = {}
        for blk in self.fluid:
            seen.setdefault(blk.resolved_material(self), None)
        if self.inlet is not None:
            seen.setdefault(self.material(self.inlet.material), None)
        return list(seen)

    def block_temperature(self, blk: "FluidBlock") -> float:
        return 20.0 if blk.temperature is None else blk.temperature

    def to_dict(self) -> dict:
        return self.model_dump(by_alias=True, exclude_none=True, mode="json")
