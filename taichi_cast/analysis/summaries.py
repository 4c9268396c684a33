"""The numbers of run.json: fill, solidification, outflow, stages and the enthalpy balance.

Each is a function of the arrays and numbers handed in (the Simulation reads its fields and
passes them); none keeps state.
"""
from __future__ import annotations

import numpy as np

from ..kinds import FLUID, FROZEN, MELT_KINDS, WALL
from .feeding_report import _cells


# ----------------------------------------------------------- mass and enthalpy
def thermal_mass(kind: np.ndarray, mass: np.ndarray, material: np.ndarray,
                 rho_thermal: np.ndarray, dx: float, dim: int) -> np.ndarray:
    """Per particle the mass that carries its enthalpy, kg (per metre in 2D): its own mass
    (float64) for melt, rho_mould dx^d for a mould particle (rho_thermal: per material)."""
    return np.where(kind == WALL, rho_thermal[material] * dx ** dim, mass)


def total_enthalpy(H: np.ndarray, m: np.ndarray, kind: np.ndarray, mould_thermal: bool) -> float:
    """sum_i m_i H_i over melt and (when the mould conducts heat) mould, J (J/m in 2D)."""
    if not mould_thermal:
        m = np.where(kind == WALL, 0.0, m)
    return float(np.sum(m * H))


def enthalpy_balance(now: float, initial: float, exterior: float, inflow: float,
                     free_surface: float = 0.0) -> dict:
    """Enthalpy now against the start, plus what crossed the mould's outer surface, what the
    melt's free surfaces gave the air (thermal.free_surface_loss) and what the inlet brought
    in."""
    err = now - initial - exterior - inflow - free_surface
    scale = max(abs(initial) + abs(inflow), 1e-300)
    return {"initial_J": initial, "now_J": now, "through_exterior_J": exterior,
            "through_free_surface_J": free_surface,
            "poured_in_J": inflow, "imbalance_J": err, "imbalance_relative": err / scale}


def melt_mass(mass: np.ndarray, kind: np.ndarray) -> float:
    """Mass of the melt in play: liquid, frozen and in the inlet buffer."""
    return float(mass[np.isin(kind, MELT_KINDS)].astype(np.float64).sum())


# ----------------------------------------------------------- outflow
def outflow_summary(names: list[str], count: np.ndarray, mass: np.ndarray, heat: np.ndarray,
                    mass_speed: np.ndarray, first: np.ndarray) -> dict:
    """What left through each outlet and over the top (one entry per name, in the tallies'
    order): particles, mass, the heat it carried, its mean speed on leaving (mass-weighted,
    from the tally of mass x speed) and when the first melt left (-1 in `first`: never)."""
    out = {}
    for k, name in enumerate(names):
        out[name] = {"particles": int(count[k]), "mass_kg": float(mass[k]),
                     "enthalpy_J": float(heat[k]),
                     "mean_speed_m_s": float(mass_speed[k] / mass[k]) if mass[k] > 0 else None,
                     "first_s": float(first[k]) if first[k] >= 0 else None}
    return out


# ----------------------------------------------------------- fill
def pour_ended_by(*, fill_time: float | None, fill_reason: str | None, plan,
                  pour_stopped_at: float | None, pool_exhausted_at: float | None,
                  heat_only_reason: str | None, pourer_ended_by: str | None = None) -> str | None:
    """Why the pour ended, for `fill.ended_by`: the fill (threshold, cup or basin full), the
    pourer (the cavity's capacity poured, the basin standing full: solver/pour.py), the pool of
    particles running out, the inlet's own stop (time or mass), the flow stopping (heat-only
    stage), or the run's end while it still poured ("end_time"). None without a pour."""
    if plan is None:
        return None
    if pourer_ended_by is not None and pour_stopped_at is not None:
        return pourer_ended_by
    if fill_time is not None:
        return fill_reason
    if pool_exhausted_at is not None:
        return "pool exhausted"
    if pour_stopped_at is not None:
        return {"time": "inlet stop_time", "mass": "inlet stop_mass"}.get(
            plan.stop, f"flow stopped ({heat_only_reason})")
    return "end_time"


def fill_by_volume(x: np.ndarray, kind: np.ndarray, mass: np.ndarray, rho: np.ndarray, *,
                   cavity: np.ndarray, origin: np.ndarray, dx: float) -> float:
    """The melt (liquid and frozen) in the cavity's cells, at its own density (sum m / rho),
    over the cavity's volume: with melt at rho0 the same as the fill by mass; melt poured too
    thin fills more by volume than by mass. Points outside the lattice or not finite (a run
    stopped for NaN) count for nothing."""
    _, flat = _cells(x, origin, dx, cavity.shape)
    melt = np.isin(kind, (FLUID, FROZEN)) & (flat >= 0)
    melt[melt] = cavity.ravel()[flat[melt]]
    vol = mass[melt].astype(np.float64) / rho[melt]
    return float(vol.sum() / (cavity.sum() * dx ** cavity.ndim))


def fill_summary(*, fill_fraction: float, fill_time: float | None, fill_reason: str | None,
                 cavity: np.ndarray, dx: float, dim: int, history: list, plan=None,
                 emitted: int = 0, behind_inlet: int = 0, pour_stopped_at: float | None = None,
                 pool_exhausted_at: float | None = None, nominal_gate_area: float | None = None,
                 plunger_travel: float = 0.0, shot_history: list | None = None,
                 heat_only_reason: str | None = None, cup: bool = False,
                 by_volume: float | None = None, pourer: dict | None = None) -> dict:
    """Pour and fill numbers for run.json. plan: the inlet plan (None without a pour);
    nominal_gate_area, plunger_travel, shot_history: for a die-casting shot; cup: the opening
    is wider than the inlet's stream (the cup-full rule applies); behind_inlet: emitted
    particles still in the buffer, behind the inlet plane (poured, not yet entered);
    by_volume: the melt's volume at its density in the cavity over the cavity's; pourer: the
    regulated pour's record (solver/pour.py: ended_by, throttle, rate history)."""
    pourer = pourer or {}
    # without a pour or a shot the melt is where the case put it (a released block): a fill
    # fraction and fill time are kept for the record but mean nothing and are not shown
    out = {"applies": plan is not None,
           "fill_fraction": fill_fraction, "fill_fraction_by_mass": fill_fraction,
           "fill_fraction_by_volume": by_volume, "fill_time_s": fill_time,
           "filled": fill_time is not None, "filled_by": fill_reason,
           "ended_by": pour_ended_by(fill_time=fill_time, fill_reason=fill_reason, plan=plan,
                                     pour_stopped_at=pour_stopped_at,
                                     pool_exhausted_at=pool_exhausted_at,
                                     heat_only_reason=heat_only_reason,
                                     pourer_ended_by=pourer.get("ended_by")),
           "cavity_volume_m3": float(cavity.sum()) * dx ** dim,
           "history": history}
    if plan is not None:
        out["cup_full_rule"] = bool(cup)
        out.update({
            "particles_emitted": emitted, "pool": plan.pool,
            "mass_poured_kg": emitted * plan.particle_mass,
            # what has crossed the inlet plane: the poured mass less the buffer behind it
            "mass_entered_kg": (emitted - behind_inlet) * plan.particle_mass,
            "inlet_points": plan.points, "inlet_speed_m_s": plan.speed,
            "inlet_area": plan.gate_area,
            "mass_flow_rate_kg_s": plan.mass_flow_rate,
            "pour_stopped_s": pour_stopped_at,
            "pool_exhausted_s": pool_exhausted_at})
        if pourer:
            out["pourer"] = pourer
        if plan.shot is not None:
            shot = plan.shot
            out["shot"] = {
                "plunger_area": shot.plunger_area(dim), "gate_area_lattice": plan.gate_area,
                "gate_area_nominal": nominal_gate_area, "gate_ratio": plan.gate_ratio,
                "gate_ratio_nominal": shot.plunger_area(dim) / nominal_gate_area,
                "plunger_travel_m": plunger_travel,
                "history": shot_history}
    return out


# ----------------------------------------------------------- solidification
def solidification_summary(snap: dict, *, thermal_active: bool, solidifying: bool,
                           heat_only_since: float | None, heat_only_reason: str | None,
                           kinetic_energy_discarded, momentum_frozen: np.ndarray,
                           enthalpy: dict, last_fraction: float = 0.02) -> dict:
    """Headline thermal results from a snapshot: time to full solidification and where the
    melt froze last (the last `last_fraction` of the melt mass to reach f_s = 1)."""
    melt = np.isin(snap["kind"], MELT_KINDS)
    t_solid = snap["t_solid"][melt].astype(np.float64)
    out = {
        "thermal_active": thermal_active,
        "all_solid": bool(np.all(t_solid >= 0)) if solidifying else False,
        "solid_fraction_mean": float(np.average(snap["fs"][melt], weights=snap["mass"][melt])),
        "frozen_particles": int(np.sum(snap["kind"] == FROZEN)),
        "heat_only_since_s": heat_only_since,
        "heat_only_reason": heat_only_reason,
        "kinetic_energy_discarded_J": kinetic_energy_discarded,
        "momentum_given_to_mould": [float(v) for v in momentum_frozen],
        "enthalpy": enthalpy,
        "melt_temperature": {"min": float(snap["T"][melt].min()),
                             "mean": float(np.average(snap["T"][melt],
                                                      weights=snap["mass"][melt])),
                             "max": float(snap["T"][melt].max())},
    }
    if out["all_solid"]:
        order = np.argsort(t_solid)
        x = snap["x"][melt][order]
        m = snap["mass"][melt][order].astype(np.float64)
        last = np.cumsum(m[::-1]) <= last_fraction * m.sum()
        last[0] = True
        xl = x[::-1][last]
        out["time_to_full_solidification_s"] = float(t_solid.max())
        out["last_to_freeze"] = {"mass_fraction": last_fraction, "particles": int(last.sum()),
                                 "centroid_m": [float(v) for v in xl.mean(axis=0)],
                                 "bbox_m": [[float(v) for v in xl.min(axis=0)],
                                            [float(v) for v in xl.max(axis=0)]]}
    return out


# ----------------------------------------------------------- stages
def stage_stats(*, steps: int, flow_steps: int, t: float, heat_only_since: float | None,
                stage_wall: dict, heat_every: int, dt_heat: float) -> dict:
    """Steps, wall time and simulated time per stage (flow, heat-only)."""
    heat_steps = steps - flow_steps
    t_switch = heat_only_since if heat_only_since is not None else t
    stats = {"flow": {"steps": flow_steps, "wall_s": stage_wall["flow"],
                      "simulated_s": t_switch},
             "heat": {"steps": heat_steps, "wall_s": stage_wall["heat"],
                      "simulated_s": t - t_switch if heat_only_since is not None else 0.0},
             "heat_every": heat_every, "diffusion_dt_s": dt_heat}
    for st in ("flow", "heat"):
        d = stats[st]
        if d["steps"]:
            d["mean_dt_s"] = d["simulated_s"] / d["steps"]
            d["wall_s_per_step"] = d["wall_s"] / d["steps"]
            d["simulated_s_per_wall_s"] = d["simulated_s"] / max(d["wall_s"], 1e-12)
    return stats
