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
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np

ABSOLUTE_ZERO_C = -273.15
NEVER_MELTS_C = 1.0e6      # solidus/liquidus given to mould materials: always on the solid branch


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
    # volume lost from liquidus to solidus, 1 - rho_l(T_l) / rho_s(T_s) (0: none, not analysed)
    solidification_shrinkage: float = 0.0
    # f_s up to which liquid still flows to feed shrinkage (mass feeding); beyond it a region is
    # cut off (analysis/feeding.py)
    feeding_solid_fraction: float = 0.7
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
        if not 0.0 <= self.solidification_shrinkage < 0.5:
            out.append(f"solidification_shrinkage = {self.solidification_shrinkage}: the volume "
                       f"fraction lost from liquidus to solidus, in [0, 0.5) (A356 0.054)")
        if not 0.0 < self.feeding_solid_fraction <= 1.0:
            out.append(f"feeding_solid_fraction = {self.feeding_solid_fraction}: must be in "
                       f"(0, 1]; about 0.7 for mass feeding in aluminium alloys")
        if not 0.0 < self.critical_solid_fraction <= 1.0:
            out.append(f"critical_solid_fraction = {self.critical_solid_fraction}: must be in "
                       f"(0, 1]; about 0.2-0.3 for aluminium alloys")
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
    """H(T) in J/kg (numpy or float), the piecewise-linear law of the module docstring."""
    import numpy as np
    T = np.asarray(T, dtype=np.float64)
    width = law.T_l - law.T_s
    mushy_slope = law.c_m + (law.L / width if width > 0 else 0.0)
    H = np.where(T <= law.T_s, law.c_s * T,
                 np.where(T >= law.T_l, law.H_l + law.c_l * (T - law.T_l),
                          law.H_s + mushy_slope * (T - law.T_s)))
    return H


def temperature_and_solid_fraction(law: PhaseLaw, H):
    """The exact inverse of `enthalpy`: (T, f_s) from H (numpy)."""
    import numpy as np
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
_FEEDING = ("the end of mass feeding, f_s about 0.6-0.7 in Al alloys and steels (Campbell, "
            "'Castings', 2nd ed., ch. 7, the five feeding mechanisms); 0.7 taken")
_COHERENCY_AL = ("dendrite coherency of Al-Si alloys at f_s about 0.2-0.3 (Arnberg, Chai & "
                 "Backerud 1993, Mater. Sci. Eng. A 173:101)")

PRESETS: dict[str, Material] = {
    "water": Material(
        name="water", density=998.2, viscosity=1.002e-3, conductivity=0.598,
        specific_heat=4182.0, conductivity_solid=2.22, specific_heat_solid=2050.0,
        liquidus=0.0, solidus=0.0, latent_heat=333550.0, critical_solid_fraction=0.5,
        sources={
            "density, viscosity, conductivity, specific_heat": _WATER + " (IAPWS-95 values)",
            "conductivity_solid, specific_heat_solid, latent_heat (333.55 kJ/kg)": _WATER,
            "critical_solid_fraction": "not a measured value: ice is taken rigid at half frozen",
        },
    ),
    "a356": Material(
        name="a356", density=2398.8, viscosity=1.3e-3, conductivity=85.7,
        specific_heat=1160.0, conductivity_solid=169.8, specific_heat_solid=963.0,
        liquidus=615.49, solidus=557.28, latent_heat=389000.0, critical_solid_fraction=0.25,
        solidification_shrinkage=0.0541, feeding_solid_fraction=0.7,
        sources={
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
            "solidification_shrinkage": "wwarriner a356.txt: rho 2426.6 kg/m3 at the liquidus "
                                        "(615.49 C), 2565.5 at the solidus (557.28 C): 5.41 %",
            "feeding_solid_fraction": _FEEDING,
        },
    ),
    "wcb_steel": Material(
        name="wcb_steel", density=6957.0, viscosity=6.0e-3, conductivity=35.4,
        specific_heat=826.0, liquidus=1525.0, solidus=1480.0, latent_heat=185000.0,
        critical_solid_fraction=0.3, solidification_shrinkage=0.0412, feeding_solid_fraction=0.7,
        sources={
            "density, conductivity, specific_heat, liquidus, solidus":
                "wwarriner wcb.txt (liquid at 1600 C)",
            "conductivity_solid, specific_heat_solid": "taken equal to the liquid values: the "
                "reference gives only 67.9 W/m/K at 25 C, far from the solidus",
            "latent_heat": "integral of apparent cp in wwarriner wcb.txt (rough)",
            "viscosity": "about 5-6 mPa s for liquid carbon steel near its liquidus "
                         "(typical handbook value; no row in shared/reference)",
            "critical_solid_fraction": "not in the reference: 0.3, the upper end quoted for alloys",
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
        sources={"density, conductivity, specific_heat": "wwarriner silica_dry.txt at 24-25 C"},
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
