"""Temperature-dependent properties ([thermal] properties = "tables"): H(T) integrated from the
sourced c_p tables with its exact inverse, the A356 solid fraction with its eutectic plateau, the
solver's node search against numpy, enthalpy conserved, and the eutectic arrest a cooling curve
shows."""
from pathlib import Path

import numpy as np
import pytest

from taichi_cast.case import load_case
from taichi_cast.case.materials import (PRESETS, TableError, enthalpy, law_nodes, phase_law,
                                        read_table, table_law, temperature_and_solid_fraction)
from taichi_cast.kinds import MELT_KINDS

TINY = Path(__file__).parent / "cases" / "tiny_cooling_2d.toml"


def test_h_is_the_integral_of_the_tabulated_cp_and_inverts_exactly():
    law = table_law(PRESETS["a356"])
    cp_T, cp = read_table("a356")["cp"]
    # at the table's own temperatures H is the integral of its c_p, linear between them
    # (scipy's trapezoids, an independent sum), from c_p(25 C) * 25 C at the first
    from scipy.integrate import cumulative_trapezoid
    ref = cumulative_trapezoid(cp, cp_T, initial=0.0) + cp[0] * cp_T[0]
    assert np.allclose(enthalpy(law, cp_T), ref, rtol=1e-12, atol=1e-6)
    # latent heat within c_p: H across the freezing range less the sensible part
    sensible = 0.5 * (963.0 + 1160.0) * (law.T_l - law.T_s)
    assert law.H_l - law.H_s - sensible == pytest.approx(4.48e5, rel=0.01)
    T = np.linspace(-50.0, 900.0, 4001)                      # beyond the table both ways
    T2, fs = temperature_and_solid_fraction(law, enthalpy(law, T))
    assert np.max(np.abs(T2 - T)) < 1e-9
    assert np.all(np.diff(enthalpy(law, T)) > 0)


def test_the_a356_solid_fraction_has_its_eutectic_plateau():
    law = table_law(PRESETS["a356"])
    assert (law.T_s, law.T_l) == (557.28, 615.49)

    def fs_at(T):
        return float(temperature_and_solid_fraction(law, enthalpy(law, T))[1])
    # the table: 0.49 at 574.38 C, 0.87 at 570 C: 38 % of the melt freezes within 4.4 K
    assert fs_at(574.38) == pytest.approx(0.49004, abs=1e-6)
    assert fs_at(570.0) - fs_at(574.38) == pytest.approx(0.3755, abs=1e-3)
    # the linear freezing range of the constant law puts 7.5 % there
    const = phase_law(PRESETS["a356"])
    lin = [float(temperature_and_solid_fraction(const, enthalpy(const, T))[1])
           for T in (570.0, 574.38)]
    assert lin[0] - lin[1] == pytest.approx(4.38 / (615.49 - 557.28), abs=1e-3)


def test_the_constant_law_as_nodes_is_the_same_law():
    for name, as_mould in (("a356", False), ("water", False), ("h13_steel", True)):
        law = phase_law(PRESETS[name], as_mould=as_mould)
        nodes = law_nodes(law)
        T = np.linspace(-40.0, 1200.0, 3001)
        T = T[np.abs(T - law.T_s) > 1e-6]                  # a pure metal's H jumps at T_m
        assert np.allclose(enthalpy(nodes, T), enthalpy(law, T), rtol=1e-12, atol=1e-6), name
        H = enthalpy(law, T)
        for a, b in zip(temperature_and_solid_fraction(nodes, H),
                        temperature_and_solid_fraction(law, H)):
            assert np.allclose(a, b, atol=1e-9), name


def test_a_table_that_cannot_be_used_says_why(tmp_path):
    with pytest.raises(TableError, match="no such file"):
        read_table(str(tmp_path / "missing.txt"))
    bad = tmp_path / "bad.txt"
    bad.write_text("cp_t\tcp\tk_t\tk\n25\t900\t25\t100\n50\t910\t50\tlots\n")
    with pytest.raises(TableError, match="line 3.*not a number"):
        read_table(str(bad))
    rising = tmp_path / "rising.txt"
    rising.write_text("cp_t\tcp\tk_t\tk\tfs_t\tfs\n500\t900\t500\t100\t500\t0\n"
                      "600\t900\t600\t100\t600\t1\n")
    m = PRESETS["a356"].with_overrides(table=str(rising))
    with pytest.raises(TableError, match="fs must not rise"):
        table_law(m)


@pytest.fixture(scope="module")
def cooled():
    """tiny_cooling_2d (A356 in an H13 die at 200 C) with and without the tables: the centre's
    temperature every 10 ms until all is solid."""
    from taichi_cast import runtime
    from taichi_cast.simulation import Simulation
    runtime.init("cpu")
    out = {}
    for props in ("constant", "tables"):
        sim = Simulation(load_case(TINY, [f'thermal.properties="{props}"']))
        sim.begin()
        snap = sim.snapshot()
        melt = np.isin(snap["kind"], MELT_KINDS)
        centre = np.argmin(np.linalg.norm(snap["x"] - snap["x"][melt].mean(axis=0), axis=1)
                           + 1e9 * ~melt)
        # its memory slot (snapshots come in particle order): heat-only, nothing is reordered
        slot = int(np.flatnonzero(sim.fields.props.id.to_numpy()[:sim.n_active] == centre)[0])
        curve, t = [], 0.0
        while t < 1.9:
            t += 0.01
            sim.advance_to(t)
            curve.append(float(sim.fields.state.T[slot]))
        out[props] = {"sim": sim, "curve": np.array(curve), "snap": sim.snapshot()}
    return out


def test_the_solver_reads_the_nodes_as_numpy_does_and_conserves_enthalpy(cooled):
    sim, snap = cooled["tables"]["sim"], cooled["tables"]["snap"]
    for k, law in enumerate(sim.res.materials.laws):
        sel = snap["material"] == k
        T, fs = temperature_and_solid_fraction(law, snap["H"][sel])
        assert np.allclose(snap["T"][sel], T, atol=2e-4 * np.abs(T).max())   # f32 T
        assert np.allclose(snap["fs"][sel], fs, atol=1e-6)
    # all solid at 1.68 s (1.40 s with the constant law: the table's latent heat is 448 kJ/kg,
    # the constant law's 389), enthalpy conserved within 1e-6 of what left through the die
    assert np.all(snap["fs"][np.isin(snap["kind"], MELT_KINDS)] == 1.0)
    bal = sim.reports.enthalpy_balance()
    assert abs(bal["imbalance_J"]) < 1e-6 * abs(bal["through_exterior_J"])


def test_a_cooling_curve_shows_the_eutectic_arrest(cooled):
    """The block's centre lingers near the eutectic (576 -> 566 C) with the table's f_s, 4.6x
    longer than with the linear freezing range, and longer than it takes from 600 to 590 C."""
    def dwell(curve, hi, lo):
        return 0.01 * np.sum((curve <= hi) & (curve > lo))
    tab, const = cooled["tables"]["curve"], cooled["constant"]["curve"]
    assert dwell(tab, 576, 566) > 1.5 * dwell(tab, 600, 590)          # measured 1.7x
    assert dwell(const, 576, 566) < 0.5 * dwell(const, 600, 590)      # measured 0.32x
    assert dwell(tab, 576, 566) > 3.0 * dwell(const, 576, 566)        # measured 4.6x


@pytest.mark.slow          # 14 s in CI (two kernels compiled for it); the suite is at its 10 min
def test_a_temperature_dependent_interface_coefficient_follows_the_melt():
    """mould.interface_htc = "al_sand_htc" (wwarriner: 400 W/m^2/K to 450 C, 800 from 650 C):
    melt above 650 C draws exactly what a constant 800 does, and at 620 C (h 740 there, less as
    the interface cools) less than 800 would, and more than half of it (h never below 400). Two
    kernels compiled (each value of a constant h_c is compiled in), three runs of 8 steps."""
    from taichi_cast import runtime
    from taichi_cast.simulation import Simulation
    runtime.init("cpu")

    def heat_out(htc, T_melt):
        sim = Simulation(load_case(TINY, ['mould.material="silica_sand"', "mould.temperature=20.0",
                                          f"mould.interface_htc={htc}",
                                          f"fluid[0].temperature={T_melt}"]))
        sim.begin()
        start = sim.snapshot()               # H at the start, on the run's own law (the tables)
        for _ in range(8):
            sim.step()
        snap = sim.snapshot()
        melt = np.isin(snap["kind"], MELT_KINDS)
        return float(np.sum(snap["mass"][melt] * (start["H"][melt] - snap["H"][melt]))), snap

    hot_table, snap = heat_out('"al_sand_htc"', 700.0)
    melt = np.isin(snap["kind"], MELT_KINDS)
    assert snap["T"][melt].min() > 650.0
    hot_800 = heat_out(800.0, 700.0)[0]
    assert hot_table == pytest.approx(hot_800, rel=1e-9)
    # at 620 C against the same run at 700 C: the heat drawn scales with T - T_mould at one h,
    # so 800's at 620 C is hot_800 * 600 / 680 to within the melt's own cooling
    table = heat_out('"al_sand_htc"', 620.0)[0]
    assert 0.5 * hot_800 * 600 / 680 < table < 0.99 * hot_800 * 600 / 680
