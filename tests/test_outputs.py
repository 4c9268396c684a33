"""What a run leaves on disk, sized for use (issue 18): compressed frames, the key frames as PNGs
(every frame only when asked), zlib-compressed VTU that reads back, and the folder's size in
run.json."""
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from taichi_cast.case import load_case
from taichi_cast.kinds import MELT_KINDS
from taichi_cast.post.folder import KEY_FRAMES, RunFolder

TINY = Path(__file__).parent / "cases" / "tiny_cooling_2d.toml"
SIZE = (160, 96)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """tiny_cooling_2d (an A356 block in a die, all solid in about 1.5 s) rendered as a run
    renders by default, at a small size and one mode: some 8 frames, a few seconds."""
    from taichi_cast.run.runner import run_case
    out = tmp_path_factory.mktemp("outputs") / "run"
    case = load_case(TINY, ["render.enabled=true", f"render.size={list(SIZE)}",
                            'render.modes=["temperature"]'])
    assert case.render.png == "key"
    run_case(case, out, quiet=True)
    return RunFolder(out)


def _mean_fs(snap):
    melt = np.isin(snap["kind"], MELT_KINDS)
    return np.average(snap["fs"][melt], weights=snap["mass"][melt])


def test_frames_are_compressed_and_read_back(run):
    frames = run.frames()
    assert len(frames) >= 4
    with zipfile.ZipFile(frames[-1]) as zf:
        assert {i.compress_type for i in zf.infolist()} == {zipfile.ZIP_DEFLATED}
    snap = run.read_frame(frames[-1])
    raw = sum(a.nbytes for a in snap.values())
    assert frames[-1].stat().st_size < 0.6 * raw
    assert snap["x"].dtype == np.float64 and snap["T"].shape == snap["kind"].shape


def test_the_key_frames_only_are_pngs_by_default(run):
    import imageio.v2 as iio

    from taichi_cast.post.pictures import render_run
    m = run.manifest()
    video = m["render"]["videos"]["temperature"]
    keys = video["key_frames"]
    # the block is in the die from the start (heat only from t = 0): the fill ended with the
    # first frame; half the melt is solid at the first frame whose mean fs reaches 0.5
    assert list(keys) == list(KEY_FRAMES) and video["png"] == "key" and video["pngs"] == 3
    assert keys["end_of_fill"]["frame"] == 0
    fs = [_mean_fs(run.read_frame(f)) for f in run.frames()]
    mid = keys["mid_solidification"]["frame"]
    assert fs[mid] >= 0.5 and (mid == 0 or fs[mid - 1] < 0.5)
    assert keys["last"]["frame"] == len(fs) - 1 == video["frames"] - 1
    assert sorted(p.name for p in run.png_dir("temperature").iterdir()) == sorted(
        f"{k}.png" for k in KEY_FRAMES)
    # png = "all" (true in older cases): every frame, and the key PNGs are those very pictures
    info = render_run(run.path, "temperature", size=SIZE, png=True, out_name="every")
    every = sorted(run.png_dir("every").iterdir())
    assert every == [run.frame_picture("every", k) for k in range(len(fs))]
    assert info["pngs"] == len(fs) and info["key_frames"] == {}
    for name, at in keys.items():
        assert np.array_equal(iio.imread(run.png_dir("temperature") / f"{name}.png"),
                              iio.imread(every[at["frame"]])), name
    # rendering "key" into that folder again leaves no frame of the earlier render behind
    render_run(run.path, "temperature", size=SIZE, png="key", out_name="every")
    assert len(list(run.png_dir("every").iterdir())) == 3
    # "none" (false): the video alone; the CLI's --png none and --no-png say the same
    assert render_run(run.path, "temperature", size=SIZE, png="none", out_name="bare")["pngs"] == 0
    assert not run.png_dir("bare").exists()
    with pytest.raises(ValueError, match="'key'"):
        render_run(run.path, "temperature", size=SIZE, png="some", out_name="bad")


def test_png_accepts_the_old_bool_and_names_the_choices():
    from taichi_cast.case import Render
    assert [Render(png=v).png for v in (True, False, "key", "all", "none")] == \
        ["all", "none", "key", "all", "none"]
    with pytest.raises(ValueError, match="'key'.*'all'.*'none'"):
        Render(png="every")


def test_the_vtu_is_compressed_and_reads_back_as_the_frame(run):
    import meshio
    pv = run.paraview_dir
    k = len(run.frames()) - 1
    snap = run.frame(k)
    for name, sel in (("melt", np.isin(snap["kind"], MELT_KINDS)), ("mould", snap["kind"] == 1)):
        path = pv / f"{name}_{k:05d}.vtu"
        head = path.read_bytes().split(b"<AppendedData")[0].decode()
        assert 'compressor="vtkZLibDataCompressor"' in head
        mesh = meshio.read(path)
        assert mesh.points.shape == (sel.sum(), 3) and mesh.cells[0].type == "vertex"
        assert np.array_equal(mesh.points[:, [0, 2]], snap["x"][sel])      # 2D: (x, 0, z)
        assert np.array_equal(mesh.point_data["T"], snap["T"][sel])
        assert np.array_equal(mesh.point_data["kind"], snap["kind"][sel])
        assert mesh.point_data["v"].shape == (sel.sum(), 3)
        # every per-particle field of the frame is there, by its name
        assert set(mesh.point_data) == {key for key, a in snap.items()
                                        if key not in ("t", "x") and np.ndim(a) > 0}
    assert "melt.pvd" in {p.name for p in pv.iterdir()} and meshio.read(pv / "results.vtu")


def test_run_json_records_the_folder_size(run):
    size = run.manifest()["size_bytes"]
    parts = ("frames", "videos", "pngs", "paraview", "surfaces", "checkpoints", "other")
    assert size["total"] == sum(size[p] for p in parts)

    def total(paths):
        return sum(p.stat().st_size for p in paths if p.is_file())
    assert size["frames"] == total(run.frames_dir.iterdir()) > 0
    assert size["paraview"] == total(run.paraview_dir.iterdir()) > 0
    # measured after the rendering (before the renders of the test above, which come later)
    assert size["videos"] == run.video_path("temperature").stat().st_size > 0
    assert size["pngs"] == total(run.png_dir("temperature").iterdir()) > 0
    assert json.loads(run.manifest_path.read_text())["render"]["videos"]["temperature"]["bytes"] \
        == size["videos"]


def test_the_render_command_takes_png(run, capsys):
    """`taichi-cast render --png all|key|none` (and the older --no-png) into png_speed/."""
    from taichi_cast.cli import main
    base = ["render", str(run.path), "--color-by", "speed", "--size", "160x96"]
    n = len(run.frames())
    assert main(base + ["--png", "all"]) == 0
    assert len(run.pictures("speed")) == n
    assert f"; {n} PNGs" in capsys.readouterr().out
    assert main(base) == 0                                  # key, the default
    assert sorted(p.name for p in run.png_dir("speed").iterdir()) == sorted(
        f"{k}.png" for k in KEY_FRAMES)
    assert "; 3 PNGs" in capsys.readouterr().out
    for flag in (["--png", "none"], ["--no-png"]):
        assert main(base + flag) == 0
        assert "PNGs" not in capsys.readouterr().out


def test_surface_meshes_of_a_2d_run_are_refused_with_the_reason(run, capsys):
    from taichi_cast.cli import main
    assert main(["render", str(run.path), "--surface-mesh", "--no-video"]) != 0
    err = capsys.readouterr().err
    assert "surface meshes are for 3D runs" in err and "Traceback" not in err
    assert not run.surface_dir.exists()
    # and a 2D run gets no casting surface, its melt drawn as particles by 'auto' with why
    assert not run.casting_surface_path.exists()
    video = run.manifest()["render"]["videos"]["temperature"]
    assert video["style"] == "particles" and "2D" in video["style_reason"]


def test_a_released_block_shows_no_fill(run):
    """A block put in the die (no pour, no shot) has no fill: summary.json's fill figures are
    null, no frame is stamped with one, and the result maps are the time to solid and Niyama
    only, one row of two (a fill-time and an end-of-fill panel would be empty or mean nothing)."""
    from PIL import Image

    from taichi_cast.post.pictures import frame_lines
    m, s = run.manifest(), json.loads(run.summary_path.read_text())
    assert m["fill"]["applies"] is False and m["fill"]["fill_fraction"] > 0
    assert s["filled_fraction"] is None and s["fill_time_s"] is None
    assert frame_lines("c", 0.5, m["fill"]) == ["c", "t = 500.0 ms"]
    pour = {"applies": True, "history": [[0.5, 0.25]]}
    assert frame_lines("c", 0.5, pour) == ["c", "t = 500.0 ms", "fill 25 %"]
    assert Image.open(run.result_maps_picture).size == (1200, 450)


def test_a_short_run_gives_a_video_to_watch(run, tmp_path):
    """A short run still has frames to watch and a video of a few seconds: the frame rate is
    raised to output.min_frames over end_time (a generated 3D case's 10 fps gave a 0.3 s run four
    frames), and few frames play slower (four at 30 fps lasted 0.13 s)."""
    import imageio.v2 as iio

    from taichi_cast.post.pictures import MIN_VIDEO_SECONDS, playback_fps
    from taichi_cast.run.runner import RunRecorder
    case = load_case(TINY, ["output.fps=10"])
    assert RunRecorder(case, tmp_path / "a", end_time=0.3).fps == pytest.approx(23 / 0.3)   # and t = 0
    assert RunRecorder(case, tmp_path / "b", end_time=30.0).fps == 10.0
    assert playback_fps(30.0, 4) == 1.0 and playback_fps(30.0, 60) == 15.0
    assert playback_fps(30.0, 600) == 30.0
    video = iio.get_reader(run.video_path("temperature"))
    frames, fps = video.count_frames(), video.get_meta_data()["fps"]
    assert 4 <= frames < 4 * MIN_VIDEO_SECONDS and frames / fps >= MIN_VIDEO_SECONDS - 0.1
