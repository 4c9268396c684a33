"""Material presets with their sources (SI units, temperatures in degrees C), and H(T).

Values for A356, steels, cast iron, sand and H13 come from ../shared/reference/
material_properties_summary.csv, which cites a source for each row; the source is repeated next
to each value here.

Enthalpy model (physics.md, eq. 23 and the paragraph after eq. 24). Per unit mass, with c_s and
c_l the solid and liquid specific heats, c_m = (c_s + c_l) / 2 in the freezing range, T_s / T_l
solidus / liquidus and L the latent heat:

    H(T) = c_s T                                         T <= T_s          (solid)
    H(T) = H_s + c_m (T - T_s) + L (T - T_s)/(T_l - T_s)   T_s < T < T_l     (mushy)
    H(T) = H_l + c_l (T - T_l)                           T >= T_l          (liquid)

with H_s = c_s T_s and H_l = H_s + c_m (T_l - T_s) + L, so H is continuous and H = 0 at 0 deg C in
the solid. The solid fraction falls linearly from 1 at the solidus to 0 at the liquidus (the linear
freezing-range model, e.g. Stefanescu, "Science and Engineering of Casting Solidification", ch. 2),
so H is piecewise linear in T and the inversion T(H), f_s(H) is exact. A pure metal has
T_s = T_l: the mushy branch has zero width in T and H rises by L at the melting point, where
f_s = (H_l - H) / L. Conductivity in the freezing range is k = f_s k_s + (1 - f_s) k_l.

A material without a solidus and liquidus never changes phase: a liquid (for example a
hypothetical coolant) stays liquid, a mould material stays solid.

Temperature-dependent properties ([thermal] properties = "tables"): a material with a `table`
(a bundled one, taichi_cast/data/material_tables/, the sourced wwarriner tables, or a file of
the same tab-separated layout) takes c_p(T), k(T) and f_s(T) from it. H(T) is the integral of
c_p (an apparent heat capacity that holds the latent heat as its peak over the freezing range)
from the table's first temperature, exact for c_p linear between the table's temperatures
(trapezoids), and H is taken linear in T between those nodes, so its inverse T(H), f_s(H) is
exact on the same nodes (a search and one interpolation, `TableLaw`). Beyond the table, c_p is
held at its end values. Conduction exchanges H between pairs (eq. 24), so the scheme stays
conservative whatever k(T) is. Every law, constant or tabulated, can be written as such nodes
(`nodes()`), which is how the solver takes them when any material has a table.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

ABSOLUTE_ZERO_C = -273.15
NEVER_MELTS_C = 1.0e6      # solidus/liquidus given to mould materials: always on the solid branch
TABLE_DIR = Path(__file__).resolve().parent.parent / "data" / "material_tables"
BUNDLED_TABLES = ("a356", "wcb", "cf3mn", "silica_dry", "sand_const", "al_sand_htc",
                  "steel_sand_htc")
MAX_NODES = 512            # table temperatures kept per material (the solver searches them)


@dataclass(frozen=True)
class Material:
    name: str
    density: float                       # rho_0, kg/m^3 (of the liquid for melts)
    viscosity: float = 0.0               # mu of the liquid, Pa s (0 for mould materials)
    conductivity: float = 1.0            # k, W/m/K (of the liquid for melts)
    specific_heat: float = 1000.0        # c_p, J/kg/K (of the liquid for melts)
    conductivity_solid: float | None = None   # k_s; default = conductivity
    specific_heat_solid: float | None = None  # c_s; default = specific_heat
    liquidus: float | None = None        # deg C
    solidus: float | None = None         # deg C
    latent_heat: float = 0.0             # J/kg
    critical_solid_fraction: float = 0.25  # f_s at which a melt particle becomes rigid
    # total hemispherical emissivity of the melt's free surface ([thermal] free_surface_loss)
    emissivity: float = 0.0
    # c_p(T), k(T), f_s(T) from this table where [thermal] properties = "tables": a bundled name
    # (BUNDLED_TABLES) or a path to a file of the same layout
    table: str | None = None
    # volume lost from liquidus to solidus, 1 - rho_l(T_l) / rho_s(T_s) (0: none, not analysed)
    solidification_shrinkage: float = 0.0
    # f_s up to which liquid still flows to feed shrinkage (mass feeding); beyond it a region is
    # cut off (analysis/feeding.py)
    feeding_solid_fraction: float = 0.7
    # of a melt against its own vapour or air, N/m (sph.surface_tension; 0: not known)
    surface_tension: float = 0.0
    # a melt's contact angle on this mould material, degrees, up to CONTACT_ANGLE_MAX
    # (sph.surface_tension: the contact line force); None: the walls are not wetted (180
    # degrees by the sessile drop method, docs/validation.md), as aluminium and sand
    contact_angle: float | None = None
    sources: dict = field(default_factory=dict, compare=False)

    def with_overrides(self, **overrides) -> "Material":
        clean = {k: v for k, v in overrides.items() if v is not None}
        return replace(self, **clean)

    def as_dict(self) -> dict:
        d = asdict(self)
        d.pop("sources")
        return {k: v for k, v in d.items() if v is not None}

    @property
    def is_melt(self) -> bool:
        return self.viscosity > 0.0

    @property
    def solidifies(self) -> bool:
        return self.liquidus is not None

    def problems(self) -> list[str]:
        """What makes this material unusable, as 'key: reason, fix' strings."""
        out = []
        for key in ("density", "conductivity", "specific_heat", "conductivity_solid",
                    "specific_heat_solid"):
            v = getattr(self, key)
            if v is not None and not (v > 0 and math.isfinite(v)):
                out.append(f"{key} = {v}: must be a positive number (SI units)")
        if not self.viscosity >= 0:
            out.append(f"viscosity = {self.viscosity}: must be >= 0 Pa s")
        if not self.latent_heat >= 0:
            out.append(f"latent_heat = {self.latent_heat}: must be >= 0 J/kg")
        if not 0.0 <= self.emissivity <= 1.0:
            out.append(f"emissivity = {self.emissivity}: must be in [0, 1] (A356 melt 0.2)")
        if not 0.0 <= self.solidification_shrinkage < 0.5:
            out.append(f"solidification_shrinkage = {self.solidification_shrinkage}: the volume "
                       f"fraction lost from liquidus to solidus, in [0, 0.5) (A356 0.054)")
        if not 0.0 < self.feeding_solid_fraction <= 1.0:
            out.append(f"feeding_solid_fraction = {self.feeding_solid_fraction}: must be in "
                       f"(0, 1]; about 0.7 for mass feeding in aluminium alloys")
        if not 0.0 < self.critical_solid_fraction <= 1.0:
            out.append(f"critical_solid_fraction = {self.critical_solid_fraction}: must be in "
                       f"(0, 1]; about 0.2-0.3 for aluminium alloys")
        if not (self.surface_tension >= 0.0 and math.isfinite(self.surface_tension)):
            out.append(f"surface_tension = {self.surface_tension}: must be >= 0 N/m (A356 0.87)")
        if self.contact_angle is not None and not 0.0 < self.contact_angle <= CONTACT_ANGLE_MAX:
            out.append(f"contact_angle = {self.contact_angle}: the contact line force holds a "
                       f"melt's angle on the mould from 0 to {CONTACT_ANGLE_MAX:.0f} degrees "
                       f"(docs/validation.md); for a mould the melt does not wet (aluminium on "
                       f"sand, 140-160 degrees) leave it unset: the walls are then not wetted")
        if (self.liquidus is None) != (self.solidus is None):
            out.append("give both solidus and liquidus (equal for a pure metal), or neither")
        elif self.liquidus is not None:
            for key in ("liquidus", "solidus"):
                if getattr(self, key) <= ABSOLUTE_ZERO_C:
                    out.append(f"{key} = {getattr(self, key)} deg C is below absolute zero")
            if self.solidus > self.liquidus:
                out.append(f"solidus = {self.solidus} deg C is above liquidus = {self.liquidus} "
                           f"deg C: swap them (the solidus is the lower one)")
        return out


@dataclass(frozen=True)
class PhaseLaw:
    """The numbers of H(T) for one material as it is used (melt, or mould that never melts)."""
    c_s: float
    c_l: float
    c_m: float
    k_s: float
    k_l: float
    T_s: float
    T_l: float
    L: float

    @property
    def H_s(self) -> float:
        return self.c_s * self.T_s

    @property
    def H_l(self) -> float:
        return self.H_s + self.c_m * (self.T_l - self.T_s) + self.L

    @property
    def c_min(self) -> float:
        return min(self.c_s, self.c_l, self.c_m)

    @property
    def k_max(self) -> float:
        return max(self.k_s, self.k_l)


def phase_law(mat: Material, as_mould: bool = False) -> PhaseLaw:
    c_l = mat.specific_heat
    c_s = mat.specific_heat_solid or c_l
    k_l = mat.conductivity
    k_s = mat.conductivity_solid or k_l
    if as_mould:
        # a mould particle never melts here: the solid branch everywhere
        return PhaseLaw(c_s, c_s, c_s, k_s, k_s, NEVER_MELTS_C, NEVER_MELTS_C, 0.0)
    if not mat.solidifies:
        # a liquid that never freezes: the liquid branch above absolute zero
        return PhaseLaw(c_l, c_l, c_l, k_l, k_l, ABSOLUTE_ZERO_C, ABSOLUTE_ZERO_C, 0.0)
    return PhaseLaw(c_s, c_l, 0.5 * (c_s + c_l), k_s, k_l, mat.solidus, mat.liquidus,
                    mat.latent_heat)


def enthalpy(law: PhaseLaw, T):
    """H(T) in J/kg (numpy or float), the piecewise-linear law of the module docstring (a
    TableLaw: on its nodes)."""
    if isinstance(law, TableLaw):
        return _nodes_enthalpy(law, T)
    T = np.asarray(T, dtype=np.float64)
    width = law.T_l - law.T_s
    mushy_slope = law.c_m + (law.L / width if width > 0 else 0.0)
    H = np.where(T <= law.T_s, law.c_s * T,
                 np.where(T >= law.T_l, law.H_l + law.c_l * (T - law.T_l),
                          law.H_s + mushy_slope * (T - law.T_s)))
    return H


def temperature_and_solid_fraction(law: PhaseLaw, H):
    """The exact inverse of `enthalpy`: (T, f_s) from H (numpy)."""
    if isinstance(law, TableLaw):
        T, fs, _ = _nodes_state(law, H)
        return T, fs
    H = np.asarray(H, dtype=np.float64)
    H_s, H_l = law.H_s, law.H_l
    if H_l > H_s:
        liquid_frac = np.clip((H - H_s) / (H_l - H_s), 0.0, 1.0)
    else:
        liquid_frac = (H > H_s).astype(np.float64)
    T = np.where(H <= H_s, H / law.c_s,
                 np.where(H >= H_l, law.T_l + (H - H_l) / law.c_l,
                          law.T_s + liquid_frac * (law.T_l - law.T_s)))
    return T, 1.0 - liquid_frac


# Sources of the thermal values not in shared/reference.
_WATER = "liquid water at 20 C and ice at 0 C: CRC Handbook of Chemistry and Physics"
_EMISSIVITY_AL = ("liquid Al-rich alloys: normal spectral emissivity 0.31-0.40 at 940 nm (Brillo "
                  "et al. 2019, High Temp.-High Press. 48:5-6); a clean aluminium melt's total "
                  "emissivity is lower, an oxidised one higher: 0.2 taken")
_FEEDING = ("the end of mass feeding, f_s about 0.6-0.7 in Al alloys and steels (Campbell, "
            "'Castings', 2nd ed., ch. 7, the five feeding mechanisms); 0.7 taken")
_COHERENCY_AL = ("dendrite coherency of Al-Si alloys at f_s about 0.2-0.3 (Arnberg, Chai & "
                 "Backerud 1993, Mater. Sci. Eng. A 173:101)")

_SIGMA_AL = ("liquid aluminium with its oxide film: 0.865 N/m (Garcia-Cordovilla, Louis & Pamies "
             "1986, J. Mater. Sci. 21:2787; 1.05-1.1 N/m oxide-free, Sarou-Kanian et al. 2003, "
             "Int. J. Thermophys. 24:277); silicon lowers it a little (Kobatake, Brillo et al., "
             "'Surface tension of binary Al-Si liquid alloys'): 0.87 N/m taken, constant (the "
             "oxide changes it more than the temperature does)")
_SIGMA_STEEL = ("about 1.9 N/m for pure liquid iron at its melting point (Keene 1993, Int. Mater. "
                "Rev. 38:157), lowered by dissolved sulphur and oxygen to some 1.2-1.7 N/m in "
                "commercial steels (Su, Li & Mills 2005, J. Mater. Sci. 40:2201): 1.6 N/m taken")
# the largest contact angle the contact line force reaches (solver/capillary.py): measured
# within the 15 degrees of issue 31 at 60, 90 and 120, 18-24 short at 135, with the drop 16
# spacings across (benchmarks/sessile_drop.py; 10 short at 24)
CONTACT_ANGLE_MAX = 120.0
PRESETS: dict[str, Material] = {
    "water": Material(
        name="water", density=998.2, viscosity=1.002e-3, conductivity=0.598,
        specific_heat=4182.0, conductivity_solid=2.22, specific_heat_solid=2050.0,
        liquidus=0.0, solidus=0.0, latent_heat=333550.0, critical_solid_fraction=0.5,
        surface_tension=0.0728,
        sources={
            "surface_tension": _WATER + " (72.8 mN/m at 20 C)",
            "density, viscosity, conductivity, specific_heat": _WATER + " (IAPWS-95 values)",
            "conductivity_solid, specific_heat_solid, latent_heat (333.55 kJ/kg)": _WATER,
            "critical_solid_fraction": "not a measured value: ice is taken rigid at half frozen",
        },
    ),
    "a356": Material(
        name="a356", density=2398.8, viscosity=1.3e-3, conductivity=85.7,
        specific_heat=1160.0, conductivity_solid=169.8, specific_heat_solid=963.0,
        liquidus=615.49, solidus=557.28, latent_heat=389000.0, critical_solid_fraction=0.25,
        solidification_shrinkage=0.0541, feeding_solid_fraction=0.7, table="a356",
        emissivity=0.2, surface_tension=0.87,
        sources={
            "surface_tension": _SIGMA_AL,
            "density": "wwarriner a356.txt: 2398.8 kg/m3 liquid at 700 C",
            "viscosity": "1.0-1.4 mPa s for Al near Tm (review 'The viscosity of aluminium and its "
                         "alloys'); 1.3 mPa s A356 sand-casting configuration",
            "conductivity": "wwarriner a356.txt: 85.7 W/m/K liquid at 700 C",
            "conductivity_solid": "wwarriner a356.txt: 169.8 W/m/K at the solidus",
            "specific_heat": "wwarriner a356.txt: 1160 J/kg/K liquid 665-700 C",
            "specific_heat_solid": "SubsTech 356.0: 963 J/kg/K",
            "liquidus, solidus": "wwarriner a356.txt: 615.49 C (fs=0), 557.28 C (fs=1)",
            "latent_heat": "SubsTech 356.0: 3.89e5 J/kg",
            "critical_solid_fraction": _COHERENCY_AL,
            "emissivity": _EMISSIVITY_AL,
            "solidification_shrinkage": "wwarriner a356.txt: rho 2426.6 kg/m3 at the liquidus "
                                        "(615.49 C), 2565.5 at the solidus (557.28 C): 5.41 %",
            "feeding_solid_fraction": _FEEDING,
        },
    ),
    "wcb_steel": Material(
        name="wcb_steel", density=6957.0, viscosity=6.0e-3, conductivity=35.4,
        specific_heat=826.0, liquidus=1525.0, solidus=1480.0, latent_heat=185000.0,
        critical_solid_fraction=0.3, solidification_shrinkage=0.0412, feeding_solid_fraction=0.7,
        table="wcb", emissivity=0.4, surface_tension=1.6,
        sources={
            "surface_tension": _SIGMA_STEEL,
            "density, conductivity, specific_heat, liquidus, solidus":
                "wwarriner wcb.txt (liquid at 1600 C)",
            "conductivity_solid, specific_heat_solid": "taken equal to the liquid values: the "
                "reference gives only 67.9 W/m/K at 25 C, far from the solidus",
            "latent_heat": "integral of apparent cp in wwarriner wcb.txt (rough)",
            "viscosity": "about 5-6 mPa s for liquid carbon steel near its liquidus "
                         "(typical handbook value; no row in shared/reference)",
            "critical_solid_fraction": "not in the reference: 0.3, the upper end quoted for alloys",
            "emissivity": "liquid steel about 0.4 (typical handbook value for a melt surface; "
                          "no row in shared/reference)",
            "solidification_shrinkage": "wwarriner wcb.txt: rho 7017.7 kg/m3 at 1525 C, 7319.7 "
                                        "at 1480 C: 4.12 %",
            "feeding_solid_fraction": _FEEDING,
        },
    ),
    "grey_iron": Material(
        name="grey_iron", density=7000.0, viscosity=5.0e-3, conductivity=46.0,
        specific_heat=490.0, liquidus=1200.0, solidus=1150.0, latent_heat=270000.0,
        critical_solid_fraction=0.3,
        sources={
            "liquidus, solidus, latent_heat": "zhycasting.com HT200 grey iron",
            "conductivity, specific_heat": "makeitfrom.com Grey Cast Iron (room temperature), "
                                           "used for both phases",
            "density": "7500 kg/m3 solid at RT (makeitfrom.com) less about 7 % for the liquid",
            "viscosity": "about 5 mPa s for liquid cast iron (typical handbook value)",
            "critical_solid_fraction": "not in the reference: 0.3, the upper end quoted for alloys",
        },
    ),
    "silica_sand": Material(
        name="silica_sand", density=1520.0, conductivity=0.733, specific_heat=741.0,
        table="silica_dry",
        sources={"density, conductivity, specific_heat": "wwarriner silica_dry.txt at 24-25 C",
                 "table": "wwarriner silica_dry.txt: c_p 676 (1 C) - 1230 J/kg/K (2000 C)"},
    ),
    "h13_steel": Material(
        name="h13_steel", density=7800.0, conductivity=24.3, specific_heat=460.0,
        sources={
            "density": "ascforgings.com / SteelPro Group H13 (7.80 g/cc)",
            "conductivity": "SteelPro Group H13: 24.3 W/m/K at 215-475 C",
            "specific_heat": "SteelPro Group H13: 0.460 J/g/C",
        },
    ),
}

FLUID_PRESETS = tuple(k for k, m in PRESETS.items() if m.is_melt)
MOULD_PRESETS = tuple(PRESETS)


def preset(name: str) -> Material:
    return PRESETS[name]


# Default metal/mould interface heat-transfer coefficients, W/m^2/K, from the project's
# reference table (shared/reference/ihtc_summary.csv, with its sources): a mould of a preset
# (or a [materials] entry based on one) without mould.interface_htc gets these, instead of the
# perfect contact that chilled A356 on H13 to about 530 deg C, below its solidus, at first touch.
FERROUS_LIQUIDUS_C = 1000.0     # melts above this liquidus (steel, iron) take the steel rows
STEEL_SAND_HTC = ((1000.0, 104.0), (1200.0, 380.0), (1600.0, 940.0))   # (T deg C, h), wwarriner


def default_interface_htc(mould_preset: str | None, melt: Material) -> tuple[float | None, str]:
    """(h W/m^2/K, where it comes from) for a mould of preset `mould_preset` and this melt;
    (None, why) where the table has no row (perfect contact then)."""
    if mould_preset == "silica_sand":
        if melt.liquidus > FERROUS_LIQUIDUS_C:
            ts, hs = zip(*STEEL_SAND_HTC)
            h = float(np.interp(melt.liquidus, ts, hs))
            return h, (f"steel / sand at the melt's liquidus ({melt.liquidus:g} deg C): "
                       f"104 (T < 1000 C) -> 380 (1200 C) -> 940 (T >= 1600 C), wwarriner "
                       f"steel_sand_htc.txt")
        return 500.0, "Al alloy / sand, constant: wwarriner al_sand_const_htc.txt"
    if mould_preset == "h13_steel":
        return 1135.0, ("casting / permanent (coated metal) mould: SOLIDCast's suggested value "
                        "(an uncoated metal mould: about 5000, DoITPoMS)")
    return None, (f"no default for a mould of {mould_preset or 'a custom material'}: perfect "
                  f"contact (set mould.interface_htc)")


# ---------------------------------------------------------------- temperature-dependent tables
class TableError(ValueError):
    """A material table that cannot be used, with what to fix."""


def read_table(name: str, base: Path | None = None, columns=("cp", "k")) -> dict:
    """{prop: (T deg C, values)} from a tab-separated table of column pairs `<prop>_t`, `<prop>`
    (blank cells allowed): a bundled name (BUNDLED_TABLES) or a path (relative to `base`). Plain
    text parsed as numbers: opening a table never runs code."""
    path = TABLE_DIR / f"{name}.txt" if name in BUNDLED_TABLES else Path(name)
    if not path.is_absolute() and name not in BUNDLED_TABLES and base is not None:
        path = Path(base) / path
    if not path.is_file():
        raise TableError(f"material table '{name}': no such file ({path}); give one of the "
                         f"bundled {', '.join(BUNDLED_TABLES)} or the path of a tab-separated "
                         f"table with columns cp_t, cp, k_t, k, fs_t, fs (deg C, SI)")
    lines = [ln.rstrip("\n").split("\t") for ln in path.read_text().splitlines() if ln.strip()]
    header = [h.strip() for h in lines[0]]
    out = {}
    for j, col in enumerate(header):
        if not col.endswith("_t") or col[:-2] not in header:
            continue
        prop, jv = col[:-2], header.index(col[:-2])
        rows = []
        for r, cells in enumerate(lines[1:], start=2):
            a = cells[j].strip() if j < len(cells) else ""
            b = cells[jv].strip() if jv < len(cells) else ""
            if not a and not b:
                continue
            try:
                rows.append((float(a), float(b)))
            except ValueError:
                raise TableError(f"material table {path.name}, line {r}: '{a}' / '{b}' in "
                                 f"{col} / {prop} is not a number") from None
        T, v = (np.array(c, np.float64) for c in zip(*rows)) if rows else (np.zeros(0),) * 2
        if len(T) < 2 or np.any(np.diff(T) < 0):
            raise TableError(f"material table {path.name}: {col} needs two or more temperatures "
                             f"in increasing order")
        out[prop] = (T, v)
    missing = [c for c in columns if c not in out]
    if missing:
        raise TableError(f"material table {path.name} has no {' / '.join(missing)} column "
                         f"({', '.join(c + '_t, ' + c for c in missing)}): it gives "
                         f"{', '.join(out) or 'none'}")
    return out


@dataclass(frozen=True)
class TableLaw:
    """H(T) on nodes (module docstring): T non-decreasing, H increasing, f_s and k at the
    nodes, c_lo / c_hi the heat capacities beyond the first / last node."""
    T: tuple
    H: tuple
    fs: tuple
    k: tuple
    c_lo: float
    c_hi: float

    def nodes(self) -> "TableLaw":
        return self

    # the constant law's names, for what reads one (nominal: the solver reads the nodes)
    @property
    def c_s(self) -> float:
        """The solid's heat capacity at the solidus (the slope of H on the segment ending
        there): what the recorded cooling rate, -dH/dt / c_s, divides by (Niyama)."""
        T, H = np.asarray(self.T), np.asarray(self.H)
        k = int(np.searchsorted(T, self.T_s, side="left"))
        while k > 0 and T[k] - T[k - 1] <= 0:
            k -= 1
        if k == 0:
            return self.c_lo
        return float((H[k] - H[k - 1]) / (T[k] - T[k - 1]))

    @property
    def c_l(self) -> float:
        return self.c_hi

    @property
    def k_s(self) -> float:
        return float(self.k[0])

    @property
    def k_l(self) -> float:
        return float(self.k[-1])

    @property
    def T_s(self) -> float:           # solidus: the highest node still fully solid
        fs = np.asarray(self.fs)
        solid = np.nonzero(fs >= 1.0)[0]
        return float(self.T[solid[-1]]) if len(solid) else ABSOLUTE_ZERO_C

    @property
    def T_l(self) -> float:           # liquidus: the lowest node fully liquid
        fs = np.asarray(self.fs)
        liquid = np.nonzero(fs <= 0.0)[0]
        return float(self.T[liquid[0]]) if len(liquid) else NEVER_MELTS_C

    @property
    def H_s(self) -> float:
        return float(enthalpy(self, self.T_s))

    @property
    def H_l(self) -> float:
        return float(enthalpy(self, self.T_l))

    @property
    def c_min(self) -> float:
        T, H = np.asarray(self.T), np.asarray(self.H)
        dT = np.diff(T)
        slopes = np.diff(H)[dT > 0] / dT[dT > 0]
        return float(min([self.c_lo, self.c_hi, *slopes]))

    @property
    def k_max(self) -> float:
        return float(np.max(self.k))


def table_law(mat: Material, as_mould: bool = False, base: Path | None = None) -> TableLaw:
    """The nodes of `mat`'s table (read_table): every table temperature of cp, k and (for a
    melt) fs, at most MAX_NODES of them; a mould never melts (f_s = 1 throughout)."""
    tab = read_table(mat.table, base)
    cp_T, cp = tab["cp"]
    k_T, k = tab["k"]
    solidifies = mat.solidifies and not as_mould and "fs" in tab
    parts = [cp_T, k_T] + ([tab["fs"][0]] if solidifies else [])
    T = np.unique(np.concatenate(parts))
    if len(T) > MAX_NODES:                  # thin evenly, keeping both ends
        T = T[np.unique(np.linspace(0, len(T) - 1, MAX_NODES).round().astype(int))]
    c = np.interp(T, cp_T, cp)
    if np.any(c <= 0):
        raise TableError(f"material table '{mat.table}': cp must be positive")
    H = np.concatenate([[0.0], np.cumsum(0.5 * (c[1:] + c[:-1]) * np.diff(T))]) + c[0] * T[0]
    fs = (np.interp(T, *tab["fs"]) if solidifies else
          np.full(len(T), 1.0 if (as_mould or mat.solidifies) else 0.0))
    if solidifies and np.any(np.diff(fs) > 1e-12):
        raise TableError(f"material table '{mat.table}': fs must not rise with temperature")
    return TableLaw(tuple(T), tuple(H), tuple(np.clip(fs, 0.0, 1.0)),
                    tuple(np.interp(T, k_T, k)), float(c[0]), float(c[-1]))


def material_law(mat: Material, tables: bool, as_mould: bool = False):
    """The H(T) law a run gives `mat`: its table's (TableLaw) where [thermal] properties =
    "tables" and it has one, else the constant law (PhaseLaw). A table that cannot be used
    raises TableError."""
    if tables and mat.table:
        return table_law(mat, as_mould=as_mould)
    return phase_law(mat, as_mould=as_mould)


def law_nodes(law) -> TableLaw:
    """Any law as nodes: a TableLaw as it is; the constant law (PhaseLaw) exactly, as the
    piecewise-linear H(T) it is (solidus and liquidus nodes, c_s below, c_l above; a pure metal
    two nodes at one temperature)."""
    if isinstance(law, TableLaw):
        return law
    T = (law.T_s, law.T_l)
    H = (law.H_s, law.H_l)
    if law.T_s >= NEVER_MELTS_C or law.T_l <= ABSOLUTE_ZERO_C or law.H_l <= law.H_s:
        # never changes phase: one straight line through (0, 0)
        fs = 1.0 if law.T_s >= NEVER_MELTS_C else 0.0
        c = law.c_s if fs == 1.0 else law.c_l
        return TableLaw((0.0, 1.0), (0.0, c), (fs, fs), (law.k_s if fs else law.k_l,) * 2, c, c)
    return TableLaw(T, H, (1.0, 0.0), (law.k_s, law.k_l), law.c_s, law.c_l)


def _nodes_enthalpy(law: TableLaw, T):
    T = np.asarray(T, dtype=np.float64)
    Tn, Hn = np.asarray(law.T), np.asarray(law.H)
    # the last node at or below T (the liquid side of a pure metal's two nodes at T_m)
    i = np.clip(np.searchsorted(Tn, T, side="right") - 1, 0, len(Tn) - 2)
    w = np.where(Tn[i + 1] > Tn[i], (T - Tn[i]) / np.where(Tn[i + 1] > Tn[i],
                                                           Tn[i + 1] - Tn[i], 1.0), 1.0)
    H = Hn[i] + w * (Hn[i + 1] - Hn[i])
    H = np.where(T < Tn[0], Hn[0] + law.c_lo * (T - Tn[0]), H)
    return np.where(T > Tn[-1], Hn[-1] + law.c_hi * (T - Tn[-1]), H)


def _nodes_state(law: TableLaw, H):
    """(T, f_s, k) from H on the nodes: the exact inverse of _nodes_enthalpy."""
    H = np.asarray(H, dtype=np.float64)
    Tn, Hn = np.asarray(law.T), np.asarray(law.H)
    fsn, kn = np.asarray(law.fs), np.asarray(law.k)
    i = np.clip(np.searchsorted(Hn, H, side="right") - 1, 0, len(Hn) - 2)
    w = np.clip((H - Hn[i]) / (Hn[i + 1] - Hn[i]), 0.0, 1.0)
    T = Tn[i] + w * (Tn[i + 1] - Tn[i])
    fs = fsn[i] + w * (fsn[i + 1] - fsn[i])
    k = kn[i] + w * (kn[i + 1] - kn[i])
    T = np.where(H < Hn[0], Tn[0] + (H - Hn[0]) / law.c_lo, T)
    T = np.where(H > Hn[-1], Tn[-1] + (H - Hn[-1]) / law.c_hi, T)
    return T, fs, k
