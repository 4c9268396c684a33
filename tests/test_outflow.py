"""Outlets and spills: what leaves is counted, and Torricelli's law for the speed it leaves at."""
import math

import numpy as np
import pytest

from physics_cases import torricelli_case, torricelli_mould
from taichi_cast.case import case_from_dict
from taichi_cast.kinds import FLUID, SPILLED, VENTED
from taichi_cast.simulation import Simulation

G = 9.81


def test_torricelli_outflow_speed(tmp_path):
    """A tank 45 mm deep drains through a slot in its floor into a catch chamber; the melt is
    taken out 15.5 mm below the slot. Bernoulli along the free jet: the speed there is
    sqrt(v_o^2 + 2 g fall), v_o the speed leaving the slot, which Torricelli gives as
    sqrt(2 g h), h the level above the slot. Both within 10 % over 0.1-0.3 s; the mass the tank
    lost is exactly what reached the outlet or is on its way."""
    stl = tmp_path / "torricelli.stl"
    dx = 0.0015
    floor_top, floor_bottom = torricelli_mould(stl, dx)
    outlet_top = 0.010
    # at the default numerics (water's own viscosity and the eddy viscosity; issue 15)
    sim = Simulation(torricelli_case(stl, dx, outlet_top=outlet_top, end_time=0.3),
                     mould_cache=False)
    width = 0.150

    def level():
        snap = sim.snapshot()
        in_tank = np.sum((snap["kind"] == FLUID) & (snap["x"][:, 1] > floor_top))
        return floor_top + in_tank * dx * dx / width     # lattice volume / tank width

    sim.advance_to(0.1)
    o1 = sim.reports.outflow_summary()["catch"]
    lev1 = level()
    sim.advance_to(0.3)
    o2 = sim.reports.outflow_summary()["catch"]
    lev2 = level()
    assert o2["particles"] > 200
    m = o2["mass_kg"] - o1["mass_kg"]
    v_catch = (o2["mean_speed_m_s"] * o2["mass_kg"] - o1["mean_speed_m_s"] * o1["mass_kg"]) / m
    lev = 0.5 * (lev1 + lev2)
    v_slot = math.sqrt(v_catch ** 2 - 2 * G * (floor_bottom - outlet_top))
    torricelli = math.sqrt(2 * G * (lev - floor_bottom))
    assert abs(v_slot / torricelli - 1) < 0.10, (v_slot, torricelli)
    assert abs(v_catch / math.sqrt(2 * G * (lev - outlet_top)) - 1) < 0.10
    # mass: in play + out = initial, to rounding
    assert sim.reports.fluid_mass() + sim.reports.outflow_mass() == pytest.approx(sim.initial_mass, rel=1e-9)
    snap = sim.snapshot()
    gone = snap["kind"] == VENTED
    assert gone.sum() == o2["particles"]
    assert np.all(snap["x"][gone, 1] <= outlet_top + 1e-6)   # they keep where they left


def test_spill_over_an_open_top_is_counted_not_an_error():
    """Melt thrown up out of a box without a top wall has spilled: counted, the run goes on."""
    case = case_from_dict({
        "schema": 1, "name": "spill", "dim": 2, "end_time": 0.06,
        "domain": {"lower": [0, 0], "upper": [0.04, 0.03], "wall_faces": ["-x", "+x", "-y"]},
        "sph": {"spacing": 0.002, "max_expected_speed": 3.0},
        "fluid": [{"material": "water", "lower": [0.01, 0.0], "upper": [0.03, 0.01],
                   "velocity": [0.0, 2.5]}],
    })
    sim = Simulation(case)
    sim.run()
    out = sim.reports.outflow_summary()["spilled"]
    assert out["particles"] > 0
    assert np.sum(sim.snapshot()["kind"] == SPILLED) == out["particles"]
    assert sim.reports.fluid_mass() + out["mass_kg"] == pytest.approx(sim.initial_mass, rel=1e-9)


def test_a_closed_box_never_spills():
    """The same throw in a box with a lid: the lid stops it, nothing counts as spilled."""
    case = case_from_dict({
        "schema": 1, "name": "lid", "dim": 2, "end_time": 0.04,
        "domain": {"lower": [0, 0], "upper": [0.04, 0.03]},
        "sph": {"spacing": 0.002, "max_expected_speed": 3.0},
        "fluid": [{"material": "water", "lower": [0.01, 0.0], "upper": [0.03, 0.01],
                   "velocity": [0.0, 2.5]}],
    })
    sim = Simulation(case)
    sim.run()
    assert sim.reports.outflow_summary()["spilled"]["particles"] == 0
    snap = sim.snapshot()
    assert np.all(snap["x"][snap["kind"] == FLUID, 1] < 0.03 + 0.001)


def test_over_the_rim_of_a_round_cup_is_a_spill(tmp_path):
    """Melt higher than a round cup's mouth and beside it (here over a corner of the mouth's
    bounding box, outside the circle) has gone over the rim: spilled. Melt over the mouth itself
    is still in play. (The rule once used the mouth's bounding box, and melt thrown over the rim
    at a corner landed outside the mould as a 'leak through the wall'.)"""
    import trimesh

    from taichi_cast.kinds import FLUID, SPILLED
    r, height, dx = 10.0, 20.0, 0.002
    cup = trimesh.creation.cylinder(radius=r, height=height, sections=64)
    cup.apply_translation([0, 0, height / 2])
    stl = tmp_path / "cup.stl"
    cup.export(stl)
    case = case_from_dict({
        "schema": 1, "name": "cup", "dim": 3, "end_time": 0.01,
        "mould": {"stl": str(stl), "units": "mm", "role": "cavity"},
        "sph": {"spacing": dx},
        "fluid": [{"material": "water", "lower": [-0.008, -0.008, 0.0],
                   "upper": [0.008, 0.008, 0.01]}]})
    sim = Simulation(case, mould_cache=False)
    assert sim.reports.geometry.spill.rim_level < 0.020 + dx
    x = sim.fields.state.x.to_numpy()
    kind = sim.fields.props.kind.to_numpy()
    ids = sim.fields.props.id.to_numpy()
    fluid = np.flatnonzero(kind == FLUID)
    corner, centre = fluid[0], fluid[1]
    top = 0.020 + 2 * dx
    x[corner] = [0.0105, 0.0105, top]          # 14.8 mm from the axis: beside the mouth
    x[centre] = [0.0005, 0.0005, top]          # over the mouth
    sim.fields.state.x.from_numpy(x)
    sim.step()
    kind = sim.fields.props.kind.to_numpy()
    where = {int(i): k for i, k in zip(sim.fields.props.id.to_numpy(), kind)}
    assert where[int(ids[corner])] == SPILLED and where[int(ids[centre])] == FLUID
