"""Heat lost from the melt's free surfaces ([thermal] free_surface_loss): radiation and
convection to the air from the surface particles only, as much as the flat face's analytic flux,
counted in the enthalpy balance; and conduction that conserves enthalpy beside walls that do not
conduct."""
import pytest

from taichi_cast.case import case_from_dict

SIGMA = 5.670374419e-8


def _block(top_open: bool, loss: bool, two_temperatures: bool = False) -> dict:
    """A 20 x 10 mm A356 block in a box of walls that do not conduct (no [mould] material),
    open at the top or not, conduction only from the start."""
    fluid = [{"material": "a356", "lower": [0.0, 0.0], "upper": [0.02, 0.01],
              "temperature": 700.0}]
    if two_temperatures:
        fluid = [{"material": "a356", "lower": [0.0, 0.0], "upper": [0.01, 0.01],
                  "temperature": 650.0},
                 {"material": "a356", "lower": [0.01, 0.0], "upper": [0.02, 0.01],
                  "temperature": 700.0}]
    return {"schema": 1, "name": "free_surface_block", "dim": 2, "end_time": 1.0,
            "domain": {"lower": [0.0, 0.0], "upper": [0.02, 0.012 if top_open else 0.01],
                       "walls": "box",
                       "wall_faces": ["-x", "+x", "-y"] if top_open else None},
            "sph": {"spacing": 0.001}, "fluid": fluid,
            "thermal": {"heat_only": "from_start", "free_surface_loss": loss},
            "render": {"enabled": False}}


def _run(spec: dict, steps: int):
    from taichi_cast import runtime
    from taichi_cast.simulation import Simulation
    runtime.init("cpu")
    spec = {**spec, "domain": {k: v for k, v in spec["domain"].items() if v is not None}}
    sim = Simulation(case_from_dict(spec))
    sim.begin()
    T0 = sim.snapshot()
    for _ in range(steps):
        sim.step()
    return sim, T0, sim.snapshot()


def test_a_free_surface_loses_the_flat_faces_flux_and_the_balance_counts_it():
    sim, before, after = _run(_block(top_open=True, loss=True), 50)
    bal = sim.reports.enthalpy_balance()
    lost = bal["through_free_surface_J"]
    assert lost < 0
    assert abs(bal["imbalance_J"]) < 1e-9 * bal["initial_J"]
    # the analytic flux of the 20 mm top face (J per metre of depth in 2D) at its temperature:
    # emissivity 0.2 (the preset), natural convection 10 W/m^2/K, air at 20 C
    def top_T(snap):
        melt = snap["kind"] == 0
        y = snap["x"][melt][:, 1]
        return float(snap["T"][melt][y > y.max() - 0.5e-3].mean())
    T = 0.5 * (top_T(before) + top_T(after))
    q = 0.2 * SIGMA * ((T + 273.15) ** 4 - 293.15 ** 4) + 10.0 * (T - 20.0)
    expected = -q * 0.02 * sim.t
    assert lost == pytest.approx(expected, rel=0.05)          # measured -2.6 %
    # only the top loses: the bottom row, against the floor, is the block's warmest
    melt = after["kind"] == 0
    y = after["x"][melt][:, 1]
    assert after["T"][melt][y < y.min() + 0.5e-3].mean() > after["T"][melt][y > y.max() - 0.5e-3].mean()


def test_conduction_beside_walls_that_do_not_conduct_conserves_enthalpy_and_loses_nothing():
    """Two blocks at 650 and 700 C in a closed box without a mould material, the free-surface
    loss on: melt against walls has no free surface, so nothing is lost; every slot's k follows
    its particle through the reorders (before, walls kept some melt particle's k and the melt
    leaked 3e-4 of its enthalpy into them in 10 steps)."""
    sim, _, after = _run(_block(top_open=False, loss=True, two_temperatures=True), 40)
    bal = sim.reports.enthalpy_balance()
    assert bal["through_free_surface_J"] == 0.0
    assert abs(bal["imbalance_relative"]) < 1e-9
    melt = after["kind"] == 0
    cold = melt & (after["x"][:, 0] < 0.01)
    assert after["T"][cold].mean() > 650.0 + 1.0                           # heat did move


def test_the_loss_is_on_by_default_where_heat_moves_and_heats_a_lone_melt_only_when_asked():
    """Unset, free_surface_loss is on in every case that computes heat (a casting) and computes
    none where nothing else would (a water dam break stays isothermal); true computes heat for a
    melt on its own; false turns it off. Unset survives the dump a run folder and a sweep keep."""
    from taichi_cast.case import dump_case, tomllib
    from taichi_cast.setup.resolve import resolve

    def resolved(spec):
        return resolve(case_from_dict({**spec, "domain": {
            k: v for k, v in spec["domain"].items() if v is not None}}))

    def with_loss(loss, **extra):
        spec = _block(top_open=True, loss=loss, **extra)
        if loss is None:
            del spec["thermal"]["free_surface_loss"]
        return spec

    alone = resolved(with_loss(None))                      # one melt, one temperature
    assert not alone.thermal_active and not alone.surface_loss
    asked = resolved(with_loss(True))
    assert asked.thermal_active and asked.surface_loss
    casting = resolved(with_loss(None, two_temperatures=True))
    assert casting.thermal_active and casting.surface_loss
    off = resolved(with_loss(False, two_temperatures=True))
    assert off.thermal_active and not off.surface_loss
    kept = tomllib.loads(dump_case(case_from_dict(with_loss(None))))
    assert "free_surface_loss" not in kept.get("thermal", {})
