"""The scripts in examples/ run as a user would start them, each with a small budget: a part
poured from its STL, a what-if over the pour temperature, a run folder read and plotted."""
import runpy
import sys
from pathlib import Path

import pytest

from taichi_cast.post.folder import RunFolder

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _run(name: str, *argv, monkeypatch):
    monkeypatch.setattr(sys, "argv", [name, *argv])
    return runpy.run_path(str(EXAMPLES / name), run_name="example")["main"](list(argv))


@pytest.fixture(scope="module")
def poured(tmp_path_factory):
    out = tmp_path_factory.mktemp("examples") / "part"
    with pytest.MonkeyPatch.context() as mp:
        run = _run("pour_a_part.py", "--particles", "300", "--end-time", "0.1", "--no-render",
                   "--out", str(out), monkeypatch=mp)
    return out, run


def test_pour_a_part_writes_the_case_and_runs_it(poured):
    out, run = poured
    assert out.with_suffix(".toml").is_file() and RunFolder(out).manifest_path.is_file()
    assert run["status"].startswith("completed") and run["fill"]["mass_poured_kg"] > 0


def test_read_a_run_plots_the_melt(poured, tmp_path, monkeypatch):
    out, _ = poured
    picture = _run("read_a_run.py", str(out), str(tmp_path / "r.png"), monkeypatch=monkeypatch)
    assert Path(picture).stat().st_size > 10_000


def test_what_if_pour_temperature_runs_each_variant(tmp_path, monkeypatch):
    rows = _run("what_if_pour_temperature.py", "--quick", "--temperatures", "680,760", "--out",
                str(tmp_path), monkeypatch=monkeypatch)
    assert [r[0] for r in rows] == [680.0, 760.0]
    assert all(r[3].startswith("completed") for r in rows)
    assert rows[1][2] > rows[0][2] + 50          # the hotter pour's melt is hotter
