"""The corpus of bad inputs, through the command line as a user meets them: case files (syntax,
unknown keys, wrong types, wrong units, impossible values), STL files (empty, truncated, not STL,
holes, absurd size), processes (inlet outside the cavity, on the walls, decreasing shot profile,
pour below the solidus) and resources (too many particles, an unwritable output folder). Each must
end with exit code 2 and one paragraph naming the problem and the fix, never a traceback; and a
fuzzer (hypothesis) throws mutated case files at the parser, which must either accept a case whose
numbers are all finite or refuse it with a CaseError."""
import math
import struct
from pathlib import Path

import numpy as np
import pytest

from taichi_cast.cli import main
from test_bad_input import CASES, GOOD

HERE = Path(__file__).parent
MOULDS = HERE.parent / "moulds"
POUR = (MOULDS / "step_plate_pour_2d.toml").read_text().replace(
    'stl = "step_plate.stl"', f'stl = "{(MOULDS / "step_plate.stl").as_posix()}"')
SHOT = (MOULDS / "thin_lid_shot_2d.toml").read_text().replace(
    'stl = "thin_lid.stl"', f'stl = "{(MOULDS / "thin_lid.stl").as_posix()}"')


def _box_stl(path: Path, size=0.04, drop_face: bool = False, scale=1.0):
    import trimesh
    box = trimesh.creation.box(extents=[size, size * 0.75, size * 0.5])
    box.apply_translation(-box.bounds[0])
    if drop_face:
        box.update_faces(np.arange(len(box.faces)) > 1)
    box.apply_scale(scale)
    box.export(path)
    return path


def _stl_case(stl: Path, units="m") -> str:
    return f"""schema = 1
name = "stl_case"
dim = 3
end_time = 0.01
[sph]
spacing = 0.004
[mould]
stl = "{stl.as_posix()}"
units = "{units}"
material = "silica_sand"
[inlet]
shape = "disc"
centre = [0.02, 0.015, 0.03]
normal = [0.0, 0.0, -1.0]
radius = 0.006
material = "a356"
temperature = 700.0
velocity = 0.5
"""


def _truncated_binary_stl(path: Path):
    tri = struct.pack("<12fH", 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0)
    path.write_bytes(b"\0" * 80 + struct.pack("<I", 1000) + tri * 10)   # says 1000, holds 10
    return path


# name -> (make(tmp) -> argv, fragments the message must hold)
def _corpus():
    c = {}
    for name, (text, needles) in CASES.items():        # the case-file corpus of test_bad_input
        c[f"case/{name}"] = (lambda tmp, text=text: _run_case(tmp, text), needles)
    # more case files: units and values a user gets wrong
    c["case/spacing_in_mm"] = (lambda tmp: _run_case(tmp, GOOD.replace(
        "spacing = 0.005", "spacing = 5.0")), ["sph.spacing", "spacing"])
    c["case/end_time_zero"] = (lambda tmp: _run_case(tmp, GOOD.replace(
        "end_time = 1.0", "end_time = 0.0")), ["end_time", "greater than 0"])
    c["case/end_time_negative_by_set"] = (lambda tmp: [*_run_case(tmp, GOOD), "--set",
                                                       "end_time=-1"],
                                          ["end_time", "greater than 0", "--set end_time="])
    c["case/material_table_misspelt_key"] = (lambda tmp: _run_case(tmp, GOOD + (
        '\n[materials.mine]\nbase = "water"\ndensty = 990.0\n')),
        ["materials.mine.densty", "Did you mean 'density'", "Valid keys here: base, "])
    c["case/not_utf8"] = (lambda tmp: _run_file(tmp, b"\xff\xfe\x00garbage"), ["UTF-8"])
    c["case/nan_value"] = (lambda tmp: _run_case(tmp, GOOD.replace(
        "end_time = 1.0", "end_time = nan")), ["end_time", "got nan"])
    c["case/infinite_temperature"] = (lambda tmp: _run_case(tmp, GOOD.replace(
        'material = "water"', 'material = "water"\ntemperature = inf')),
        ["fluid[0].temperature", "finite"])
    c["case/set_without_value"] = (lambda tmp: ["run", str(_write(tmp, GOOD)), "--set",
                                                "sph.spacing", "--out", str(tmp / "o")],
                                   ["--set 'sph.spacing'", "KEY=VALUE"])
    c["case/set_unknown_key"] = (lambda tmp: ["run", str(_write(tmp, GOOD)), "--set",
                                              "sph.spacingg=0.01", "--out", str(tmp / "o")],
                                 ["sph.spacingg", "spacing"])
    # STL files
    c["stl/missing"] = (lambda tmp: ["mould", str(tmp / "nope.stl")], ["does not exist"])
    # a command-line path is read from the current folder; there is no case file
    c["stl/missing_relative"] = (lambda tmp: ["mould", "no_such_part.stl"],
                                 ["does not exist", "read from " + str(Path.cwd())])
    c["stl/a_folder"] = (lambda tmp: ["mould", str(tmp)], ["is a folder", "STL file inside"])
    c["stl/case_names_a_folder"] = (lambda tmp: _run_case(tmp, GOOD + (
        '\n[mould]\nstl = "."\nsection = {normal = "y", offset = 0.0}\n')),
        ["mould.stl = ", "is a folder", "STL file inside"])
    c["case/a_folder"] = (lambda tmp: ["run", str(tmp), "--out", str(tmp / "o")],
                          ["is a folder", ".toml case file"])
    c["stl/empty"] = (lambda tmp: ["mould", str(_bytes(tmp, b""))], ["empty"])
    c["stl/not_stl"] = (lambda tmp: ["mould", str(_bytes(tmp, b"\x89PNG\r\n\x1a\n" + bytes(300)))],
                        ["STL"])
    c["stl/truncated"] = (lambda tmp: ["mould", str(_truncated_binary_stl(tmp / "t.stl"))],
                          ["STL"])
    c["stl/ascii_cut_short"] = (lambda tmp: ["mould", str(_bytes(
        tmp, b"solid x\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n"))], ["STL"])
    c["stl/holes"] = (lambda tmp: ["mould", str(_box_stl(tmp / "h.stl", drop_face=True)),
                                   "--spacing", "0.004"], ["not watertight", "repair"])
    c["stl/absurd_size"] = (lambda tmp: ["mould", str(MOULDS / "plate_casting.stl"), "--units",
                                         "m", "--spacing", "0.004"], ["far too large", "units"])
    c["stl/metres_read_as_mm"] = (lambda tmp: ["mould", str(_box_stl(tmp / "b.stl")), "--units",
                                               "mm", "--spacing", "0.002"], ["units"])
    c["stl/in_a_case_with_holes"] = (lambda tmp: _run_case(tmp, _stl_case(
        _box_stl(tmp / "h.stl", drop_face=True))), ["not watertight", "repair"])
    # processes
    c["process/inlet_outside_the_cavity"] = (lambda tmp: _run_case(tmp, POUR.replace(
        "centre = [0.142, 0.104]", "centre = [0.02, 0.104]")), ["inlet", "opening"])
    c["process/inlet_on_the_walls"] = (lambda tmp: _run_case(tmp, POUR.replace(
        "centre = [0.142, 0.104]", "centre = [0.128, 0.06]")), ["inlet", "overlaps the walls"])
    c["process/pour_below_solidus"] = (lambda tmp: _run_case(tmp, POUR.replace(
        "temperature = 700.0", "temperature = 540.0", 1)),
        ["inlet.temperature", "solidus", "liquidus"])
    c["process/shot_profile_decreasing"] = (lambda tmp: _run_case(tmp, _decreasing_shot()),
                                            ["inlet.shot.profile", "not increasing"])
    c["process/shot_never_moves"] = (lambda tmp: _run_case(tmp, _still_shot()),
                                     ["inlet.shot.profile"])
    # resources
    c["resource/too_many_particles"] = (lambda tmp: _run_case(tmp, GOOD.replace(
        "spacing = 0.005", "spacing = 0.000005")), ["GiB", "sph.spacing"])
    c["resource/output_under_a_file"] = (lambda tmp: ["run", str(_write(tmp, GOOD)), "--out",
                                                      str(_bytes(tmp, b"x", "f.txt") / "out")],
                                         ["output folder", "--out"])
    c["case/cli_render_size"] = (lambda tmp: ["render", str(tmp), "--size", "1280x"],
                                     ["--size", "WIDTHxHEIGHT"])
    return c


def _write(tmp: Path, text: str, name="case.toml") -> Path:
    p = tmp / name
    p.write_text(text)
    return p


def _bytes(tmp: Path, data: bytes, name="bad.stl") -> Path:
    p = tmp / name
    p.write_bytes(data)
    return p


def _run_case(tmp: Path, text: str) -> list:
    return ["run", str(_write(tmp, text)), "--out", str(tmp / "out"), "--quiet", "--no-render"]


def _run_file(tmp: Path, data: bytes) -> list:
    return ["run", str(_bytes(tmp, data, "case.toml")), "--out", str(tmp / "out"), "--quiet"]


def _decreasing_shot():
    import re
    return re.sub(r"profile = \[.*?\]\]", "profile = [[0.0, 0.3], [0.004, 0.2], [0.002, 1.5]]",
                  SHOT, count=1, flags=re.S)


def _still_shot():
    import re
    return re.sub(r"profile = \[.*?\]\]", "profile = [[0.0, 0.0], [0.01, 0.0]]", SHOT, count=1,
                  flags=re.S)


CORPUS = _corpus()


def test_the_corpus_is_large_and_covers_every_kind():
    kinds = {name.split("/")[0] for name in CORPUS}
    assert kinds == {"case", "stl", "process", "resource"}
    assert len(CORPUS) >= 25
    assert sum(name.startswith("stl/") for name in CORPUS) >= 5


@pytest.mark.parametrize("name", sorted(CORPUS))
def test_bad_input_exit_2_one_paragraph_no_traceback(name, tmp_path, capsys):
    make, needles = CORPUS[name]
    argv = make(tmp_path)
    try:
        code = main(argv)
    except SystemExit as e:             # argparse's own usage errors
        code = e.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    msg = err[err.find("error:"):].strip()
    assert "\n\n" not in msg, msg          # one paragraph
    for needle in needles:
        assert needle.lower() in msg.lower(), (needle, msg)


# ------------------------------------------------------------------ fuzzing the case parser
hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

from taichi_cast.case import case_from_dict, tomllib  # noqa: E402
from taichi_cast.errors import CaseError  # noqa: E402

BASES = [tomllib.loads(GOOD), tomllib.loads(POUR), tomllib.loads(SHOT)]
VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12),
    st.lists(st.floats(-1e3, 1e3), max_size=4), st.lists(st.integers(-5, 5), max_size=4),
    st.dictionaries(st.text(max_size=6), st.integers(), max_size=2))


def _paths(node, prefix=()):
    if isinstance(node, dict):
        for k, v in node.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


def _finite(node) -> bool:
    if isinstance(node, float):
        return math.isfinite(node)
    if isinstance(node, dict):
        return all(_finite(v) for v in node.values())
    if isinstance(node, (list, tuple)):
        return all(_finite(v) for v in node)
    return True


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(base=st.sampled_from(range(len(BASES))), data=st.data())
def test_fuzzed_cases_are_accepted_or_refused_cleanly(base, data):
    import copy
    case = copy.deepcopy(BASES[base])
    for _ in range(data.draw(st.integers(1, 3))):
        paths = list(_paths(case))
        path = data.draw(st.sampled_from(paths))
        node = case
        for part in path[:-1]:
            node = node[part]
        action = data.draw(st.sampled_from(["replace", "delete", "add"]))
        if action == "delete" and isinstance(node, dict):
            del node[path[-1]]
        elif action == "add" and isinstance(node, dict):
            node[data.draw(st.text(min_size=1, max_size=8))] = data.draw(VALUES)
        else:
            node[path[-1]] = data.draw(VALUES)
    try:
        parsed = case_from_dict(case)
    except CaseError as err:
        assert str(err).strip()
        return
    assert _finite(parsed.to_dict()), "a non-finite number was accepted"


@settings(max_examples=200, deadline=None)
@given(text=st.text(max_size=200))
def test_fuzzed_toml_text_is_refused_cleanly(text, tmp_path_factory):
    from taichi_cast.case import load_case
    p = tmp_path_factory.mktemp("fuzz") / "case.toml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(CaseError):
        load_case(p)
