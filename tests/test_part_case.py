"""`taichi-cast case`: a ready case from a part's STL, run as written (issue 16, item 1), and
inlets set in the mould wall (item 2)."""
import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from conftest import MOULDS, ROOT
from taichi_cast.case import load_case
from taichi_cast.errors import CaseError
from taichi_cast.post.folder import RunFolder
from taichi_cast.setup.layout import build_layout
from taichi_cast.setup.part_case import PartOptions, landing, make_case, thin_sections
from taichi_cast.setup.resolve import prepare, resolve, resolve_materials

REFERENCE = ROOT.parent / "shared" / "reference" / "stl"
needs_reference = pytest.mark.skipif(
    not (REFERENCE / "coffee_cup.stl").exists(),
    reason=f"the reference castings ({REFERENCE}) are not beside this clone")
POUR_S = 0.2


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("TAICHI_CAST_CACHE", str(tmp_path / "cache"))


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "taichi_cast.cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=900)


def bracket(path, tilt_deg=20.0):
    """An L-bracket (80 x 40 x 10 mm base, 10 mm upright 50 mm high, a 12 mm hole in the base)
    tilted about y: its highest point is the upright's top edge, a sliver one spacing wide, so
    nothing a stream could pour into."""
    base = trimesh.creation.box(extents=[80, 40, 10])
    base.apply_translation([40, 20, 5])
    upright = trimesh.creation.box(extents=[10, 40, 50])
    upright.apply_translation([5, 20, 35])
    hole = trimesh.creation.cylinder(radius=6, height=30)
    hole.apply_translation([55, 20, 5])
    import manifold3d as mf

    def m(t):
        return mf.Manifold(mf.Mesh(vert_properties=np.asarray(t.vertices, np.float32),
                                   tri_verts=np.asarray(t.faces, np.uint32)))
    solid = (m(base) + m(upright)) - m(hole)
    out = solid.to_mesh()
    part = trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts))
    part.apply_transform(trimesh.transformations.rotation_matrix(np.radians(tilt_deg), [0, 1, 0]))
    part.export(path)
    return path


def _case_then_pour(tmp_path, stl, *extra):
    out = tmp_path / "part.toml"
    r = _cli("case", stl, "--out", out, "--json", *extra, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    facts = json.loads(r.stdout)
    r = _cli("run", out, "--end-time", POUR_S, "--no-render", "--quiet", "--out",
             tmp_path / "run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    run = RunFolder(tmp_path / "run").manifest()
    return facts, run


def _check_pour(facts, run):
    fill = run["fill"]
    planned = facts["mass_flow_rate_kg_s"] * POUR_S
    # what crossed the inlet plane in 0.2 s against the planned mass flow x time
    assert fill["mass_entered_kg"] == pytest.approx(planned, rel=0.10)
    hist = np.asarray(fill["history"])
    assert hist[-1, 1] > 0.02 and np.all(np.diff(hist[:, 1]) >= -1e-3)   # the fill rises
    assert fill["ended_by"] == "end_time" and fill["filled_by"] is None    # no false "cup full"
    assert run["status"].startswith("completed (filled ")


@needs_reference
@pytest.mark.parametrize("part", [
    # slow (15-18 s): the bearing block pours a real part through generated gating in the
    # default suite, and the suite is near its 10 minutes; the cup's case is still written and
    # checked (test_reference_cup_case_is_written)
    pytest.param("coffee_cup", marks=pytest.mark.slow), "bearing_block"])
def test_reference_castings_poured(tmp_path, part):
    facts, run = _case_then_pour(tmp_path, REFERENCE / f"{part}.stl", "--particles", "2500")
    assert facts["gating"] == "generated"        # neither has a cup: a basin and sprue are added
    assert set(facts) >= {"case", "stl", "spacing_m", "cavity_particles", "mould_particles",
                          "mass_kg", "gating", "inlet_centre_m", "inlet_normal",
                          "expected_fill_time_s", "warnings"}
    assert facts["expected_fill_time_s"] == pytest.approx(1.8 * facts["mass_kg"] ** 0.5)
    # the user's file is never changed: the gated casting is a new STL beside the case
    assert facts["stl"].endswith("part_casting.stl") and (tmp_path / "part_casting.stl").exists()
    _check_pour(facts, run)


@needs_reference
def test_reference_cup_case_is_written(tmp_path):
    """The coffee cup (no cup of its own) gets its basin and sprue in a new STL beside the
    case; its pour is the slow parameter of test_reference_castings_poured."""
    out = tmp_path / "part.toml"
    r = _cli("case", REFERENCE / "coffee_cup.stl", "--out", out, "--json", "--particles", "2500",
             cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    facts = json.loads(r.stdout)
    assert facts["gating"] == "generated"
    assert facts["expected_fill_time_s"] == pytest.approx(1.8 * facts["mass_kg"] ** 0.5)
    assert facts["stl"].endswith("part_casting.stl") and (tmp_path / "part_casting.stl").exists()
    assert load_case(str(out)).inlet is not None


def _bracket_case(tmp_path):
    stl = bracket(tmp_path / "bracket.stl")
    out = tmp_path / "part.toml"
    r = _cli("case", stl, "--out", out, "--json", "--particles", "2000", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    facts = json.loads(r.stdout)
    assert facts["gating"] == "generated"
    g = facts["gating_detail"]
    # the upright (10 mm) is narrower than the 4-spacing sprue: it lands on the base's top
    assert g["sprue_diameter_m"] >= 4 * facts["spacing_m"]
    assert g["landing_z_m"] < 0.03
    return facts, out


def test_generated_gating_of_a_part_without_opening(tmp_path):
    _bracket_case(tmp_path)


@pytest.mark.slow
def test_generated_part_without_opening_pours(tmp_path):
    """Slow (22-26 s): pours into generated gating run in the default suite on the bearing
    block and through a part's narrow top (test_inflow.py); this is the bracket's own pour."""
    facts, out = _bracket_case(tmp_path)
    r = _cli("run", out, "--end-time", POUR_S, "--no-render", "--quiet", "--out",
             tmp_path / "run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    _check_pour(facts, RunFolder(tmp_path / "run").manifest())


def test_part_with_its_own_cup_is_poured_there(tmp_path):
    out = tmp_path / "gp.toml"
    made = make_case(PartOptions(stl=str(ROOT / "moulds" / "gravity_plate.stl"), out=str(out),
                                 mould="h13_steel", particles=2000))
    f = made.facts
    assert f["gating"] == "part opening" and made.casting_stl is None
    # the inlet sits over the conical cup (axis at x = -15, y = 20 mm), not elsewhere
    assert f["inlet_centre_m"][:2] == pytest.approx([-0.015, 0.020], abs=1.5 * f["spacing_m"])
    assert f["poured_mass_kg"] == pytest.approx(f["mass_kg"])
    case = load_case(str(out))
    assert case.mould.stl.endswith("gravity_plate.stl")


def test_die_case_writes_a_shot(tmp_path):
    stl = bracket(tmp_path / "bracket.stl", tilt_deg=0.0)
    out = tmp_path / "die.toml"
    made = make_case(PartOptions(stl=str(stl), out=str(out), process="die", particles=1500))
    case = load_case(str(out))
    assert case.inlet.shot is not None and case.mould.material == "h13_steel"
    rows = case.inlet.shot.profile
    # slow phase, then the fast phase fills the part's volume in the fill time
    a_p = np.pi * case.inlet.shot.plunger_diameter ** 2 / 4
    v_fast = rows[2][1]
    assert v_fast * a_p * made.facts["expected_fill_time_s"] == pytest.approx(
        made.facts["mass_kg"] / 2398.8, rel=0.01)
    assert rows[0][1] == pytest.approx(0.3)


# slow (25-45 s): the die shot's path stays in the suite through test_die_casting.py and the
# shipped thin_lid_shot_2d's --quick run
@pytest.mark.slow
def test_die_shot_is_not_stopped_by_its_own_biscuit(tmp_path):
    """The slow phase stands the biscuit full at more than the plunger's rho v^2: a shot is ended
    by the fill threshold only, never as 'backed up to the inlet' (it stopped at 4.7 %)."""
    stl = bracket(tmp_path / "bracket.stl", tilt_deg=0.0)
    r = _cli("case", stl, "--out", tmp_path / "die.toml", "--process", "die", "--particles",
             "1200", "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = _cli("run", tmp_path / "die.toml", "--end-time", "0.08", "--no-render", "--quiet",
             "--out", tmp_path / "run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    fill = RunFolder(tmp_path / "run").manifest()["fill"]
    assert fill["filled_by"] is None and fill["ended_by"] == "end_time"
    # the slow phase (0.3 m/s) fills biscuit and gate first: the plunger has moved 0.3 x 0.08 m
    assert fill["shot"]["plunger_travel_m"] == pytest.approx(0.3 * 0.08, rel=0.05)


def test_thin_sections_named():
    dx = 1.0
    plate = np.zeros((20, 20, 8), bool)
    plate[2:18, 2:18, 2:4] = True              # 2 cells thick: thinner than 3 spacings
    block = np.zeros((20, 20, 8), bool)
    block[2:18, 2:18, 2:6] = True              # 4 cells thick
    assert thin_sections(plate, np.zeros(3), dx)["fraction"] == 1.0
    # only the block's corner cells, which a ball cannot reach (below the 2 % that warns)
    assert thin_sections(block, np.zeros(3), dx)["fraction"] < 0.01


def test_landing_highest_wide_top():
    cav = np.zeros((40, 30, 20), bool)
    cav[0:10, :, 0:16] = True                  # a tall but narrow wall (10 x 30 cells)
    cav[10:40, :, 0:2] = True                  # a low wide plate, 14 cells below its top
    xy, low, high = landing(cav, np.zeros(3), 1.0, radius=3.0)
    assert high == pytest.approx(16.0) and xy[0] < 10       # the wall takes a 6-wide sprue
    xy, low, high = landing(cav, np.zeros(3), 1.0, radius=6.0)
    assert high == pytest.approx(2.0) and xy[0] > 10        # too narrow for 12: the plate
    assert landing(cav, np.zeros(3), 1.0, radius=3.0, gate_xy=(50.0, 5.0)) is None


def test_bad_options(tmp_path):
    stl = bracket(tmp_path / "b.stl")
    with pytest.raises(CaseError, match="ending in .toml"):
        make_case(PartOptions(stl=str(stl), out=str(tmp_path / "c.txt")))
    with pytest.raises(CaseError, match="too narrow for an inlet"):
        make_case(PartOptions(stl=str(stl), out=str(tmp_path / "c.toml"), gating="part",
                              particles=2000))       # its top: a sliver one spacing wide
    with pytest.raises(CaseError, match="--gate"):
        make_case(PartOptions(stl=str(stl), out=str(tmp_path / "c.toml"), gate=(0.5, 0.5, 0.0),
                              particles=2000))
    r = _cli("case", tmp_path / "nope.stl", "--out", tmp_path / "c.toml", cwd=tmp_path)
    assert r.returncode == 2 and "does not exist" in r.stderr and "Traceback" not in r.stderr


# ---------------------------------------------------------------- inlets set in the wall
SIDE = """
schema = 1
name = "side"
dim = 3
end_time = 0.06
[sph]
spacing = 0.003
max_expected_speed = 2.0
[inlet]
shape = "disc"
centre = [{cx}, 0.015, 0.008]
normal = [{nx}, 0.0, 0.0]
radius = 0.005
material = "a356"
temperature = 700.0
velocity = 0.5
[mould]
stl = "box.stl"
units = "mm"
opening = "none"
material = "h13_steel"
temperature = 200.0
"""


def _side_layout(tmp_path, cx, nx):
    b = trimesh.creation.box(extents=[60, 30, 20])
    b.apply_translation([30, 15, 10])
    b.export(tmp_path / "box.stl")
    p = tmp_path / "side.toml"
    p.write_text(SIDE.format(cx=cx, nx=nx))
    case, sampled = prepare(load_case(str(p)))
    res = resolve(case)
    resolve_materials(case, res)
    return case, sampled, build_layout(case, res, sampled)


def test_inlet_in_the_wall_cuts_its_hole(tmp_path):
    case, sampled, lay = _side_layout(tmp_path, -0.004, 1.0)
    cut = int(sampled.wall.sum()) - lay.n_wall
    # the inlet's 8 columns through the 3-layer die wall (and no more)
    assert lay.inlet.points == 8 and 8 * 2 <= cut <= 8 * 4
    # refused when it faces away from the cavity, or stands off the mould with air between
    with pytest.raises(CaseError, match="overlaps the walls.*cuts its own hole"):
        _side_layout(tmp_path, -0.004, -1.0)
    with pytest.raises(CaseError, match="not over the cavity's opening|overlaps"):
        _side_layout(tmp_path, -0.03, 1.0)


# slow (15-29 s): inlets placed anywhere stay checked in test_inflow.py (positions, speeds,
# the mass poured)
@pytest.mark.slow
def test_inlet_in_the_wall_pours(tmp_path):
    _side_layout(tmp_path, -0.004, 1.0)
    r = _cli("run", tmp_path / "side.toml", "--no-render", "--quiet", "--out", tmp_path / "run",
             cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    run = RunFolder(tmp_path / "run").manifest()
    fill = run["fill"]
    assert fill["mass_entered_kg"] == pytest.approx(fill["mass_flow_rate_kg_s"] * 0.06, rel=0.1)
    assert fill["fill_fraction"] > 0.03


def test_shipped_example_is_what_the_command_writes(tmp_path):
    """moulds/bearing_block.toml and its fused casting are exactly what `taichi-cast case` makes
    from moulds/bearing_block.stl (docs/parts.md gives the command)."""
    import shutil
    try:
        import tomllib
    except ImportError:                    # Python 3.10
        import tomli as tomllib
    shutil.copy(MOULDS / "bearing_block.stl", tmp_path / "bearing_block.stl")
    r = _cli("case", "bearing_block.stl", "--out", "bearing_block.toml", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    # every length it prints is in mm (the landing point once came in m)
    import re
    assert re.search(r"landing at \(-?[\d.]+, -?[\d.]+\) mm;", r.stdout), r.stdout
    assert not re.search(r"\d m[;,)]", r.stdout), r.stdout
    made = tomllib.loads((tmp_path / "bearing_block.toml").read_text())
    shipped = tomllib.loads((MOULDS / "bearing_block.toml").read_text())
    assert made == shipped
    a = trimesh.load(tmp_path / "bearing_block_casting.stl")
    b = trimesh.load(MOULDS / "bearing_block_casting.stl")
    assert a.volume == pytest.approx(b.volume, rel=1e-9) and len(a.faces) == len(b.faces)
