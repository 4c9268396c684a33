"""Positions keep their precision at die-casting time steps (issue 15, item 3).

At dt = 0.4 us a particle at 0.01 m/s moves 4e-9 m per step; an f32 position at x = 1 m is
spaced 1.2e-7 m (6e-8 m just below 1 m), so in f32 it would not move at all, and a block
straddling x = 1 m at 0.1 m/s would move by 1.5 times its true distance on one side and not at
all on the other. One case holds both: a single particle at 0.01 m/s and a block at 0.1 m/s, far
apart, with no gravity and no walls, so nothing but their velocity moves them; 1 ms at 0.4 us is
2,500 steps.

The second half: the f64 data (positions among them) stay aligned in the memory layout of
Taichi's Vulkan backend, which x in f64 had broken.
"""
import numpy as np
import pytest

from taichi_cast import Simulation
from taichi_cast.case import case_from_dict
from taichi_cast.kinds import FLUID
from taichi_cast.setup.resolve import resolve
from taichi_cast.solver.fields import field_trees

DT = 0.4e-6
T_END = 1e-3
SPACING = 0.001
V_SLOW = 0.01            # the single particle
V_BLOCK = 0.1            # the block


def drift_case(sound_speed=None):
    sph = {"spacing": SPACING}
    if sound_speed is not None:
        sph["sound_speed"] = sound_speed
    return case_from_dict({
        "schema": 1, "name": "drift", "dim": 2, "end_time": T_END, "gravity": [0.0, 0.0],
        "domain": {"lower": [0.97, 0.99], "upper": [1.04, 1.08], "walls": "none"},
        "sph": sph,
        "fluid": [
            # one lattice cell: one particle at (1.0005, 1.0005)
            {"material": "water", "lower": [1.0, 1.0], "upper": [1.0 + SPACING, 1.0 + SPACING],
             "velocity": [V_SLOW, 0.0]},
            # 40 x 20 particles across x = 1 m, 0.05 m away from the particle
            {"material": "water", "lower": [0.98, 1.05], "upper": [1.02, 1.07],
             "velocity": [V_BLOCK, 0.0]},
        ],
    })


@pytest.fixture(scope="module")
def drifted():
    # the sound speed that makes the CFL step 0.4 us: dt = cfl h0 / (c + |v|max)
    base = drift_case()
    h0 = resolve(base).h0
    c = base.sph.cfl * h0 / DT - V_BLOCK
    sim = Simulation(drift_case(sound_speed=c))
    x0 = sim.snapshot()["x"].astype(np.float64)
    sim.step(T_END)
    dt = float(sim.fields.clock.dt[None])
    sim.advance_to(T_END)
    snap = sim.snapshot()
    return sim, x0, snap, dt


def test_time_step_is_die_casting_like(drifted):
    sim, x0, snap, dt = drifted
    assert dt == pytest.approx(DT, rel=0.01)
    assert sim.t == pytest.approx(T_END, rel=1e-9)
    assert np.all(snap["kind"] == FLUID)


def test_slow_particle_far_from_origin_moves_the_right_distance(drifted):
    sim, x0, snap, _ = drifted
    one = np.flatnonzero(np.abs(x0[:, 1] - 1.0005) < 1e-6)
    assert len(one) == 1
    i = one[0]
    assert x0[i, 0] == pytest.approx(1.0005, abs=1e-6)
    assert float(snap["v"][i, 0]) == pytest.approx(V_SLOW, rel=1e-6)
    moved = snap["x"][i] - x0[i]
    true = V_SLOW * sim.t                                   # 1e-5 m
    assert moved[0] == pytest.approx(true, rel=0.01), \
        f"moved {moved[0]:.4g} m in {sim.t:.4g} s at {V_SLOW} m/s (true {true:.4g} m)"
    assert abs(moved[1]) < 0.01 * true


def test_block_drifting_far_from_origin_keeps_its_shape(drifted):
    sim, x0, snap, _ = drifted
    block = x0[:, 1] > 1.04
    assert block.sum() == 800
    assert x0[block, 0].min() < 1.0 < x0[block, 0].max()    # across x = 1 m
    d = snap["x"][block] - x0[block]
    true = V_BLOCK * sim.t                                  # 1e-4 m
    # every particle went the same, true distance ...
    assert np.abs(d[:, 0] - true).max() < 0.01 * true, \
        f"displacements {d[:, 0].min():.4g} to {d[:, 0].max():.4g} m (true {true:.4g} m)"
    assert np.abs(d[:, 1]).max() < 0.01 * true
    # ... so the block's shape about its centroid is the same to a thousandth of a spacing
    rel0 = x0[block] - x0[block].mean(axis=0)
    rel1 = snap["x"][block] - snap["x"][block].mean(axis=0)
    assert np.abs(rel1 - rel0).max() < 1e-3 * SPACING


# ---------------------------------------------------------------- the f64 layout on Vulkan
# Taichi's SPIR-V backend lays struct members out sorted by size without padding and addresses
# an f64 at its byte offset rounded down to a multiple of 8, so an f64 four bytes off its
# alignment overwrites the 4-byte member before it (solver/fields.py). With x in f64 that made
# dambreak_2d go unstable on --arch vulkan within 25 steps; the CPU pads and never shows it.

def _places(objects):
    """(tree id, place SNode, its parent container) of every member of the trees that hold the
    Taichi fields among `objects`."""
    out = []

    def walk(tree, sn):
        for c in range(sn.get_num_ch()):
            ch = sn.get_ch(c)
            if ch.is_place():
                out.append((tree, ch, sn))
            else:
                walk(tree, ch)

    for tree, root in field_trees(objects).items():
        walk(tree, root)
    return out


def test_aligned_struct_pads_to_an_even_number_of_4_byte_members():
    import taichi as ti
    from taichi_cast.solver.fields import aligned_struct
    odd = aligned_struct(x=ti.types.vector(2, ti.f64), v=ti.types.vector(2, ti.f32), n=ti.i32)
    even = aligned_struct(x=ti.types.vector(3, ti.f64), v=ti.types.vector(3, ti.f32), n=ti.i32)
    assert list(odd.members) == ["x", "v", "n", "pad"]       # 3 four-byte members: padded
    assert list(even.members) == ["x", "v", "n"]             # 4


def test_every_tree_keeps_its_members_aligned_under_the_spirv_layout(drifted):
    """The rule that keeps every member aligned on the SPIR-V backend, checked from the types on
    any arch: a tree holds members of one size only, except the f64 tree, which holds f64 and
    4-byte members with an even number of 4-byte ones per cell (so every container size and
    offset there is a multiple of 8); positions and H are in the f64 tree."""
    import taichi as ti
    sim = drifted[0]
    wide_tree = sim.fields.f64_tree.id
    size = {ti.f64: 8, ti.i64: 8, ti.u64: 8, ti.f32: 4, ti.i32: 4, ti.u32: 4, ti.i8: 1, ti.u8: 1}
    sizes, narrow = {}, {}
    for tree, p, parent in _places(sim._device_fields()):
        k = size[p.data_type()]
        sizes.setdefault(tree, set()).add(k)
        if tree == wide_tree and k == 4:
            narrow[parent.id] = narrow.get(parent.id, 0) + 1
    assert len(sizes) >= 3                                  # ti.root's, the f64 and the byte tree
    assert sizes.pop(wide_tree) == {4, 8}
    assert all(len(s) == 1 for s in sizes.values()), sizes
    assert narrow and all(k % 2 == 0 for k in narrow.values()), narrow
    for member in (sim.fields.state.x, sim.fields.state.H):
        assert {m.ptr.snode().get_snode_tree_id() for m in member._get_field_members()} == \
            {wide_tree}


VULKAN_CHECK = r"""
import sys
import numpy as np
from taichi_cast import Simulation, runtime
from taichi_cast.case import case_from_dict
from taichi_cast.case.load import load_case, quick_case
from taichi_cast.errors import TaichiCastError
from taichi_cast.solver.fields import misaligned
try:
    runtime.init("vulkan")
except TaichiCastError as e:
    print(e)
    sys.exit(77)
import taichi as ti
# the check sees what the backend does: an f64 after one f32 sits 4 bytes off
probe = ti.types.struct(b=ti.f64, a=ti.f32).field(shape=4)
probe.a.fill(1.0)
assert misaligned([probe]), "the probe should be off its alignment"
# a 3D case lays out without a pad (14 narrow members in the state struct): Simulation checks it
Simulation(case_from_dict({
    "schema": 1, "name": "box3", "dim": 3, "end_time": 0.01,
    "domain": {"lower": [0, 0, 0], "upper": [0.02, 0.02, 0.02], "walls": "box"},
    "sph": {"spacing": 0.004},
    "fluid": [{"material": "water", "lower": [0, 0, 0], "upper": [0.01, 0.01, 0.01]}]}),
    arch="vulkan")
case = quick_case(load_case(sys.argv[1]))
sim = Simulation(case, arch="vulkan")
for _ in range(int(sys.argv[2])):
    sim.step()
snap = sim.snapshot()
np.savez(sys.argv[3], x=snap["x"], rho=snap["rho"], t=sim.t)
"""


def test_vulkan_keeps_f64_aligned_and_steps_as_the_cpu(tmp_path):
    """On --arch vulkan (lavapipe where there is no GPU), where a Vulkan driver exists: the
    layout check sees a misaligned probe, a 2D and a 3D simulation pass it, and 30 steps of the
    quick dam break land within 1e-7 m of the CPU's (with x[0] overwriting drho_diss_prev
    they were 4.6e-7 m off after one step and NaN by the third)."""
    import subprocess
    import sys
    from pathlib import Path
    from taichi_cast.case.load import load_case, quick_case
    steps = 30
    case_path = Path(__file__).resolve().parents[1] / "moulds" / "dambreak_2d.toml"
    out = tmp_path / "vulkan.npz"
    r = subprocess.run([sys.executable, "-c", VULKAN_CHECK, str(case_path), str(steps), str(out)],
                       capture_output=True, text=True, timeout=300)
    if r.returncode == 77:
        pytest.skip(f"no Vulkan here: {r.stdout.strip()[-200:]}")
    assert r.returncode == 0, r.stderr[-2000:]
    vk = np.load(out)
    sim = Simulation(quick_case(load_case(case_path)))
    for _ in range(steps):
        sim.step()
    snap = sim.snapshot()
    assert float(vk["t"]) == pytest.approx(sim.t, rel=1e-6)
    assert np.isfinite(vk["x"]).all() and np.isfinite(vk["rho"]).all()
    assert np.abs(vk["x"] - snap["x"]).max() < 1e-7
    assert np.abs(vk["rho"] - snap["rho"]).max() < 1e-2
