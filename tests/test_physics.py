"""Flow physics against references nobody here wrote: rho g h, Martin & Moyce (1952)."""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from physics_cases import MM_T, MM_Z, dambreak_2d, hydrostatic_errors, tank_2d
from taichi_cast.kinds import FLUID
from taichi_cast.simulation import Simulation
from taichi_cast.sph_kernel import dwdr_numpy


def test_force_pass_equals_numpy_reference():
    """The one-pass kernel computes exactly eqs. (16) and (17) (walls at rest, moving liquid),
    with a viscosity that varies from particle to particle (the eddy viscosity of the strain
    rate the first pass gathered, also checked), and a wall taking the liquid's own viscosity."""
    sim = Simulation(dambreak_2d(density_diffusion=0.0))
    n = sim.n
    rng = np.random.default_rng(1)
    v = sim.fields.state.v.to_numpy()
    kind = sim.fields.props.kind.to_numpy()
    v[kind == FLUID] = rng.normal(scale=0.1, size=(int((kind == FLUID).sum()), 2))
    sim.fields.state.v.from_numpy(v.astype(np.float32))
    sim.grid.build(n)
    sim.flow.equation_of_state(n, 0)
    sim.flow.rates(n)                   # the strain rates, for the eddy viscosity of the next
    sim.flow.equation_of_state(n, 0)
    sim.flow.rates(n)
    x = sim.fields.state.x.to_numpy().astype(float)
    m = sim.fields.props.mass.to_numpy()
    rho = sim.fields.state.rho.to_numpy()
    p = sim.fields.work.p.to_numpy()
    mu = sim.fields.work.mu.to_numpy()   # per particle: physical + eddy viscosity
    strain = sim.fields.state.strain.to_numpy()
    assert mu[kind == FLUID].std() > 0.1 * mu[kind == FLUID].mean()
    a = sim.fields.work.a.to_numpy() + sim.fields.work.a_diss.to_numpy()
    drho = sim.fields.work.drho.to_numpy()
    tree = cKDTree(x)
    h = sim.res.h0
    checked = 0
    for i in np.flatnonzero(kind == FLUID)[::7]:
        js = np.array([j for j in tree.query_ball_point(x[i], 2 * h) if j != i])
        xij = x[i] - x[js]
        r = np.linalg.norm(xij, axis=1)
        grad = xij * (dwdr_numpy(r, h, 2) / r)[:, None]
        vij = v[i] - v[js]
        ref_drho = (m[js] * (vij * grad).sum(1)).sum()                                # eq. (16)
        pres = -(m[js] * (p[i] / rho[i] ** 2 + p[js] / rho[js] ** 2))[:, None] * grad  # eq. (17)
        mu_ij = np.where(kind[js] == FLUID, 4 * mu[i] * mu[js] / (mu[i] + mu[js]), 2 * mu[i])
        grad_v = ((m[js] / rho[js])[:, None, None] * (-vij)[:, :, None] * grad[:, None, :]).sum(0)
        S = 0.5 * (grad_v + grad_v.T)
        assert strain[i] == pytest.approx(np.sqrt(2 * (S * S).sum()), rel=2e-4, abs=1e-3)
        visc = ((m[js] / (rho[i] * rho[js])) * sim.res.xi * mu_ij * (vij * xij).sum(1)
                / (r ** 2 + sim.res.eta2))[:, None] * grad
        ref_a = pres.sum(0) + visc.sum(0) + np.array([0.0, -9.81])
        np.testing.assert_allclose(a[i], ref_a, rtol=2e-4, atol=2e-4 * np.abs(ref_a).max() + 1e-3)
        assert abs(drho[i] - ref_drho) <= 2e-4 * abs(ref_drho) + 1e-2
        checked += 1
    assert checked > 50


@pytest.fixture(scope="module")
def settled_tank():
    sim = Simulation(tank_2d(end_time=1.0))
    m0 = sim.reports.fluid_mass()
    sim.advance_to(1.0)
    return sim, m0


def test_hydrostatic_pressure(settled_tank):
    sim, _ = settled_tank
    snap = sim.snapshot()
    fl = snap["kind"] == FLUID
    x, v = snap["x"][fl], snap["v"][fl]
    errors = hydrostatic_errors(sim, (0.03, 0.05, 0.08, 0.1, 0.12, 0.14))
    assert max(abs(e) for e in errors) < 0.05, errors
    # nothing left the tank and the liquid is at rest
    assert np.all((x > 0) & (x < [0.2, 0.2]))
    # (the fastest of 1,200 particles at one instant moves with the rounding of the sums: 0.041
    # or 0.053 m/s for two equivalent neighbour orders at 1 s, 0.041 or 0.027 at 1.5 s; the 99th
    # percentile moves by 3 %: 0.0295 and 0.0304)
    speed = np.linalg.norm(v, axis=1)
    assert np.percentile(speed, 99) < 0.04 and speed.max() < 0.07
    # at rest every step is the sound speed's CFL step but the few cut to land on a frame
    bounds = sim.reports.time_step_bounds()
    assert bounds["mostly"] == "sound_speed" and bounds["flow_steps"] == sim.clock.flow_steps
    assert bounds["bound_by"]["frame"] <= 2 and bounds["share"]["sound_speed"] > 0.998


def test_mass_is_conserved_exactly(settled_tank):
    sim, m0 = settled_tank
    assert sim.reports.fluid_mass() == m0
    assert (sim.snapshot()["kind"] == FLUID).sum() == sim.n_fluid


# slow (20-39 s): the flow's validations in the default suite are the hydrostatic tanks and
# Torricelli's outflow; the dam break's front is also in benchmarks/dambreak_convergence.py
@pytest.mark.slow
def test_dambreak_surge_front_against_martin_moyce():
    a, dx = 0.1, 0.0025
    sim = Simulation(dambreak_2d(spacing=dx, a=a))
    scale = np.sqrt(2 * 9.81 / a)
    front = []
    for T in MM_T:
        sim.advance_to(T / scale)
        snap = sim.snapshot()
        front.append((snap["x"][snap["kind"] == FLUID, 0].max() + 0.5 * dx) / a)
    front, exp_z, exp_t = np.array(front), np.array(MM_Z), np.array(MM_T)
    rel = np.abs(front - exp_z) / exp_z
    # as in most published SPH and VOF results, the computed front leads the measured one (the
    # experiment's gate took time to lift); the mean error is stated in the README
    assert rel.mean() < 0.12, (front, rel.mean())
    # the surge speed dZ/dT over T = 1.4 .. 3.0 matches within 10 %
    late = exp_t >= 1.4
    s_sim = np.polyfit(exp_t[late], front[late], 1)[0]
    s_exp = np.polyfit(exp_t[late], exp_z[late], 1)[0]
    assert abs(s_sim / s_exp - 1) < 0.10, (s_sim, s_exp)


@pytest.mark.parametrize("mode", ["summation", "shepard"])
def test_summation_densities_start_in_equilibrium(mode):
    """eq. (18) / (19) reproduce the hydrostatic initial density of the lattice particles."""
    sim = Simulation(tank_2d(density=mode))
    n = sim.n
    sim.grid.build(n)
    sim.flow.equation_of_state(n, 0)
    rho = sim.fields.state.rho.to_numpy()
    sim.flow.density(n)
    summed = sim.fields.work.rho_sum.to_numpy()
    kind = sim.fields.props.kind.to_numpy()
    x = sim.fields.state.x.to_numpy()
    fl = kind == FLUID
    # (18) lacks neighbours at the free surface; (19) normalises that away
    inner = fl & (x[:, 1] < 0.15 - 2 * sim.res.support) if mode == "summation" else fl
    np.testing.assert_allclose(summed[inner], rho[inner], rtol=2e-4)
    if mode == "summation":
        top = fl & (x[:, 1] > 0.15 - sim.res.dx)
        assert summed[top].max() < 0.9 * rho[top].min()  # the known free-surface deficit of (18)


def test_dynamic_boundary_hydrostatic():
    """The older wall model (sph.boundary = "dynamic", session 1's default) still holds a tank."""
    sim = Simulation(tank_2d(end_time=0.5, boundary="dynamic"))
    sim.advance_to(0.5)
    errors = hydrostatic_errors(sim, (0.05, 0.1, 0.14))
    assert max(abs(e) for e in errors) < 0.05, errors


def test_variable_h_hydrostatic():
    sim = Simulation(tank_2d(end_time=0.5, variable_h=True))
    sim.advance_to(0.5)
    errors = hydrostatic_errors(sim, (0.05, 0.1, 0.14))
    assert max(abs(e) for e in errors) < 0.05, errors
    assert sim.reports.health()["variable_h_capped"] == 0


@pytest.mark.slow
def test_hydrostatic_pressure_3d():
    """3D tank, 0.1 m of water, dx = 5 mm, t = 0.4 s (about a minute: run with -m slow)."""
    from taichi_cast.case import case_from_dict
    sim = Simulation(case_from_dict({
        "schema": 1, "name": "tank3d", "dim": 3, "end_time": 0.4,
        "domain": {"lower": [0, 0, 0], "upper": [0.1, 0.1, 0.12]}, "sph": {"spacing": 0.005},
        "fluid": [{"material": "water", "lower": [0, 0, 0], "upper": [0.1, 0.1, 0.1]}]}))
    sim.advance_to(0.4)
    errors = hydrostatic_errors(sim, (0.03, 0.05, 0.08))
    assert max(abs(e) for e in errors) < 0.05, errors


# slow (30 s in CI; the suite reached 9 min 40-56 s of its 10): the walls' repulsion it guards
# is also exercised by every pour and dam break in the suite
@pytest.mark.slow
def test_a_jet_onto_a_thin_floor_stays_out_of_the_wall():
    """A 2 m/s water jet 10 mm wide falls 60 mm onto a floor of 3 wall layers at the default
    sound speed (10 x the expected speed) for 0.5 s: no particle ever reaches the wall layers
    (below the box's face, half a spacing above the top layer). Before the wall repulsion reached
    0.9 dx (from dx / 2), particles slipped between the floor's particles from t = 0.065 s and ten had gone
    through it by 0.38 s."""
    from taichi_cast.case import case_from_dict
    case = case_from_dict({
        "schema": 1, "name": "jet", "dim": 2, "end_time": 0.5,
        "domain": {"lower": [0, 0], "upper": [0.3, 0.1], "wall_layers": 3},
        "sph": {"spacing": 0.002},
        "inlet": {"shape": "disc", "centre": [0.15, 0.06], "normal": [0.0, -1.0],
                  "radius": 0.005, "material": "water", "temperature": 20.0, "velocity": 2.0,
                  "stop": "time", "stop_time": 0.5},
        "output": {"fps": 200}})
    sim = Simulation(case)
    assert sim.res.sound_speed == pytest.approx(10 * np.sqrt(2.0 ** 2 + 2 * 9.81 * 0.06))
    lowest = np.inf
    for k in range(100):
        sim.advance_to(0.005 * (k + 1))
        snap = sim.snapshot()
        fluid = snap["x"][snap["kind"] == FLUID]
        if len(fluid):
            lowest = min(lowest, float(fluid[:, 1].min()))
    assert sim.t == pytest.approx(0.5)
    assert len(fluid) > 2500                          # the jet ran the whole time
    assert lowest > 0.0, lowest


def _heavy_tank(water_first, dx=0.0025):
    """2D tank of a melt 2.5 x denser than water, 50 mm deep; with water_first, two rows of water
    float on it and, listed first, give the walls their material."""
    from taichi_cast.case import case_from_dict
    blocks = [{"material": "heavy", "lower": [0, 0], "upper": [0.1, 0.05]}]
    if water_first:
        blocks.insert(0, {"material": "water", "lower": [0, 0.05],
                          "upper": [0.1, 0.05 + 2 * dx]})
    return case_from_dict({
        "schema": 1, "name": "two_melts", "dim": 2, "end_time": 0.5,
        "domain": {"lower": [0, 0], "upper": [0.1, 0.1]}, "sph": {"spacing": dx},
        "materials": {"heavy": {"base": "water", "density": 2500.0}}, "fluid": blocks})


@pytest.mark.slow
def test_walls_meet_a_second_melt_as_that_melt():
    """The walls carry the first melt's material. A denser second melt on them rests as it does
    alone: its bottom row and its left column within 0.05 dx of the single-melt tank's after
    0.5 s. (When the walls took water's density, the wall pressure term pushed the dense melt
    6 x too hard and the tank went unstable at step 125.) Slow (18-31 s, two tanks compiled):
    the suite reached its 10 minutes; every bundled case has one melt (thin_lid_shot_2d three
    of one alloy)."""
    dx = 0.0025
    rows = []
    for water_first in (False, True):
        sim = Simulation(_heavy_tank(water_first, dx))
        sim.advance_to(0.5)
        snap = sim.snapshot()
        heavy = (snap["kind"] == FLUID) & (snap["material"] == (1 if water_first else 0))
        x = snap["x"][heavy]
        rows.append((x[x[:, 1] < dx, 1].mean() / dx, x[x[:, 0] < dx, 0].mean() / dx))
    (bottom_alone, side_alone), (bottom, side) = rows
    assert abs(bottom - bottom_alone) < 0.05 and abs(side - side_alone) < 0.05, rows
