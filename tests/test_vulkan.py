"""The GPU code path against the CPU (issue 17 item 2): `--arch vulkan`, which Mesa's lavapipe runs
on the CPU where there is no GPU, through the real command line. A 3D case and an STL thermal case
run on both archs and must agree: particle counts, the melt's centroid and positions, the
temperatures, the enthalpy balance, and for a pour into an STL die (a slow test: lavapipe takes
34 s for it) the mass entered and the fill fraction; the bench, the renderer and the viewer run
there. Skipped, with the reason, where no Vulkan driver exists.

How close the archs must be: both compute in the same precision with the same formulas, but a GPU
backend may sum a particle's neighbours in another order (its scatter uses atomics, which order the
particles inside a cell arbitrarily, and the compilers fuse operations differently), so they can
differ by f32 rounding, which a splashing flow amplifies. Measured here (lavapipe against x64):
the 3D dam break's centroid 2e-8 spacings apart after 0.01 s (5e-8 after 0.02 s), its worst
particle 6e-7 (2e-6); the pour's centroid 1e-5, worst particle 1e-3 after 0.05 s; temperatures
within 6e-5 K. The tolerances sit
far above that and far below what a fault in data movement does (the fault this item was filed
for zeroed components: particle 1 read y = 0 instead of 0.01, a whole spacing, and thousands of
particles left the domain within 25 steps).
"""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import MOULDS
from taichi_cast.kinds import FLUID, WALL
from taichi_cast.post.folder import RunFolder

CHECK_VULKAN = ("import sys\nfrom taichi_cast import runtime\nfrom taichi_cast.errors import "
                "TaichiCastError\ntry:\n    runtime.init('vulkan')\nexcept TaichiCastError as e:\n"
                "    print(e)\n    sys.exit(77)\n")


def _cli(*args, timeout=600):
    # lavapipe runs its shaders on one thread: the suite's other worker has the other core
    env = {**os.environ, "LP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "taichi_cast.cli", *args], capture_output=True,
                          text=True, timeout=timeout, env=env)


@pytest.fixture(scope="module")
def vulkan():
    r = subprocess.run([sys.executable, "-c", CHECK_VULKAN], capture_output=True, text=True,
                       timeout=120)
    if r.returncode != 0:
        pytest.skip(skip_reason(r))


def skip_reason(r) -> str:
    """One readable line: the package's own message (on stdout, exit 77), else the last line of
    Taichi's log without its colour codes and stamps."""
    import re
    ours = [ln for ln in r.stdout.splitlines() if "--arch vulkan" in ln]
    if ours:
        why = ours[-1]
    else:
        lines = [re.sub(r"\x1b\[[0-9;]*m", "", ln).strip() for ln in r.stderr.splitlines()]
        lines = [re.sub(r"^\[\w \d/:.]+\] (\[[^]]*\] )?", "", ln) for ln in lines if ln]
        why = lines[-1] if lines else f"exit {r.returncode}"
    return (f"no Vulkan driver here (on Debian/Ubuntu without a GPU: apt install "
            f"mesa-vulkan-drivers libvulkan1): {why[:160]}")


def test_the_skip_reason_is_one_readable_line(tmp_path):
    """Without a Vulkan driver the tests skip with one line saying why (it once printed 300
    characters of Taichi's log, colour codes and all)."""
    script = tmp_path / "check.py"
    script.write_text(CHECK_VULKAN)
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       timeout=120, env={**os.environ, "VK_ICD_FILENAMES": "/no/such/icd.json"})
    assert r.returncode == 77
    why = skip_reason(r)
    assert "\n" not in why and "\x1b" not in why and "[W " not in why, why
    assert why.endswith("Check the GPU driver, or run with --arch cpu."), why


def _run_both(tmp_path_factory, name, case, *extra):
    """The case on the CPU and on Vulkan, the same options: {arch: (out dir, run.json, last
    frame)}."""
    runs = {}
    for arch in ("cpu", "vulkan"):
        out = tmp_path_factory.mktemp(f"{name}_{arch}") / "out"
        r = _cli("run", str(case), "--arch", arch, "--out", str(out), "--quiet", *extra)
        assert r.returncode == 0, f"{arch}: {r.stderr[-2000:]}"
        run = RunFolder(out)
        runs[arch] = (out, run.manifest(), dict(np.load(run.frames()[-1])))
    return runs


@pytest.fixture(scope="module")
def dambreak_3d(vulkan, tmp_path_factory):
    # rendered, so that the renderer's test below has frames to draw on both archs; with the
    # surface tension on, so that its pass (and the normals and curvatures it keeps in the state
    # struct, f64 tree and all) runs on both, with the contact line force of a wetted tank
    return _run_both(tmp_path_factory, "dambreak_3d", MOULDS / "dambreak_3d.toml", "--quick",
                     "--end-time", "0.01", "--set", "output.fps=200", "--set",
                     "sph.surface_tension=true", "--set", 'materials.tank.base="silica_sand"',
                     "--set", "materials.tank.contact_angle=90", "--set",
                     'mould.material="tank"', "--no-render")


def _agree(runs, dx, centroid_tol, position_tol):
    (_, m_cpu, cpu), (_, m_vk, vk) = runs["cpu"], runs["vulkan"]
    assert m_vk["arch"] == "vulkan" and m_cpu["arch"] == "cpu"
    assert m_vk["steps"] == m_cpu["steps"]
    for k in np.unique(cpu["kind"]):
        assert np.sum(vk["kind"] == k) == np.sum(cpu["kind"] == k), f"kind {k}"
    np.testing.assert_array_equal(vk["kind"], cpu["kind"])
    melt = (cpu["kind"] != WALL) & (cpu["kind"] < 4)
    assert melt.sum() > 100
    shift = np.abs(vk["x"][melt].mean(0) - cpu["x"][melt].mean(0)).max()
    worst = np.abs(vk["x"][melt] - cpu["x"][melt]).max()
    print(f"centroid {shift / dx:.2e} dx apart, worst particle {worst / dx:.2e} dx")
    assert shift < centroid_tol * dx
    assert worst < position_tol * dx
    # the walls are where the CPU put them, bit for bit (the fault moved them)
    np.testing.assert_array_equal(vk["x"][cpu["kind"] == WALL], cpu["x"][cpu["kind"] == WALL])
    return m_cpu, m_vk, cpu, vk


def test_3d_dam_break_on_vulkan_matches_the_cpu(dambreak_3d):
    m_cpu, m_vk, cpu, vk = _agree(dambreak_3d, dx=0.02,   # --quick: twice the case's 0.01 m
                                  centroid_tol=1e-4, position_tol=1e-2)
    fluid = cpu["kind"] == FLUID
    assert np.abs(vk["v"][fluid] - cpu["v"][fluid]).max() < 1e-3   # m/s, of ~1 m/s
    assert m_vk["health"]["max_density_deviation"] == pytest.approx(
        m_cpu["health"]["max_density_deviation"], abs=1e-3)


def test_stl_thermal_case_on_vulkan_matches_the_cpu(vulkan, tmp_path_factory):
    """A356 cooling in the STL crucible (crucible_cup --quick: H13, a convecting exterior, the
    heat-only stage from the start, its neighbour lists): the same temperatures, solid fractions
    and enthalpy on both archs, enthalpy conserved on both."""
    runs = _run_both(tmp_path_factory, "crucible_cup", MOULDS / "crucible_cup.toml", "--quick",
                     "--no-render")
    (_, m_cpu, cpu), (_, m_vk, vk) = runs["cpu"], runs["vulkan"]
    assert m_vk["steps"] == m_cpu["steps"] and m_vk["particles"] == m_cpu["particles"]
    np.testing.assert_array_equal(vk["kind"], cpu["kind"])
    np.testing.assert_array_equal(vk["x"], cpu["x"])                # nothing moves: bit for bit
    melt = cpu["kind"] != WALL
    assert 700.0 - cpu["T"][melt].mean() > 50.0                     # it cooled
    assert np.abs(vk["T"] - cpu["T"]).max() < 0.01
    assert np.abs(vk["fs"] - cpu["fs"]).max() < 1e-4
    e_cpu, e_vk = (m["solidification"]["enthalpy"] for m in (m_cpu, m_vk))
    for e in (e_cpu, e_vk):
        assert abs(e["imbalance_relative"]) < 1e-7
        assert e["through_exterior_J"] < 0.0
    assert e_vk["now_J"] == pytest.approx(e_cpu["now_J"], rel=1e-6)


@pytest.mark.slow
def test_stl_thermal_pour_on_vulkan_matches_the_cpu(vulkan, tmp_path_factory):
    """The pour into the STL die (gravity_plate --quick, 0.05 s: the inlet, the fill, conduction
    with the mould's pairs on their own cadence): the same melt entered, the same fill, enthalpy
    conserved on both, the temperatures the same to 0.01 K."""
    runs = _run_both(tmp_path_factory, "gravity_plate", MOULDS / "gravity_plate.toml", "--quick",
                     "--end-time", "0.05", "--no-render")
    m_cpu, m_vk, cpu, vk = _agree(runs, dx=0.004, centroid_tol=1e-3, position_tol=0.05)
    f_cpu, f_vk = m_cpu["fill"], m_vk["fill"]
    assert f_vk["particles_emitted"] == f_cpu["particles_emitted"] > 0
    assert f_vk["mass_entered_kg"] == pytest.approx(f_cpu["mass_entered_kg"], rel=1e-3)
    assert f_vk["fill_fraction"] == pytest.approx(f_cpu["fill_fraction"], abs=0.01)
    assert f_cpu["fill_fraction"] > 0.01
    e_cpu, e_vk = (m["solidification"]["enthalpy"] for m in (m_cpu, m_vk))
    for e in (e_cpu, e_vk):
        assert abs(e["imbalance_relative"]) < 1e-7
    assert e_vk["now_J"] == pytest.approx(e_cpu["now_J"], rel=1e-6)
    melt = (cpu["kind"] != WALL) & (cpu["kind"] < 4)
    assert np.abs(vk["T"][melt] - cpu["T"][melt]).max() < 0.01
    die = cpu["kind"] == WALL
    assert vk["T"][die].max() > 300.0 + 0.1                    # the die took heat, on both
    assert np.abs(vk["T"][die] - cpu["T"][die]).max() < 0.01


def test_bench_runs_on_vulkan(vulkan):
    runs = {}
    for arch in ("cpu", "vulkan"):
        r = _cli("bench", "--arch", arch, "--particles", "4000", "--steps", "5", "--warmup", "2",
                 "--json")
        assert r.returncode == 0, r.stderr[-2000:]
        runs[arch] = json.loads(r.stdout)
    assert runs["vulkan"]["arch"] == "vulkan"
    for key in ("particles_fluid", "particles_wall"):
        assert runs["vulkan"][key] == runs["cpu"][key]
    assert runs["vulkan"]["s_per_step"] > 0
    assert runs["vulkan"]["neighbours_mean"] == pytest.approx(runs["cpu"]["neighbours_mean"],
                                                              rel=0.02)


def test_renderer_draws_the_same_frame_on_vulkan(dambreak_3d):
    """`taichi-cast render --arch vulkan` draws the frames the CPU draws (the vulkan run's own
    frames, drawn on both archs: the same pixels to within antialiasing of rounding)."""
    import imageio.v2 as iio
    out = dambreak_3d["vulkan"][0]
    pictures = {}
    for arch in ("cpu", "vulkan"):
        r = _cli("render", str(out), "--arch", arch, "--size", "320x180", "--fps", "10")
        assert r.returncode == 0, r.stderr[-2000:]
        pngs = sorted(out.rglob("*.png"))
        assert pngs, list(out.iterdir())
        pictures[arch] = iio.imread(pngs[-1]).astype(float)
    assert pictures["vulkan"].shape == pictures["cpu"].shape
    differ = np.abs(pictures["vulkan"] - pictures["cpu"]).max(-1) > 8
    assert pictures["cpu"].std() > 5                             # a picture, not a blank
    assert differ.mean() < 0.01


def test_viewer_offscreen_on_vulkan(vulkan, tmp_path):
    from taichi_cast.viewer import viewer_unavailable
    why = viewer_unavailable(offscreen=True)
    if why:
        pytest.skip(f"no Vulkan here for GGUI off-screen: {why[:120]}")
    png = tmp_path / "view.png"
    r = _cli("view", str(MOULDS / "dambreak_3d.toml"), "--quick", "--arch", "vulkan",
             "--offscreen", "--frames", "3", "--play", "--size", "320x180", "--screenshot",
             str(png), "--out", str(tmp_path / "out"), timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "3 redraws" in r.stdout
    import imageio.v2 as iio
    assert iio.imread(png).shape[:2] == (180, 320)
