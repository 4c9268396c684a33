"""Casting defects from real runs: a misrun in a thin section, cold shuts where fronts meet."""
import numpy as np
import pytest

from physics_cases import export_mm
from taichi_cast.case import case_from_dict
from taichi_cast.case.materials import PRESETS
from taichi_cast.simulation import Simulation

A356 = PRESETS["a356"]
DX = 0.0005


def fluidity_mould(path):
    """STL (mm) of a fluidity test: a reservoir 10 mm wide over a thin channel 2 mm (4 dx) high
    and 30 mm long, closed at its far end. Needs manifold3d (test extra)."""
    import manifold3d as mf
    body = mf.Manifold.cube([0.050, 0.010, 0.032]).translate([0.0, -0.005, 0.0])
    reservoir = mf.Manifold.cube([0.010, 0.020, 0.030]).translate([0.005, -0.010, 0.004])
    channel = mf.Manifold.cube([0.035, 0.020, 0.002]).translate([0.005, -0.010, 0.004])
    export_mm(body - reservoir - channel, path)


def fluidity_case(stl, pour_temperature, die_temperature=250.0, end_time=0.12):
    return case_from_dict({
        "schema": 1, "name": "fluidity", "dim": 2, "end_time": end_time,
        "sph": {"spacing": DX},
        "fluid": [{"material": "a356", "lower": [0.005, 0.0065], "upper": [0.015, 0.026],
                   "temperature": pour_temperature}],
        "mould": {"stl": str(stl), "units": "mm", "role": "mould", "seed": [0.010, 0.0, 0.02],
                  "section": {"normal": "y", "offset": 0.0}, "material": "h13_steel",
                  # a chilling die: the misrun is what perfect contact gives in a thin section
                  "temperature": die_temperature, "interface_htc": "perfect"},
        "thermal": {"heat_only": "never"},
        "output": {"fps": 100},
    })


@pytest.mark.parametrize("superheat, misrun", [(2.0, True), (200.0, False)])
def test_a_cold_pour_into_a_thin_section_is_a_misrun_and_a_hot_one_is_not(tmp_path, superheat,
                                                                           misrun):
    stl = tmp_path / "fluidity.stl"
    fluidity_mould(stl)
    sim = Simulation(fluidity_case(stl, A356.liquidus + superheat), mould_cache=False)
    sim.run()
    d = sim.reports.defect_summary()
    assert d["misrun"]["flag"] is misrun, d["misrun"]["why"]
    if misrun:
        # where: the far part of the channel, never reached
        region = d["misrun"]["regions"][0]
        assert region["centroid_m"][0] > 0.02
        assert d["misrun"]["frozen_front_particles"] > 0
        assert np.any(sim.snapshot()["misrun_front"])
    else:
        assert d["misrun"]["unfilled_fraction"] < 0.02


def blocks_meeting(temperature):
    """Two A356 blocks thrown at each other (no gravity, adiabatic box): their fronts meet."""
    return case_from_dict({
        "schema": 1, "name": "fronts", "dim": 2, "end_time": 0.03, "gravity": [0.0, 0.0],
        "domain": {"lower": [0, 0], "upper": [0.03, 0.006]},
        "sph": {"spacing": DX, "max_expected_speed": 1.0},
        "fluid": [{"material": "a356", "lower": [0.002, 0.0], "upper": [0.010, 0.006],
                   "velocity": [0.5, 0.0], "temperature": temperature},
                  {"material": "a356", "lower": [0.020, 0.0], "upper": [0.028, 0.006],
                   "velocity": [-0.5, 0.0], "temperature": temperature + 1.0}],
    })


@pytest.mark.parametrize("superheat, cold", [(3.0, True), (60.0, False)])
def test_fronts_meeting_below_liquidus_plus_margin_are_a_cold_shut(superheat, cold):
    sim = Simulation(blocks_meeting(A356.liquidus + superheat))
    sim.run()
    snap = sim.snapshot()
    assert int(sim.fields.tally.front_meetings[None]) > 0          # the fronts met in both runs
    flagged = snap["t_cold_shut"] >= 0
    assert bool(flagged.any()) is cold
    if cold:
        # where they met: the middle of the box, and when: after the 10 mm gap closed at 1 m/s
        x = snap["x"][flagged, 0]
        assert abs(np.median(x) - 0.015) < 0.002
        assert snap["t_cold_shut"][flagged].min() > 0.008


@pytest.mark.parametrize("vented", [False, True])
def test_air_in_a_closed_channel_end_is_trapped_and_a_vent_lets_it_out(tmp_path, vented):
    """The hot fluidity pour into the steel die: the air in the channel ahead of the melt has no
    way out (a die does not breathe) unless a vent at the channel's end lets it out.

    The melt is given Monaghan's alpha = 0.02 here: the detector needs a front that fills the
    2 mm channel (4 particles) as a plug, as surface tension makes a real one do (Weber number
    about 5). Without surface tension in the model, at the melt's own viscosity the front runs
    along the channel's floor and rolls over a pocket of air mid-channel, which the detector
    rightly flags as trapped with or without the vent."""
    stl = tmp_path / "fluidity.stl"
    fluidity_mould(stl)
    case = fluidity_case(stl, A356.liquidus + 200.0, end_time=0.04)
    case = case.model_copy(update={"sph": case.sph.model_copy(
        update={"artificial_viscosity": 0.02})})
    if vented:
        from taichi_cast.case import Outlet
        case = case.model_copy(update={"outlet": [
            Outlet(name="vent", lower=[0.0395, 0.0040], upper=[0.046, 0.0060])]})
    sim = Simulation(case, mould_cache=False)
    sim.run()
    ent = sim.reports.defect_summary()["entrapment"]
    assert ent["flag"] is (not vented)
    if not vented:
        peak = ent["during_fill"]
        assert peak["peak_volume_m3"] > 20 * DX * DX        # the channel's far part, at least
        assert peak["peak_centroid_m"][0] > 0.02
