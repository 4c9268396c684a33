"""Runs end to end: determinism, the CLI contract, every shipped case, the benchmark."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import MOULDS
from physics_cases import dambreak_2d, pour_on_plate
from taichi_cast.post.folder import FRAME_PATTERN, RunFolder
from taichi_cast.simulation import Simulation

SHIPPED = sorted(MOULDS.glob("*.toml"))


@pytest.mark.parametrize("make", [
    lambda: dambreak_2d(spacing=0.005, sort_every=3),
    # slow (28-53 s): the flow case and the killed-and-resumed run's identical frames
    # (test_reliability.py, a pour with heat) keep determinism in the default suite
    pytest.param(lambda: pour_on_plate(spacing=0.002, end_time=0.05), marks=pytest.mark.slow)],
    ids=["flow", "thermal"])
def test_same_case_twice_gives_identical_snapshots(make):
    snaps = []
    for _ in range(2):
        sim = Simulation(make())
        sim.advance_to(0.03)
        snaps.append(sim.snapshot())
    for key in ("x", "v", "rho", "p", "T", "H", "fs", "kind", "t_frozen"):
        assert np.array_equal(snaps[0][key], snaps[1][key]), key
    assert snaps[0]["t"] == snaps[1]["t"]


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "taichi_cast.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


@pytest.mark.parametrize("case_file", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_every_shipped_case_runs_through_the_cli(case_file, tmp_path):
    out = tmp_path / "out"
    # --quick (twice the spacing), as a user's smoke check: every shipped case in seconds
    # (thin_lid_shot_2d 12 s instead of 22 at its own spacing, dambreak_3d 3 instead of 9);
    # rendering is tested in test_renderer.py (it would add ~3 s per case here)
    r = _cli("run", str(case_file), "--quick", "--out", str(out), "--end-time", "0.002",
             "--set", "output.fps=1000", "--set", "output.heat_frame_interval=0.001", "--quiet",
             "--no-render")
    assert r.returncode == 0, r.stderr
    run = RunFolder(out)
    frames = sorted(run.frames_dir.glob(FRAME_PATTERN))
    assert frames == [run.frame_path(k) for k in range(3)]
    manifest = run.manifest()
    # a pour 2 ms in has not filled its mould, and says so
    pour = manifest["fill"].get("ended_by") is not None
    pct = f"{100 * manifest['fill']['fill_fraction']:.1f} %"
    assert manifest["status"] == (f"completed (filled {pct} of the cavity)" if pour
                                  else "completed")
    assert manifest["fill"]["ended_by"] == ("end_time" if pour else None)
    assert manifest["simulated_time"] == pytest.approx(0.002)
    poured = manifest["fill"].get("mass_poured_kg", 0.0)
    left = sum(o["mass_kg"] for o in manifest["outflow"].values())
    assert manifest["fluid_mass_final"] + left == pytest.approx(
        manifest["fluid_mass_initial"] + poured, rel=1e-9, abs=1e-12)
    summary = run.summary()
    assert summary["case"] == manifest["case"] and summary["steps"] == manifest["steps"]
    if manifest["defects"]["analysed"]:
        assert set(summary["defect_flags"]) == {"misrun", "cold_shut", "entrapment"}
    for key in ("versions", "arch", "particles", "steps", "wall_s", "materials"):
        assert key in manifest
    with np.load(frames[-1]) as f:
        assert float(f["t"]) == pytest.approx(0.002)
        # particles in play: all but the inlet's pool still to be poured
        n = len(f["kind"])
        assert manifest["particles"]["fluid"] + manifest["particles"]["wall"] <= n <= \
            manifest["particles"]["total"]
        dim = f["x"].shape[1]
        for key, shape in (("x", (n, dim)), ("v", (n, dim)), ("rho", (n,)), ("p", (n,)),
                           ("T", (n,)), ("H", (n,)), ("fs", (n,)), ("kind", (n,)),
                           ("material", (n,)), ("t_frozen", (n,)), ("t_solid", (n,)),
                           ("cooling_rate", (n,)), ("thermal_gradient", (n,)), ("niyama", (n,)),
                           ("t_cold_shut", (n,)), ("entrapment", (n,)), ("misrun_front", (n,))):
            assert f[key].shape == shape, key
        # liquid, wall, frozen, inlet buffer, vented, spilled
        assert set(np.unique(f["kind"])) <= {0, 1, 2, 3, 5, 6}
    resolved = run.resolved_case_path.read_text()
    assert "sound_speed" in resolved and "wall_layers" in resolved


def test_casting_case_goes_heat_only_through_the_cli(tmp_path):
    """The shipped sand casting, with the flow cut at 10 ms: the heat-only stage takes over and
    steps far larger; every output records it."""
    out = tmp_path / "sand"
    r = _cli("run", str(MOULDS / "solidify_sand_2d.toml"), "--out", str(out), "--end-time", "4",
             "--set", "thermal.max_flow_time=0.01", "--set", "output.heat_frame_interval=1.0",
             "--quiet")
    assert r.returncode == 0, r.stderr
    run = RunFolder(out)
    m = run.manifest()
    st = m["stages"]
    assert m["solidification"]["heat_only_since_s"] == pytest.approx(0.01, abs=1e-4)
    assert st["heat"]["steps"] > 0 and st["flow"]["steps"] > 0
    assert st["heat"]["mean_dt_s"] > 50 * st["flow"]["mean_dt_s"]
    assert abs(m["solidification"]["enthalpy"]["imbalance_relative"]) < 1e-6
    frames = sorted(run.frames_dir.glob(FRAME_PATTERN))
    with np.load(frames[-1]) as f:
        assert float(f["t"]) == pytest.approx(4.0)
        melt = f["kind"] != 1
        assert f["T"][melt].min() < 700.0 and f["T"][~melt].max() > 20.0   # heat has moved
        assert np.all(f["v"][melt] == 0)


def test_quick_runs_a_case_coarse_and_short_with_every_output(tmp_path):
    out = tmp_path / "q"
    r = _cli("run", str(MOULDS / "step_plate_pour_2d.toml"), "--quick", "--out", str(out),
             "--quiet")
    assert r.returncode == 0, r.stderr
    run = RunFolder(out)
    resolved = run.resolved_case()
    assert resolved["sph"]["spacing"] == pytest.approx(0.003)          # twice the case's
    m = run.manifest()
    # 0.05 s of a pour that takes seconds: honest about it (issue 16)
    assert m["status"].startswith("completed (filled ")
    assert m["fill"]["ended_by"] == "end_time" and m["simulated_time"] == pytest.approx(0.05)
    assert m["frames"] >= 3 and m["fill"]["particles_emitted"] > 0
    assert run.fill_map_path.is_file()
    assert len(list(run.frames_dir.glob(FRAME_PATTERN))) == m["frames"]
    # every output, renders included: videos, result maps, history plot, ParaView series
    for path in (run.video_path("temperature"), run.video_path("fill"), run.result_maps_picture,
                 run.history_picture, run.paraview_dir / "melt.pvd",
                 run.paraview_dir / "mould.pvd", run.paraview_dir / "results.vtu",
                 run.summary_path):
        assert path.is_file(), path
    assert len(m["history"]["rows"]) == m["frames"]
    # the fill-time map runs downhill from the pour: melt reached first near the inlet
    from taichi_cast.post.results import particle_maps
    maps = particle_maps(out)
    inlet = np.asarray(resolved["inlet"]["centre"])
    dist = np.linalg.norm(maps["x"] - inlet, axis=1)
    ok = ~np.isnan(maps["fill_time"])
    near = maps["fill_time"][ok][dist[ok] < np.percentile(dist[ok], 25)]
    far = maps["fill_time"][ok][dist[ok] > np.percentile(dist[ok], 75)]
    assert near.mean() < far.mean()


def test_set_override_and_resolved_case(tmp_path):
    out = tmp_path / "o"
    r = _cli("run", str(MOULDS / "hydrostatic_2d.toml"), "--out", str(out), "--end-time", "0.002",
             "--set", "sph.spacing=0.01", "--set", 'name="renamed"', "--quiet")
    assert r.returncode == 0, r.stderr
    resolved = RunFolder(out).resolved_case()
    assert resolved["sph"]["spacing"] == 0.01
    assert resolved["name"] == "renamed"
    assert resolved["sph"]["sound_speed"] > 0


def test_bench_json():
    r = _cli("bench", "--particles", "3000", "--steps", "5", "--warmup", "1", "--support-ratio",
             "2", "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    for key in ("particles_fluid", "particles_wall", "neighbours_mean", "compile_s", "s_per_step",
                "particle_steps_per_s", "fluid_particle_steps_per_s", "pair_interactions_per_s"):
        assert key in res
    assert 2500 < res["particles_fluid"] < 3500
    # support 2 dx: a full 3D neighbourhood holds about 4/3 pi 2^3 = 33 particles
    assert 20 < res["neighbours_mean"] < 34
    assert res["pair_interactions_per_s"] == pytest.approx(
        res["fluid_particle_steps_per_s"] * res["neighbours_mean"])


def test_run_profile_times_every_kernel(tmp_path):
    """--profile: Taichi's kernel profiler, summed per kernel into run.json; the flow passes
    are there and the shares add up to one."""
    out = tmp_path / "out"
    r = _cli("run", str(MOULDS / "dambreak_2d.toml"), "--quick", "--end-time", "0.01",
             "--no-render", "--profile", "--out", str(out))
    assert r.returncode == 0, r.stderr
    prof = RunFolder(out).manifest()["profile"]
    names = {row["kernel"] for row in prof}
    assert {"rates", "integrate", "equation_of_state"} <= names, names
    assert sum(row["share"] for row in prof) == pytest.approx(1.0)
    steps = RunFolder(out).manifest()["steps"]
    # one record per launch of each of the kernel's parallel loops (rates has two)
    calls = next(row for row in prof if row["kernel"] == "rates")["calls"]
    assert calls >= steps and calls % steps == 0
    assert "rates" in r.stdout


def test_one_version_string_from_the_package_metadata():
    """pyproject.toml's version, read through the installed package's metadata, is
    taichi_cast.__version__, `taichi-cast --version` and run.json's; a source tree that was
    never installed says so instead of guessing."""
    import importlib.metadata

    import taichi_cast
    assert taichi_cast.__version__ == importlib.metadata.version("taichi_cast")
    r = _cli("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"taichi-cast {taichi_cast.__version__}"
    from taichi_cast.run.runner import versions
    assert versions()["taichi_cast"] == taichi_cast.__version__          # run.json's
    code = ("import importlib.metadata as m\n"
            "def missing(name):\n"
            "    raise m.PackageNotFoundError(name)\n"
            "m.version = missing\n"
            "import taichi_cast\n"
            "print(taichi_cast.__version__)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "0+unknown", r.stderr


def test_the_progress_bar_does_not_flood_a_log(tmp_path):
    """Progress written to a file or a pipe (not a terminal): a redraw at most every 10 s, so a
    run of a few seconds leaves a handful, not one per check (it once left thousands)."""
    r = _cli("run", str(MOULDS / "dambreak_2d.toml"), "--quick", "--no-render", "--out",
             str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr
    draws = r.stderr.count(" s simulated")
    assert 1 <= draws <= 6, r.stderr[-2000:]
    # the stage and the simulated time, no estimate over the case's end_time cap (it once
    # predicted hours for runs of minutes), no fill for a released block
    assert "flow 0.05 s simulated | " in r.stderr and "<" not in r.stderr, r.stderr[-2000:]
    assert "filled" not in r.stderr.split("dambreak_2d:")[0]


def test_the_progress_line_estimates_the_heat_only_stage_from_its_solid_fraction():
    """Time left = (1 - f_s) over the solid fraction's rate per wall second in the last frames;
    none in the flow stage, or before the rate is measurable."""
    from taichi_cast.run.progress import Progress
    bar = Progress(solidifies=True, pour=True)
    bar.frame(1.0, "flow", 0.5, 0.0, wall=5.0)
    assert bar.describe(1.0) == "flow 1 s simulated, filled 50 %"
    bar.frame(3.0, "heat", 1.0, 0.2, wall=10.0)
    assert bar.describe(3.0) == "heat only 3 s simulated, 20 % solid"
    bar.frame(30.0, "heat", 1.0, 0.4, wall=20.0)
    assert bar.describe(30.0).endswith("40 % solid, about 30 s left")
    bar.frame(60.0, "heat", 1.0, 0.5, wall=140.0)     # slower: the window's mean rate
    assert bar.describe(60.0).endswith("50 % solid, about 4 min left")   # 0.5 * 130 / 0.3
    bar.close()
