"""Pressure die casting: the shot profile drives the gate (inflow.py, case.Shot)."""
import numpy as np
import pytest

from taichi_cast.case import case_from_dict
from taichi_cast.errors import CaseError
from taichi_cast.kinds import FLUID, INLET
from taichi_cast.setup.resolve import resolve
from taichi_cast.simulation import Simulation

DX = 0.001
GATE = 0.004            # m, the gate (inlet) width in 2D
PLUNGER = 0.020         # m, the shot sleeve's width in 2D (area per metre of depth)


def shot_case(profile, profile_by="time", end_time=0.018, **sph):
    return {
        "schema": 1, "name": "shot", "dim": 2, "end_time": end_time,
        "domain": {"lower": [0, 0], "upper": [0.06, 0.02]},
        "sph": {"spacing": DX, **sph},
        "inlet": {"shape": "rectangle", "centre": [0.004, 0.01], "normal": [1.0, 0.0],
                  "size": [GATE], "material": "a356", "temperature": 700.0, "stop": "time",
                  "stop_time": end_time,
                  "shot": {"plunger_diameter": PLUNGER, "profile": profile,
                           "profile_by": profile_by}},
        "thermal": {"enabled": False},
    }


def test_profile_interpolates_and_holds_its_ends():
    from taichi_cast.case import Shot
    shot = Shot(plunger_diameter=0.05, profile=[[0.0, 0.2], [0.1, 0.2], [0.12, 4.0]])
    assert shot.plunger_speed(0.05) == 0.2
    assert shot.plunger_speed(0.11) == pytest.approx(2.1)
    assert shot.plunger_speed(1.0) == 4.0
    assert shot.plunger_area(3) == pytest.approx(np.pi * 0.05 ** 2 / 4)
    assert shot.plunger_area(2) == 0.05


def test_switch_at_the_prescribed_position_and_gate_speed_from_the_area_ratio():
    """Slow phase 0.1 m/s until the plunger has travelled 1 mm (t = 10 ms), then 1 m/s: the melt
    crosses the gate at 5 x plunger speed (plunger 20 mm / gate 4 mm). Measured on the particles:
    the buffer's speed and the liquid's just past the gate, and the mass flow."""
    v_slow, v_fast, s_switch = 0.1, 1.0, 0.001
    case = case_from_dict(shot_case([[0.0, v_slow], [s_switch, v_slow], [s_switch + 1e-5, v_fast]],
                                    profile_by="position"))
    sim = Simulation(case)
    ratio = PLUNGER / GATE
    assert sim.inlet.gate_ratio == pytest.approx(ratio)     # the 4 lattice columns are the gate
    times, buffer_speed = [], []
    samples = {}
    rho0 = case.material("a356").density
    mass_at = {}
    for t in np.arange(0.0005, 0.0181, 0.0005):
        sim.advance_to(float(t))
        snap = sim.snapshot()
        inl = snap["kind"] == INLET
        times.append(sim.t)
        buffer_speed.append(float(snap["v"][inl, 0].mean()) if inl.any() else 0.0)
        mass_at[round(float(t), 4)] = sim.reports.emitted * sim.inlet.particle_mass
        # the liquid within 3 spacings past the gate plane, in the gate's columns
        near = ((snap["kind"] == FLUID) & (snap["x"][:, 0] > 0.004) & (snap["x"][:, 0] < 0.007)
                & (np.abs(snap["x"][:, 1] - 0.01) < 0.5 * GATE))
        samples[round(float(t), 4)] = float(snap["v"][near, 0].mean()) if near.any() else None
    buffer_speed = np.array(buffer_speed)
    times = np.array(times)
    # the switch: the first sample at the fast gate speed is the one after t = s_switch / v_slow
    t_switch = s_switch / v_slow
    fast = times[buffer_speed > 0.5 * (v_slow + v_fast) * ratio]
    assert t_switch < fast[0] <= t_switch + 0.0005 + 1e-9
    # the plunger's travel at the switch, as the run recorded it
    hist = np.array(sim.reports.fill_summary()["shot"]["history"]) if sim.pour.state.shot_history else None
    assert sim.pour.state.plunger_travel == pytest.approx(s_switch + v_fast * (sim.t - t_switch), rel=0.02)
    # gate speed = plunger speed x area ratio, within 5 %, in the liquid past the gate
    assert samples[0.008] == pytest.approx(v_slow * ratio, rel=0.05)
    assert samples[0.016] == pytest.approx(v_fast * ratio, rel=0.05)
    # mass flow in the fast phase: rho0 x plunger area x plunger speed, within 5 %
    rate = (mass_at[0.016] - mass_at[0.012]) / 0.004
    assert rate == pytest.approx(rho0 * PLUNGER * v_fast, rel=0.05)
    del hist


@pytest.mark.parametrize("profile, message", [
    ([[0.0, 0.1], [0.02, 1.0], [0.01, 2.0]], "not increasing"),
    ([[0.0, 0.1], [0.01, -1.0]], "only moves forward"),
    ([[0.0, 0.0]], "never moves"),
    ([[0.0]], "each row"),
])
def test_bad_shot_profiles_are_named(profile, message):
    with pytest.raises(CaseError, match=message):
        case_from_dict(shot_case(profile))


def test_a_sound_speed_too_slow_for_the_gate_warns_with_the_time_step_cost():
    case = case_from_dict(shot_case([[0.0, 0.1], [0.01, 8.0]], sound_speed=100.0))
    res = resolve(case)
    text = " ".join(res.warnings)
    assert "gate" in text and "time step" in text and "400" in text
