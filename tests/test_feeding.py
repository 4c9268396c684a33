"""Feeding and shrinkage porosity (analysis/feeding.py, issue 19).

The region logic on small hand-built lattices, then real runs of the tiny cases in tests/cases/:
a closed box cooled from all sides keeps its whole shrinkage, at its thermal centre; a plate with
a riser moves its porosity into the riser's pipe; porosity + pipe equal the liquid-to-solid
volume change of the frames. One run per case, shared by the module (the suite runs on 2 cores).
"""
import json

import numpy as np
import pytest

from taichi_cast.analysis import feeding
from taichi_cast.analysis.feeding import (FeedingMaterials, analyse_frames, deposit, drain_top,
                                          liquid_regions)
from taichi_cast.case.materials import PRESETS
from taichi_cast.kinds import FLUID, WALL

from conftest import ROOT

CASES = ROOT / "tests" / "cases"
A356_BETA = PRESETS["a356"].solidification_shrinkage      # 0.0541
RHO_L = PRESETS["a356"].density                           # a particle's volume is m / rho_l


# ------------------------------------------------------------------ the region logic
def _lattice(rows):
    """A 2D lattice from strings, top row first: '#' solid metal, 'L' liquid, '.' empty cavity,
    ' ' outside the cavity (mould). Indexed [ix, iz] with z up."""
    grid = np.array([list(r) for r in rows[::-1]]).T
    cavity = grid != " "
    metal = np.isin(grid, ["#", "L"])
    liquid = grid == "L"
    return cavity, metal, liquid


def test_region_open_to_air_is_fed_and_a_sealed_one_is_not():
    cavity, metal, liquid = _lattice([
        "....####",      # an open top: empty cavity along the top row
        "#LL#####",      # left region touches that air: fed
        "#LL##LL#",
        "#####L.#",      # right region: round a bubble sealed in metal, not open air
        "#####LL#",
        "########",
    ])
    open_top = np.zeros_like(cavity)
    open_top[:, -1] = cavity[:, -1]
    labels, n, fed = liquid_regions(liquid, metal, cavity, open_top)
    assert n == 2
    left, right = labels[1, 4], labels[5, 3]
    assert fed[left] and not fed[right]
    # closing the mould (no open top) cuts the left one off too
    _, _, fed_closed = liquid_regions(liquid, metal, cavity, np.zeros_like(cavity))
    assert not fed_closed[1:].any()


def test_liquid_in_the_open_top_is_fed_and_a_diagonal_touch_does_not_connect():
    cavity, metal, liquid = _lattice([
        "#L##",
        "#L##",
        "##L#",          # touches the column above only at a corner: another region
        "####",
    ])
    open_top = np.zeros_like(cavity)
    open_top[:, -1] = True
    labels, n, fed = liquid_regions(liquid, metal, cavity, open_top)
    assert n == 2
    assert fed[labels[1, 3]] and not fed[labels[2, 1]]


def test_drain_takes_the_top_layer_first_and_evenly():
    height = np.array([3, 3, 2, 2, 1])
    cap = np.array([1.0, 1.0, 1.0, 0.5, 1.0])
    taken, left = drain_top(2.75, np.arange(5), height, cap)
    # the top layer emptied (2.0), the next one shares 0.75 in proportion to what it holds
    assert np.allclose(taken, [1.0, 1.0, 0.5, 0.25, 0.0]) and left == 0.0
    taken, left = drain_top(10.0, np.arange(5), height, cap)
    assert np.allclose(taken, cap) and left == pytest.approx(10.0 - cap.sum())


def test_deposit_fills_the_last_to_freeze_first_then_spreads_ring_by_ring():
    seed = np.zeros((5, 1), bool)
    seed[2, 0] = True
    metal = np.ones((5, 1), bool)
    cell_of = np.arange(5)                       # particle i sits in cell i
    fs = np.array([1.0, 0.9, 0.8, 0.95, 1.0])
    placed, left = deposit(2.5, seed, metal, cell_of, fs, np.ones(5))
    # the seed cell full, then its ring (cells 1 and 3), the less solid one (1) first
    assert np.allclose(placed, [0.0, 1.0, 1.0, 0.5, 0.0]) and left == 0.0


def test_deposit_spreads_past_cells_already_full_of_porosity():
    """A region's last liquid cell can be full of its own pore already (no metal left in it,
    seen in the closed box with the A356 table: 0.17 % of the shrinkage was lost): the rest goes
    through it into the metal beyond, not nowhere."""
    seed = np.zeros((5, 1), bool)
    seed[2, 0] = True
    held = np.ones((5, 1), bool)                 # every cell holds melt ...
    cell_of = np.arange(5)
    fs = np.array([1.0, 0.9, 0.8, 0.95, 1.0])
    room = np.array([1.0, 0.0, 0.0, 0.0, 1.0])   # ... but cells 1-3 are already full
    placed, left = deposit(1.5, seed, held, cell_of, fs, room)
    assert np.allclose(placed, [1.0, 0.0, 0.0, 0.0, 0.5]) and left == 0.0
    # where nothing around has room, what is left is said, not hidden
    placed, left = deposit(3.0, seed, held, cell_of, fs, room)
    assert np.allclose(placed, room) and left == pytest.approx(1.0)


def _materials(beta=A356_BETA, limit=0.7):
    return FeedingMaterials(names=["a356"], shrinkage=np.array([beta]),
                            feeding_solid_fraction=np.array([limit]),
                            density=np.array([2427.0]))


def _frames(fs_rows, x, t_step=1.0):
    n = len(x)
    for k, fs in enumerate(fs_rows):
        yield {"t": k * t_step, "x": x, "kind": np.full(n, FLUID), "fs": np.asarray(fs, float),
               "mass": np.full(n, 2427.0 * 1e-6), "material": np.zeros(n, np.int32)}


def test_a_closed_column_keeps_its_shrinkage_where_it_froze_last():
    # a 1 x 6 column (1 mm cells), freezing from both ends towards cell 2
    x = np.column_stack([np.full(6, 0.0005), (np.arange(6) + 0.5) * 1e-3])
    order = np.array([0, 2, 5, 4, 3, 1])          # freezing time rank of each cell
    rows = [np.clip((k - order) / 3.0, 0, 1) for k in range(10)]
    cavity = np.ones((1, 6), bool)
    res = analyse_frames(_frames(rows, x), cavity=cavity, open_top=np.zeros_like(cavity),
                         origin=[0.0, 0.0], dx=1e-3, materials=_materials())
    r = res.report
    total = A356_BETA * 6e-6
    assert r["pipe_m3"] == 0.0 and r["complete"]
    assert r["porosity_m3"] == pytest.approx(total, rel=1e-12)
    assert r["balance"]["relative_error"] == pytest.approx(0.0, abs=1e-12)
    # the pore sits in cell 2, the last to freeze: one cell, below the resolution of a cavity
    # (2 x 2 cells), so it is reported as a pocket and counted as dispersed porosity
    assert np.argmax(res.porosity) == 2
    assert r["regions"] == 0 and r["macro_porosity_m3"] == 0.0
    pockets = r["pockets_below_resolution"]
    assert pockets["count"] == 1 and pockets["volume_m3"] == pytest.approx(total, rel=1e-9)
    assert pockets["largest"][0]["centroid_m"][1] == pytest.approx(2.5e-3, abs=0.6e-3)
    assert r["dispersed_porosity_m3"] == pytest.approx(total, rel=1e-9)


def test_an_open_column_feeds_everything_into_a_pipe_from_its_top():
    x = np.column_stack([np.full(6, 0.0005), (np.arange(6) + 0.5) * 1e-3])
    order = np.arange(6)                           # bottom first: directional towards the top
    rows = [np.clip((k - order) / 3.0, 0, 1) for k in range(12)]
    cavity = np.ones((1, 6), bool)
    open_top = np.zeros_like(cavity)
    open_top[0, -1] = True
    res = analyse_frames(_frames(rows, x), cavity=cavity, open_top=open_top, origin=[0.0, 0.0],
                         dx=1e-3, materials=_materials())
    r = res.report
    total = A356_BETA * 6e-6
    assert r["porosity_m3"] + r["pipe_m3"] == pytest.approx(total, rel=1e-12)
    # while liquid reaches the top, it feeds: most of it is pipe, in the top cell
    assert r["pipe_m3"] > 0.6 * total
    assert res.pipe[-1] == pytest.approx(r["pipe_m3"] / 1e-6)
    assert r["pipes"][0]["depth_m"] == pytest.approx(res.pipe[-1] * 1e-3)


def test_bad_input_is_refused_with_its_fix():
    cavity = np.ones((2, 2), bool)
    with pytest.raises(feeding.FeedingError, match="open_top has shape"):
        analyse_frames([], cavity=cavity, open_top=np.ones((3, 3), bool), origin=[0, 0],
                       dx=1e-3, materials=_materials())
    with pytest.raises(feeding.FeedingError, match="run the case first"):
        analyse_frames([], cavity=cavity, open_top=cavity, origin=[0, 0], dx=1e-3,
                       materials=_materials())
    with pytest.raises(feeding.FeedingError, match="feeding_solid_fraction"):
        _materials(limit=1.5)
    with pytest.raises(feeding.FeedingError, match="run the case first"):
        from taichi_cast.post.folder import RunFolder
        feeding.analyse_run(RunFolder(ROOT / "no_such_run_folder"))


# ------------------------------------------------------------------ real runs
def _run(name, tmp_path_factory):
    from taichi_cast.case import load_case
    from taichi_cast.post.folder import RunFolder
    from taichi_cast.run.runner import run_case
    out = tmp_path_factory.mktemp(name)
    m = run_case(load_case(CASES / f"{name}.toml"), out, quiet=True)
    return RunFolder(out), m


@pytest.fixture(scope="module")
def box(tmp_path_factory):
    """The closed box through the command line, which prints the feeding line."""
    import contextlib
    import io

    from taichi_cast.cli import main
    from taichi_cast.post.folder import RunFolder
    out = tmp_path_factory.mktemp("tiny_feeding_box_2d")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed), contextlib.redirect_stderr(io.StringIO()):
        assert main(["run", str(CASES / "tiny_feeding_box_2d.toml"), "--out", str(out),
                     "--overwrite"]) == 0
    run = RunFolder(out)
    return run, run.manifest(), printed.getvalue()


@pytest.fixture(scope="module")
def riser(tmp_path_factory):
    return _run("tiny_feeding_riser_2d", tmp_path_factory)


@pytest.fixture(scope="module")
def plate(tmp_path_factory):
    return _run("tiny_feeding_plate_2d", tmp_path_factory)


def _liquid_to_solid(run):
    """beta * (f_s at the end - f_s at the start) * m / rho_l over the melt, from the frames."""
    first, last = run.frame(0), run.frame(-1)
    melt = last["kind"] != WALL
    dfs = last["fs"][melt].astype(float) - first["fs"][melt]
    return A356_BETA * float(np.sum(dfs * last["mass"][melt] / RHO_L))


def test_closed_box_keeps_its_shrinkage_at_the_thermal_centre(box):
    run, m, printed = box
    assert m["status"] == "completed (all melt solid)"
    r = m["feeding"]
    assert r["analysed"] and r["complete"]
    assert r["pipe_m3"] == 0.0 and r["pipe_depth_m"] is None     # no feeder: no pipe
    # isolated from the start: the whole melt's shrinkage (beta x 20 x 14 mm) is porosity
    melt_volume = 0.020 * 0.014
    # (measured 0.25 % over: the section holds 20 x 14 cells and a few of the corner's)
    assert r["porosity_m3"] == pytest.approx(A356_BETA * melt_volume, rel=0.005)
    assert r["cut_off_regions"] == 1
    cut = r["cut_off"][0]
    assert cut["isolated_since_s"] == 0.0
    assert cut["liquid_at_isolation_m3"] == pytest.approx(melt_volume, rel=0.005)
    # the shrinkage of that last isolated liquid: all of it, in one cavity at the thermal
    # centre (10, 7) mm (measured 99.9 % of it, at (9.6, 6.9) mm)
    assert r["regions"] == 1
    big = r["porosity_regions"][0]
    assert big["volume_m3"] > 0.99 * r["porosity_m3"]
    assert np.allclose(big["centroid_m"], [0.010, 0.007], atol=0.7e-3)
    assert big["max_fraction"] == pytest.approx(1.0)
    last = run.frame(-1)
    melt = last["kind"] != WALL
    w = last["porosity"][melt] * last["mass"][melt] / RHO_L
    assert np.allclose(np.average(last["x"][melt], axis=0, weights=w), [0.010, 0.007],
                       atol=0.7e-3)
    # summary.json has the headline; the frame keeps every array besides
    s = json.loads(run.summary_path.read_text())["feeding"]
    assert s["analysed"] and s["porosity_cm2"] == pytest.approx(r["porosity_m3"] * 1e4)
    assert {"x", "T", "fs", "niyama", "porosity", "pipe", "t_solid"} <= set(last)
    # the command line's one line, and the picture
    line = [ln for ln in printed.splitlines() if "shrinkage porosity" in ln]
    assert len(line) == 1 and "1 cavity" in line[0] and "no pipe" in line[0]
    from taichi_cast.post.results import porosity_maps
    picture = porosity_maps(run.path)
    assert picture and run.porosity_picture.stat().st_size > 10_000


def test_a_riser_moves_the_porosity_out_of_the_plate(riser, plate):
    (run_r, m_r), (run_p, m_p) = riser, plate
    for m in (m_r, m_p):
        assert m["status"] == "completed (all melt solid)" and m["feeding"]["complete"]

    def in_plate(run):
        last = run.frame(-1)
        melt = (last["kind"] != WALL) & (last["x"][:, 1] < 0.008)      # the plate: z < 8 mm
        return float(np.sum(last["porosity"][melt] * last["mass"][melt] / RHO_L))

    without, with_riser = in_plate(run_p), in_plate(run_r)
    p = m_p["feeding"]
    # alone, the plate keeps it all, most in one cavity at its middle (measured 94 %, at
    # (20.1, 4.0) mm)
    assert without == pytest.approx(p["shrinkage_m3"], rel=0.02) and p["pipe_m3"] == 0.0
    assert p["porosity_regions"][0]["volume_m3"] > 0.85 * without
    assert np.allclose(p["porosity_regions"][0]["centroid_m"], [0.020, 0.004], atol=1.5e-3)
    # the criterion: with the riser at least 5 x smaller (measured: none left)
    assert with_riser * 5 < without
    r = m_r["feeding"]
    # the riser takes 95 % of it as a pipe from its open top (z = 28 mm), 3.7 mm deep, and
    # keeps the rest under it (a pocket cut off when the pipe froze over)
    assert r["pipe_m3"] > 0.9 * r["shrinkage_m3"]
    pipe = r["pipes"][0]
    assert pipe["top_m"] == pytest.approx(0.028, abs=0.5e-3)
    assert 0.024 < pipe["centroid_m"][0] < 0.040         # over the riser, x = 24..40 mm
    assert 0.002 < r["pipe_depth_m"] < 0.006
    for region in r["porosity_regions"]:
        assert region["centroid_m"][1] > 0.008            # in the riser


@pytest.mark.parametrize("name", ["box", "riser", "plate"])
def test_porosity_and_pipe_equal_the_liquid_to_solid_volume_change(name, request):
    run, m = request.getfixturevalue(name)[:2]
    r = m["feeding"]
    change = _liquid_to_solid(run)
    # the issue asks for 2 %; by construction it is round-off (float32 frames): 1e-3 here
    assert r["porosity_m3"] + r["pipe_m3"] == pytest.approx(change, rel=1e-3)
    assert abs(r["balance"]["relative_error"]) < 1e-4
    # and the per-particle fractions add up to the same
    last = run.frame(-1)
    melt = last["kind"] != WALL
    v = last["mass"][melt] / RHO_L
    assert np.sum((last["porosity"][melt] + last["pipe"][melt]) * v) == pytest.approx(
        change, rel=1e-3)
    assert last["porosity"].max() <= 1.0 and last["pipe"].max() <= 1.0
    # cavities are at least 2 x 2 cells; the smaller pockets are counted as dispersed, and the
    # split adds up
    assert all(c["cells"] >= r["cavity_min_cells"] == 4 for c in r["porosity_regions"])
    pockets = r["pockets_below_resolution"]
    assert all(c["cells"] < 4 for c in pockets["largest"])
    assert r["macro_porosity_m3"] + r["dispersed_porosity_m3"] == pytest.approx(
        r["porosity_m3"], rel=1e-9)
    assert pockets["volume_m3"] <= r["dispersed_porosity_m3"] * (1 + 1e-9)
