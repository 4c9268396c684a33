"""Surface tension of the melt (issue 31): the continuum surface force on its free surface
(solver/capillary.py, docs/model.md "Surface tension") against the Laplace pressure,
and the inputs it needs. The oscillating droplet, the 3D droplet and the drop at rest at the
melt's own viscosity are in benchmarks/surface_tension.py (docs/validation.md)."""
import math

import numpy as np
import pytest

from physics_cases import droplet, droplet_laplace, droplet_radius, sessile_drop, sessile_settle
from taichi_cast.case import case_from_dict
from taichi_cast.case.materials import PRESETS
from taichi_cast.errors import CaseError
from taichi_cast.setup.resolve import resolve
from taichi_cast.simulation import Simulation


def _pool(surface_tension=True, material="a356", walls="box", gravity=None):
    data = {
        "schema": 1, "name": "pool", "dim": 2, "end_time": 0.01,
        "domain": {"lower": [0, 0], "upper": [0.02, 0.02], "walls": walls},
        "sph": {"spacing": 0.001, "surface_tension": surface_tension},
        "materials": {"plain_melt": {"density": 2400.0, "viscosity": 1e-3}},
        "fluid": [{"material": material, "lower": [0, 0], "upper": [0.01, 0.01],
                   "temperature": 700.0}],
    }
    if gravity is not None:
        data["gravity"] = gravity
    return case_from_dict(data)


def test_the_presets_carry_a_sourced_surface_tension():
    for name, sigma in (("a356", 0.87), ("wcb_steel", 1.6), ("water", 0.0728)):
        m = PRESETS[name]
        assert m.surface_tension == sigma
        assert any("surface_tension" in key for key in m.sources), name


def test_surface_tension_needs_each_melts_value():
    # a melt with no surface tension: the error names the material, the key and the way out
    with pytest.raises(CaseError, match=r"materials\.plain_melt has no surface_tension.*"
                                        r"sph\.surface_tension = false"):
        resolve(_pool(material="plain_melt"))
    assert resolve(_pool()).surface_tension
    assert not resolve(_pool(surface_tension=False, material="plain_melt")).surface_tension
    with pytest.raises(CaseError, match="surface_tension"):
        case_from_dict({"schema": 1, "name": "x", "dim": 2, "end_time": 0.1,
                        "domain": {"lower": [0, 0], "upper": [1, 1]}, "sph": {"spacing": 0.01},
                        "materials": {"m": {"base": "a356", "surface_tension": -1.0}},
                        "fluid": [{"material": "m", "lower": [0, 0], "upper": [0.1, 0.1],
                                   "temperature": 700.0}]})


def test_the_capillary_limit_and_speed_enter_the_resolved_numbers():
    res = resolve(_pool(walls="none"))
    m = PRESETS["a356"]
    # Brackbill et al. (1992): 0.25 sqrt(rho h^3 / (2 pi sigma))
    assert res.dt_capillary == pytest.approx(
        0.25 * math.sqrt(m.density * res.h0 ** 3 / (2 * math.pi * m.surface_tension)))
    # a droplet with nothing to fall: the sound speed from the capillary speed sqrt(sigma/rho h)
    quiet = _pool(walls="none", gravity=[0.0, 0.0])
    assert resolve(quiet).max_expected_speed == pytest.approx(
        math.sqrt(m.surface_tension / (m.density * res.h0)))


def test_laplace_pressure_of_a_2d_droplet():
    """A square of A356 pulls itself into a disc of 12 spacings' radius; inside, the pressure
    is sigma / R (the Laplace jump of a free surface with nothing outside it). Measured at 8,
    12 and 16 spacings: 0.99, 0.97, 0.97 of it (benchmarks/surface_tension.py). The spurious
    currents at the end: 0.01 m/s, against a capillary speed sqrt(sigma / (rho R)) of 0.25."""
    end = 0.05
    sim = Simulation(droplet(12.0, dim=2, end_time=end))
    R = droplet_radius(sim)
    ratio, _, speeds = droplet_laplace(sim, end)
    print(f"R = {R / sim.res.dx:.2f} dx: p_inside / (sigma / R) = {ratio:.3f}, "
          f"largest speed {speeds.max():.4f} m/s")
    assert abs(ratio - 1.0) < 0.08
    assert speeds.max() < 0.03
    # the steps: the sound speed's, none the capillary limit's (it is 10x longer here)
    bounds = sim.reports.time_step_bounds()
    assert bounds["mostly"] == "sound_speed" and bounds["bound_by"]["capillary"] == 0


def test_the_memory_estimate_counts_the_surface_tensions_members():
    """The set-up's memory check (setup/resolve.estimate) counts the unit normal and curvature
    that the surface tension adds to each particle: the state (twice, for sorting) and the work
    struct, as solver/fields.py lays them out in 3D."""
    import taichi as ti

    from taichi_cast.memory import SURFACE_TENSION_BYTES
    from taichi_cast.setup.resolve import estimate

    def member_bytes(struct_type):
        total = 0
        for dtype in struct_type.members.values():
            words = getattr(dtype, "n", 1) * getattr(dtype, "m", 1)
            total += words * (8 if getattr(dtype, "dtype", dtype) in (ti.f64, ti.i64) else 4)
        return total

    per_particle = {}
    for on in (False, True):
        f = Simulation(droplet(2.0, dim=3, surface_tension=on)).fields
        per_particle[on] = 2 * member_bytes(f.state_t) + member_bytes(f.work_t)
    assert per_particle[True] - per_particle[False] == SURFACE_TENSION_BYTES
    case = droplet(2.0, dim=3)
    plain = droplet(2.0, dim=3, surface_tension=False)
    n = estimate(case)["particles_fluid"]
    added = estimate(case)["memory_bytes"] - estimate(plain)["memory_bytes"]
    assert added == n * SURFACE_TENSION_BYTES


def test_the_contact_angle_comes_from_the_mould_material():
    assert resolve(sessile_drop(90.0)).contact_angle == 90.0
    # sand, as aluminium does not wet it: no angle, the walls are not wetted
    assert resolve(sessile_drop(None)).contact_angle is None
    # an angle the contact line force does not reach: the error names it and the way out
    with pytest.raises(CaseError, match=r"contact_angle = 150.0.*0 to 120 degrees.*leave it unset"):
        resolve(sessile_drop(150.0))


@pytest.mark.slow
def test_a_drop_on_a_plate_settles_to_its_contact_angle():
    """A square of A356 on a plate wetted at 90 degrees settles to the Young-Laplace drop of
    that angle: its base and its height each give the angle within 15 degrees (measured 92.6
    and 85.8 at 16 spacings; benchmarks/sessile_drop.py has 60-150)."""
    by_base, by_height, _, _, spread, _ = sessile_settle(90.0, end_time=0.15, samples=15)
    print(f"90 degrees asked: {by_base:.1f} from the base, {by_height:.1f} from the height")
    assert abs(by_base - 90.0) < 15.0 and abs(by_height - 90.0) < 15.0
    assert spread[1] < 0.25e-3                      # at rest: its height moves by under dx / 2
