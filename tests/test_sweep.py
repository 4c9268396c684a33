"""What-if sweeps: parsing the variants, the what-if names, and real sweeps of a tiny cooling case
locally (through the CLI and the Python API) and on a Dask LocalCluster."""
import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from taichi_cast.errors import CaseError, TaichiCastError
from taichi_cast.post.folder import RunFolder
from taichi_cast.run.sweeps import grid, parse_vary, read_variants, sweep
from taichi_cast.case.whatif import apply_change, changed, current_value

TINY = Path(__file__).parent / "cases" / "tiny_cooling_2d.toml"


# ------------------------------------------------------------------ parsing
def test_parse_vary_lists_ranges_and_errors():
    assert parse_vary("melt.temperature=680,700,720") == ("melt.temperature", [680, 700, 720])
    assert parse_vary("fluid[0].upper=[0.02, 0.01],[0.01,0.01]") == \
        ("fluid[0].upper", [[0.02, 0.01], [0.01, 0.01]])
    key, vals = parse_vary("mould.temperature=100:300:3")
    assert key == "mould.temperature" and vals == pytest.approx([100, 200, 300])
    assert parse_vary('mould.material="h13_steel",silica_sand')[1] == ["h13_steel", "silica_sand"]
    for bad in ("melt.temperature", "=1,2", "melt.temperature=", "melt.temperature=1,,2",
                "x=1:2:0"):
        with pytest.raises(TaichiCastError):
            parse_vary(bad)


def test_grid_product_and_zip():
    g = grid({"a": [1, 2], "b": [10, 20, 30]})
    assert len(g) == 6 and g[0] == {"a": 1, "b": 10} and g[-1] == {"a": 2, "b": 30}
    assert grid({"a": [1, 2], "b": [10, 20]}, paired=True) == [{"a": 1, "b": 10},
                                                                {"a": 2, "b": 20}]
    with pytest.raises(TaichiCastError, match="same length"):
        grid({"a": [1, 2], "b": [10]}, paired=True)


def test_variants_csv(tmp_path):
    f = tmp_path / "v.csv"
    f.write_text("melt.temperature,mould.material\n680,h13_steel\n720,\"silica_sand\"\n")
    assert read_variants(f) == [{"melt.temperature": 680, "mould.material": "h13_steel"},
                                {"melt.temperature": 720, "mould.material": "silica_sand"}]
    f.write_text("melt.temperature,mould.temperature\n680\n")
    with pytest.raises(TaichiCastError, match="line 2: 1 values for 2 keys"):
        read_variants(f)


def test_what_if_names_touch_every_key_they_stand_for():
    data = {"inlet": {"temperature": 700.0, "head": 0.05},
            "fluid": [{"temperature": 690.0}, {"temperature": 680.0}]}
    d = changed(data, {"melt.temperature": 650, "pour.velocity": 0.4})
    assert d["inlet"]["temperature"] == 650 and [b["temperature"] for b in d["fluid"]] == [650] * 2
    assert d["inlet"]["velocity"] == 0.4 and "head" not in d["inlet"]
    assert data["inlet"]["temperature"] == 700.0          # the original is untouched
    shot = {"inlet": {"temperature": 680.0, "shot": {"profile": [[0, 0.2], [0.01, 1.5]]}}}
    d = changed(shot, {"shot.speed": 3.0})
    assert np.allclose(d["inlet"]["shot"]["profile"], [[0.0, 0.4], [0.01, 3.0]])
    assert current_value(d, "shot.speed") == 3.0
    with pytest.raises(CaseError, match="shot.speed"):
        apply_change(changed(shot, {}), "pour.velocity", 1.0)
    with pytest.raises(CaseError, match="no \\[inlet\\]|has none"):
        apply_change({"fluid": []}, "pour.velocity", 1.0)
    with pytest.raises(CaseError, match="takes a number"):
        apply_change(data, "melt.temperature", "hot")
    # any case key works too, list items included
    d = changed(data, {"fluid[1].temperature": 600, "mould.temperature": 250})
    assert d["fluid"][1]["temperature"] == 600 and d["mould"]["temperature"] == 250
    with pytest.raises(CaseError, match="\\[5\\] does not exist"):
        apply_change(data, "fluid[5].temperature", 1.0)


# ------------------------------------------------------------------ real sweeps
def _csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_sweep_cli_then_api_rerun_skips_done_variants(tmp_path):
    """Two temperatures and a variant that fails at run time (too many particles for memory):
    the failure is a row with its error, not the end of the sweep; the hotter melt solidifies
    later; a repeat through the Python API reuses the completed variants."""
    out = tmp_path / "sw"
    vfile = tmp_path / "variants.csv"
    vfile.write_text("melt.temperature,sph.spacing\n680,0.001\n720,0.001\n700,1e-6\n")
    r = subprocess.run([sys.executable, "-m", "taichi_cast.cli", "sweep", str(TINY),
                        "--variants", str(vfile), "--out", str(out), "--no-render", "--jobs", "2"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    rows = _csv(out / "sweep.csv")
    assert [row["melt.temperature"] for row in rows] == ["680", "720", "700"]
    assert [row["sph.spacing"] for row in rows] == ["0.001", "0.001", "1e-06"]
    cold, hot, bad = rows
    assert cold["status"].startswith("completed") and hot["status"].startswith("completed")
    t_cold, t_hot = (float(x["time_to_full_solidification_s"]) for x in (cold, hot))
    print(f"solid after {t_cold:.3f} s (680 C) and {t_hot:.3f} s (720 C)")
    assert t_hot > t_cold * 1.03
    assert bad["status"].startswith("failed") and "particles would need" in bad["error"]
    assert "raise sph.spacing" in bad["error"]
    for row in (cold, hot):
        folder = RunFolder(row["folder"])
        assert folder.summary_path.is_file() and folder.variant_case_path.is_file()
        assert float(row["wall_s"]) > 0
    # the montage: both completed variants side by side, labelled, one colour scale
    import imageio.v2 as iio
    pic = iio.imread(out / "montage.png")
    assert pic.shape[1] > 2 * 640 and pic.shape[0] == 360
    assert pic[:, :640].std() > 5 and pic[:, 640:1280].std() > 5
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["montage"]["tiles"] == 2 and meta["montage"]["scale"] == [200.0, 720.0]
    assert iio.get_reader(out / "montage.mp4").count_frames() >= 2

    lines = []
    res = sweep(TINY, variants=[{"melt.temperature": 680, "sph.spacing": 0.001},
                                {"melt.temperature": 720, "sph.spacing": 0.001}],
                out=out, render=False, montage=False, log=lines.append)
    assert "2 to run" not in lines[0] and "2 done before" in lines[0]
    assert [row["reused"] for row in res.rows] == [True, True]
    assert res.rows[0]["time_to_full_solidification_s"] == pytest.approx(t_cold)
    assert res.parameters == ["melt.temperature", "sph.spacing"]


def test_sweep_invalid_everywhere_is_one_clear_error(tmp_path):
    r = subprocess.run([sys.executable, "-m", "taichi_cast.cli", "sweep", str(TINY),
                        "--vary", "melt.temprature=680,700", "--out", str(tmp_path / "x")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "melt.temprature" in r.stderr or "temprature" in r.stderr
    r = subprocess.run([sys.executable, "-m", "taichi_cast.cli", "sweep", str(TINY),
                        "--out", str(tmp_path / "x")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--vary" in r.stderr


def test_sweep_on_a_dask_local_cluster_gives_the_same_table(tmp_path):
    distributed = pytest.importorskip("distributed")
    variants = [{"melt.temperature": 680}, {"melt.temperature": 720}]
    local = sweep(TINY, variants=variants, out=tmp_path / "local", render=False, montage=False,
                  threads=1, log=None)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        remote = sweep(TINY, variants=variants, out=tmp_path / "dask", render=False,
                       montage=False, threads=1, client=client, log=None)
    assert remote.columns == local.columns
    for a, b in zip(local.rows, remote.rows):
        assert a["melt.temperature"] == b["melt.temperature"]
        assert a["status"] == b["status"] and a["status"].startswith("completed")
        assert a["steps"] == b["steps"]
        assert b["time_to_full_solidification_s"] == pytest.approx(
            a["time_to_full_solidification_s"], rel=1e-9)
        assert a["variant"] == b["variant"] and b["folder"].startswith(str(tmp_path / "dask"))
    assert np.diff([r["time_to_full_solidification_s"] for r in remote.rows])[0] > 0


def test_unreachable_scheduler_is_a_clear_error(tmp_path):
    pytest.importorskip("distributed")
    with pytest.raises(TaichiCastError, match="cannot reach the Dask scheduler.*dask scheduler"):
        sweep(TINY, variants=[{"melt.temperature": 680}], out=tmp_path / "x",
              scheduler="tcp://127.0.0.1:1", connect_timeout=1.0, log=None)


def test_an_interrupted_variant_is_resumed_not_restarted(tmp_path):
    """A variant whose folder holds an interrupted run of the same case and options (and a valid
    checkpoint) goes on with --resume; another key, or no checkpoint, starts anew."""
    from taichi_cast.run import checkpoint
    from taichi_cast.run.sweeps import _interrupted_before, plan
    v = plan(TINY, [{"melt.temperature": 700}], tmp_path)[0]
    v.folder.mkdir(parents=True)
    rec = {"key": v.key, "status": "failed (interrupted)"}
    run = RunFolder(v.folder)
    run.variant_path.write_text(json.dumps(rec))
    assert not _interrupted_before(v)                  # no checkpoint yet
    checkpoint.write(run.checkpoint_path(3), {"format": checkpoint.FORMAT})
    assert _interrupted_before(v)
    run.variant_path.write_text(json.dumps(dict(rec, key="other")))
    assert not _interrupted_before(v)
    run.variant_path.write_text(json.dumps(dict(rec, status="failed")))
    assert not _interrupted_before(v)


# slow (40 s in CI: two sweeps of two cold run processes each): the suite had reached 9 min 56 s
# of its 10; a single run's Ctrl-C and resume stay in the suite (test_reliability.py)
@pytest.mark.slow
def test_ctrl_c_stops_a_sweep_which_then_resumes(tmp_path, killed_run_env):
    """Ctrl-C reaches the sweep and its run processes (one process group, as in a terminal):
    the running variants stop at a frame with a checkpoint, the table is written, exit 130; the
    same command then resumes them from their checkpoints."""
    import os
    import signal
    import time
    pour = Path(__file__).parent / "cases" / "tiny_pour_2d.toml"
    out = tmp_path / "sw"
    cmd = [sys.executable, "-m", "taichi_cast.cli", "sweep", str(pour), "--vary",
           "melt.temperature=680,720", "--jobs", "2", "--out", str(out), "--no-montage",
           "--no-render", "--set", "end_time=0.06"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, env=killed_run_env)
    first = RunFolder(out / "000_melt.temperature=680").frame_path(2)
    t0 = time.time()
    while not first.exists():
        assert proc.poll() is None and time.time() - t0 < 120, proc.communicate()
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Run the same command again" in err and "Traceback" not in err
    rows = _csv(out / "sweep.csv")
    assert any("interrupted" in r["status"] for r in rows), rows
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=killed_run_env)
    assert r.returncode == 0, r.stderr
    rows = _csv(out / "sweep.csv")
    assert all(row["status"].startswith("completed") for row in rows)
    resumed = [RunFolder(row["folder"]).manifest()["resumed"] for row in rows]
    assert any(x is not None and x["frame"] >= 2 for x in resumed)
