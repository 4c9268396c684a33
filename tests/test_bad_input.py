"""Bad input gets a clear message and exit code 2, never a traceback."""
import subprocess
import sys

import numpy as np
import pytest

from conftest import MOULDS
from taichi_cast.case import load_case
from taichi_cast.errors import CaseError
from taichi_cast.post.folder import RunFolder

GOOD = (MOULDS / "hydrostatic_2d.toml").read_text()


def _write(tmp_path, text, name="case.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "taichi_cast.cli", *args], capture_output=True,
                          text=True, timeout=300)


INLET = """
[inlet]
centre = [0.1, 0.17]
normal = [0.0, -1.0]
radius = 0.02
material = "water"
temperature = 20.0
"""

CASES = {
    "outlet_inverted": (GOOD + "\n[[outlet]]\nlower = [0.1, 0.0]\nupper = [0.05, 0.01]\n",
                        ["outlet[0].lower", "below"]),
    "outlet_wrong_dim": (GOOD + "\n[[outlet]]\nlower = [0.1, 0.0, 0.0]\nupper = [0.15, 0.01, 1]\n",
                         ["outlet[0].lower", "dim = 2"]),
    "inlet_speed_twice": (GOOD + INLET + "velocity = 0.5\n[inlet.shot]\nplunger_diameter = 0.05\n"
                          "profile = [[0.0, 0.1]]\n", ["exactly one of", "shot"]),
    "shot_decreasing": (GOOD + INLET + "[inlet.shot]\nplunger_diameter = 0.05\n"
                        "profile = [[0.0, 0.1], [0.02, 1.0], [0.01, 2.0]]\n",
                        ["inlet.shot.profile", "not increasing", "row 2"]),
    "render_odd_size": (GOOD + "\n[render]\nsize = [1281, 720]\n", ["render.size", "even"]),
    "render_unknown_mode": (GOOD + '\n[render]\nmodes = ["temprature"]\n',
                            ["render.modes", "temperature"]),
    "render_png": (GOOD + '\n[render]\npng = "every"\n', ["render.png", "'key'", "'all'"]),
    "negative_flow_rate": (GOOD + INLET + "mass_flow_rate = -2.0\n",
                           ["inlet.mass_flow_rate", "greater than 0"]),
    "toml_syntax": (GOOD.replace("spacing = 0.005", "spacing = = 0.005"), ["line", "column"]),
    "misspelt_key": (GOOD.replace("spacing =", "spacng ="), ["sph.spacng", "spacing"]),
    "unknown_table": (GOOD + "\n[ouput]\nfps = 3\n", ["ouput", "output"]),
    "wrong_type": (GOOD.replace("spacing = 0.005", 'spacing = "fine"'), ["sph.spacing"]),
    "spacing_negative": (GOOD.replace("spacing = 0.005", "spacing = -0.005"),
                         ["sph.spacing", "greater than 0"]),
    "smoothing_ratio": (GOOD.replace("spacing = 0.005", "spacing = 0.005\nsmoothing_ratio = 7"),
                        ["sph.smoothing_ratio", "2.5"]),
    "block_outside": (GOOD.replace("upper = [0.2, 0.15]", "upper = [0.3, 0.15]"),
                      ["fluid[0]", "outside the domain"]),
    "unknown_material": (GOOD.replace('"water"', '"watr"'), ["fluid[0].material", "water"]),
    "bad_choice": (GOOD.replace('walls = "box"', 'walls = "boxes"'), ["domain.walls", "box"]),
    "wrong_dim_vector": (GOOD.replace("lower = [0.0, 0.0]\nupper = [0.2, 0.2]",
                                      "lower = [0.0, 0.0, 0.0]\nupper = [0.2, 0.2, 0.2]"),
                         ["domain.lower", "dim = 2"]),
    "schema": (GOOD.replace("schema = 1", "schema = 9"), ["schema 9"]),
    "missing_key": (GOOD.replace("end_time = 1.0\n", ""), ["end_time", "missing"]),
    "below_absolute_zero": (GOOD.replace('material = "water"', 'material = "water"\ntemperature = -300'),
                            ["temperature", "absolute zero"]),
    # thermal data
    "solidus_above_liquidus": (GOOD + '\n[materials.hot_a356]\nbase = "a356"\nsolidus = 700.0\n',
                               ["materials.hot_a356", "solidus = 700", "above liquidus", "swap"]),
    "negative_conductivity": (GOOD + '\n[materials.alloy]\nbase = "a356"\nconductivity = -5.0\n',
                              ["materials.alloy.conductivity = -5", "positive"]),
    "zero_specific_heat": (GOOD + '\n[materials.alloy]\nbase = "a356"\nspecific_heat_solid = 0.0\n',
                           ["materials.alloy.specific_heat_solid = 0", "positive"]),
    "zero_density": (GOOD + '\n[materials.alloy]\ndensity = 0.0\nconductivity = 1.0\n',
                     ["materials.alloy.density = 0", "positive"]),
    "no_base_no_density": (GOOD + '\n[materials.alloy]\nconductivity = 1.0\n',
                           ["materials.alloy", "density"]),
    "half_a_freezing_range": (GOOD + '\n[materials.alloy]\ndensity = 2000.0\nliquidus = 600.0\n',
                              ["materials.alloy", "solidus and liquidus"]),
    "melt_below_solidus": (GOOD.replace('material = "water"', 'material = "a356"\ntemperature = 500'),
                           ["fluid[0].temperature = 500", "solidus 557.28", "above the liquidus"]),
    "melt_already_rigid": (GOOD.replace('material = "water"', 'material = "a356"\ntemperature = 570'),
                           ["fluid[0].temperature = 570", "rigid"]),
    "melt_without_temperature": (GOOD.replace('material = "water"', 'material = "a356"'),
                                 ["fluid[0].temperature is missing", "liquidus is 615.49"]),
    "mould_below_absolute_zero": (GOOD + '\n[mould]\nmaterial = "silica_sand"\ntemperature = -400\n',
                                  ["mould.temperature", "absolute zero"]),
    "unknown_mould_material": (GOOD + '\n[mould]\nmaterial = "sand"\n',
                               ["mould.material = 'sand'", "silica_sand"]),
    "convection_without_htc": (GOOD + '\n[mould]\nmaterial = "silica_sand"\nexterior = "convection"\n',
                               ["exterior_htc"]),
    "mould_is_not_a_melt": (GOOD.replace('material = "water"', 'material = "silica_sand"'),
                            ["fluid[0].material = 'silica_sand'", "not a liquid"]),
    "wall_face_not_in_2d": (GOOD.replace('walls = "box"', 'walls = "box"\nwall_faces = ["-y", "+z"]'),
                            ["wall_faces", "'+z'", "2D"]),
    "diffusion_number": (GOOD + '\n[thermal]\ndiffusion_number = 0.5\n',
                         ["thermal.diffusion_number", "0.25"]),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_case_errors_name_the_problem(tmp_path, name):
    text, needles = CASES[name]
    with pytest.raises(CaseError) as err:
        load_case(_write(tmp_path, text))
    msg = str(err.value)
    for needle in needles:
        assert needle in msg, (needle, msg)


def test_cli_bad_case_exit_code_2_without_traceback(tmp_path):
    p = _write(tmp_path, GOOD.replace("spacing =", "spacng ="))
    r = _cli("run", str(p), "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert "did you mean 'spacing'" in r.stderr.lower()


def test_cli_missing_case_file(tmp_path):
    r = _cli("run", str(tmp_path / "nope.toml"))
    assert r.returncode == 2 and "does not exist" in r.stderr and "Traceback" not in r.stderr


def test_too_many_particles_refused_before_allocating(tmp_path):
    p = _write(tmp_path, (MOULDS / "dambreak_3d.toml").read_text().replace(
        "spacing = 0.01 ", "spacing = 0.0002 "))
    r = _cli("run", str(p), "--out", str(tmp_path / "o"))
    assert r.returncode == 2, r.stderr
    assert "GiB" in r.stderr and "sph.spacing" in r.stderr and "Traceback" not in r.stderr


def test_unstable_run_stops_with_diagnosis_and_keeps_frames(tmp_path):
    # a sound speed far below the flow speed: the liquid compresses far beyond 1 %
    p = _write(tmp_path, (MOULDS / "dambreak_2d.toml").read_text().replace(
        "spacing = 0.0025", "spacing = 0.005\nsound_speed = 0.3"))
    out = tmp_path / "o"
    r = _cli("run", str(p), "--out", str(out), "--quiet")
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert "sound_speed" in r.stderr
    run = RunFolder(out)
    manifest = run.manifest()
    assert manifest["status"] == "unstable"
    assert "less than 10 x" in r.stderr and manifest["warnings"]
    assert len(run.frames()) >= 1
    # the diagnostic frame: the state where it went wrong, the suspects marked and drawn
    import numpy as np
    with np.load(run.diagnostic_path) as d:
        assert d["suspect"].any() and len(d["suspect"]) == len(d["kind"])
    assert run.diagnostic_picture.stat().st_size > 1000


def test_missing_gpu_backend_is_a_clear_error(tmp_path):
    r = _cli("run", str(MOULDS / "hydrostatic_2d.toml"), "--out", str(tmp_path / "o"),
             "--end-time", "0.001", "--arch", "cuda", "--quiet")
    if r.returncode == 0:
        pytest.skip("this machine has CUDA")
    assert r.returncode == 2 and "--arch cpu" in r.stderr and "Traceback" not in r.stderr


def test_liquid_leaving_an_open_domain_is_diagnosed():
    from taichi_cast.errors import InstabilityError
    from taichi_cast.simulation import Simulation

    case = load_case(MOULDS / "hydrostatic_2d.toml", ["domain.walls=\"none\""])
    sim = Simulation(case)
    with pytest.raises(InstabilityError) as err:
        sim.advance_to(0.2)
    msg = str(err.value)
    assert "left the domain" in msg and "walls = 'none'" in msg
    # the example is a real particle: its id, where it is (outside the box) and how fast it went
    import re
    m = re.search(r"for example particle (\d+) at \(([^)]*)\) m, moving at ([\d.e+-]+) m/s", msg)
    assert m, msg
    pid, where, speed = int(m.group(1)), [float(v) for v in m.group(2).split(",")], float(m.group(3))
    snap = sim.snapshot()
    assert 0 <= pid < sim.n_fluid
    assert np.allclose(snap["x"][pid], where, rtol=1e-3, atol=1e-6)
    lo, hi = np.asarray(case.domain.lower), np.asarray(case.domain.upper)
    assert np.any((snap["x"][pid] < lo) | (snap["x"][pid] > hi))
    # printed to 3 significant digits: within half a unit of the third
    assert speed == pytest.approx(float(np.linalg.norm(snap["v"][pid])), rel=5e-3)


def test_an_outlet_no_melt_can_reach_is_refused(tmp_path):
    """An outlet box far outside the tank: named, with the domain's extent, exit code 2."""
    p = _write(tmp_path, GOOD + "\n[[outlet]]\nname = \"vent\"\nlower = [1.0, 1.0]\n"
                              "upper = [1.1, 1.1]\n")
    r = _cli("run", str(p), "--out", str(tmp_path / "out"), "--end-time", "0.001", "--quiet")
    assert r.returncode == 2, r.stderr
    assert "outlet[0] ('vent'" in r.stderr and "touches neither" in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("value, says", [
    ('"perfekt"', "give a coefficient in W/m^2/K (a number), \"perfect\" for perfect contact "
                  "or a table (al_sand_htc, steel_sand_htc)"),
    ("-5.0", "must be > 0 W/m^2/K"),
    ("0.0", "must be > 0 W/m^2/K")])
def test_a_bad_interface_coefficient_is_named(value, says):
    with pytest.raises(CaseError) as err:
        load_case(MOULDS / "step_plate_2d.toml", [f"mould.interface_htc={value}"])
    assert "key 'mould.interface_htc'" in str(err.value) and says in str(err.value)
    assert ".float" not in str(err.value) and "literal" not in str(err.value)
