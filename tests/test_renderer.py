"""The headless renderer: known scenes give the right pictures; videos read back."""
import numpy as np
import pytest

from taichi_cast.post.colours import colour_map, particle_colours
from taichi_cast.post.folder import RunFolder
from taichi_cast.post.pictures import render_run
from taichi_cast.post.render import BACKGROUND, Camera, Renderer

W, H = 64, 48


def _front_camera():
    # looking along +y at the origin, perspective
    return Camera(eye=(0.0, -1.0, 0.0), target=(0.0, 0.0, 0.0), fov_deg=40.0)


def test_empty_scene_is_background_with_the_right_size_and_dtype():
    img = Renderer(W, H, 4).render(np.zeros((0, 3)), np.zeros((0, 3)), 0.01, _front_camera())
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    assert np.all(img == np.round(np.array(BACKGROUND) * 255).astype(np.uint8))


def test_a_near_particle_hides_a_far_one():
    ren = Renderer(W, H, 4)
    pts = np.array([[0.0, 0.3, 0.0], [0.0, -0.3, 0.0]])      # far (blue), near (red)
    cols = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    for order in ([0, 1], [1, 0]):                            # drawing order must not matter
        img = ren.render(pts[order], cols[order], 0.05, _front_camera())
        centre = img[H // 2, W // 2].astype(int)
        assert centre[0] > 100 and centre[2] < 30, centre
    # the far one alone is blue there, and the corners are background in both
    img = ren.render(pts[:1], cols[:1], 0.05, _front_camera())
    assert img[H // 2, W // 2, 2] > 100
    assert np.all(img[0, 0] == img[-1, -1])


def test_a_hot_block_shows_the_hot_end_of_the_map_where_it_is():
    """A 2D 'snapshot': a cold mould row and a hot melt block on the right; the temperature mode
    colours the block with the map's hot end, left half of the picture stays background."""
    xs = np.arange(0.6, 1.0, 0.02)
    zs = np.arange(0.2, 0.8, 0.02)
    X, Z = np.meshgrid(xs, zs)
    melt = np.stack([X.ravel(), Z.ravel()], axis=1)
    snap = {"x": melt, "kind": np.zeros(len(melt), np.int32), "T": np.full(len(melt), 700.0),
            "fs": np.zeros(len(melt)), "v": np.zeros_like(melt)}
    lut = colour_map("inferno")
    keep, cols = particle_colours(snap, "temperature", (20.0, 700.0), lut)
    cam = Camera(eye=(0.5, -1.0, 0.5), target=(0.5, 0.0, 0.5), ortho_height=1.0)
    img = Renderer(W, W, len(melt)).render(melt[keep], cols, 0.012, cam)
    block = img[W // 2, int(0.8 * W)].astype(float)           # row z = 0.5, column x = 0.8

    def cos(a, b):
        return float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    # shaded (0.45 .. 1 of its colour): the hue is the map's hot end, not its middle
    assert cos(block, lut[-1]) > 0.99 and cos(block, lut[128]) < 0.95
    assert block.max() >= 0.45 * 255 * lut[-1].max()
    assert np.all(img[:, : int(0.45 * W)] == img[0, 0])      # nothing on the left


def test_a_run_renders_to_an_mp4_with_every_frame(tmp_path):
    """A short real run through the CLI, rendered from its snapshots; the MP4 reads back with
    the frame count and size, and rendering twice gives the same PNG frames."""
    import subprocess
    import sys

    import imageio.v2 as iio

    from conftest import MOULDS
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "taichi_cast.cli", "run",
                        str(MOULDS / "dambreak_2d.toml"), "--out", str(out), "--end-time", "0.02",
                        "--set", "output.fps=200", "--set", "output.min_frames=5",
                        "--set", "render.size=[160, 96]", "--quiet"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    # the run rendered by default: [render] modes, PNGs, ParaView, timings in run.json
    run = RunFolder(out)
    manifest = run.manifest()
    assert set(manifest["render"]["videos"]) == {"temperature", "fill"}
    assert manifest["render"]["videos"]["fill"]["bytes"] > 0
    # PNGs of the key frames only: water neither fills the box nor freezes, so the last alone
    assert sorted(p.name for p in run.png_dir("fill").iterdir()) == ["last.png"]
    assert (run.paraview_dir / "melt.pvd").exists()
    info = render_run(out, "temperature", size=(160, 96), fps=10, png="all")
    assert info["frames"] == 5
    reader = iio.get_reader(info["video"])
    frames = [f for f in reader]
    assert len(frames) == 5 and frames[0].shape == (96, 160, 3)
    first = iio.imread(run.frame_picture("temperature", 0))
    again = render_run(out, "speed", size=(160, 96), fps=10, out_name="again_speed")
    assert again["frames"] == 5
    render_run(out, "temperature", size=(160, 96), fps=10, out_name="again", png="all")
    assert np.array_equal(first, iio.imread(run.frame_picture("again", 0)))
    with pytest.raises(ValueError, match="even"):
        Renderer(161, 96, 10)
    _check_paraview(out)


def _check_paraview(out):
    """The ParaView series through the CLI: one VTU per frame for melt and mould, the .pvd lists
    them with their times, each VTU holds the frame's particles and every field."""
    import re
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "taichi_cast.cli", "render", str(out),
                        "--paraview", "--no-video"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    run = RunFolder(out)
    pvd = (run.paraview_dir / "melt.pvd").read_text()
    files = re.findall(r'file="([^"]+)"', pvd)
    times = [float(t) for t in re.findall(r'timestep="([^"]+)"', pvd)]
    assert len(files) == 5 and times == sorted(times) and times[-1] == pytest.approx(0.02)
    with np.load(run.frames()[-1]) as f:
        n_melt = int(np.isin(f["kind"], (0, 2, 3)).sum())
    head = (run.paraview_dir / files[-1]).read_bytes().split(b"<AppendedData")[0].decode()
    assert f'NumberOfPoints="{n_melt}"' in head
    names = dict(re.findall(r'Name="(\w+)"(?: NumberOfComponents="(\d)")?', head))
    for key in ("T", "fs", "p", "rho", "t_solid", "niyama", "entrapment"):
        assert names.get(key) == "", key          # a scalar: VTK's default of one component
    assert names["v"] == "3"
    assert (run.paraview_dir / "mould.pvd").exists()


def test_render_cli_checks_its_input(tmp_path):
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "taichi_cast.cli", "render", str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "not a run's output folder" in r.stderr
    r = subprocess.run([sys.executable, "-m", "taichi_cast.cli", "render", str(tmp_path),
                        "--size", "641x360"], capture_output=True, text=True)
    assert r.returncode == 2 and "even sizes" in r.stderr and "Traceback" not in r.stderr


def test_a_clip_plane_removes_the_mould_on_its_side():
    from taichi_cast.post.pictures import clip_mould
    pts = np.array([[0.0, -0.1, 0.0], [0.0, 0.1, 0.0], [0.0, -0.1, 0.0]])
    kind = np.array([1, 1, 0])                    # two mould particles, one melt
    keep = clip_mould(pts, kind, [0.0, 0.0, 0.0], [0.0, -1.0, 0.0])
    assert keep.tolist() == [False, True, True]   # the melt is never clipped


def test_the_casting_outline_draws_the_parts_creases_and_silhouette(tmp_path):
    """A 3D case's STL drawn as an outline: a box's 12 edges (its face diagonals are smooth and
    never on the silhouette), a cylinder's rims always and its side lines only where its side
    turns away from the camera; blended into the image along the projected edges."""
    import trimesh

    from taichi_cast.post.outline import OUTLINE_COLOUR, casting_outline, draw_outline
    from taichi_cast.post.render import Camera, project
    box = tmp_path / "box.stl"
    trimesh.creation.box(extents=(40.0, 30.0, 20.0)).export(box)
    case = {"dim": 3, "mould": {"stl": str(box), "units": "mm", "scale": 1.0,
                                "rotate": [0.0, 0.0, 0.0], "translate": [0.0, 0.0, 0.0]}}
    ol = casting_outline(case)
    cam = Camera(eye=(0.2, -0.25, 0.15), target=(0.0, 0.0, 0.0))
    seg = ol.segments(cam)
    assert len(seg) == 12
    assert np.allclose(np.sort(np.abs(seg[:, 1] - seg[:, 0]).max(axis=1))[::4],
                       [0.02, 0.03, 0.04])
    img = np.zeros((96, 160, 3), np.uint8)
    drawn = draw_outline(img, ol, cam)
    lit = np.any(drawn > 0, axis=2)
    corners, _ = project(seg.reshape(-1, 3), cam, 160, 96)
    for px, py in corners.astype(int):         # every corner is on the outline
        assert lit[max(py - 1, 0):py + 2, max(px - 1, 0):px + 2].any()
    assert 100 < lit.sum() < 2000              # lines, not filled faces
    assert np.allclose(drawn[lit][0], 0.55 * np.asarray(OUTLINE_COLOUR), atol=1)
    # a cylinder seen from the side: its two rims plus two silhouette lines
    cyl = tmp_path / "cyl.stl"
    trimesh.creation.cylinder(radius=10.0, height=30.0, sections=48).export(cyl)
    ol = casting_outline({**case, "mould": {**case["mould"], "stl": str(cyl)}})
    side = ol.segments(Camera(eye=(0.3, 0.0, 0.0), target=(0.0, 0.0, 0.0)))
    vertical = np.abs(side[:, 1, 2] - side[:, 0, 2]) > 0.029
    assert len(side) - vertical.sum() == 2 * 48 and vertical.sum() == 2
    # no outline for a box mould or a 2D case
    assert casting_outline({"dim": 3, "mould": {}}) is None
    assert casting_outline({**case, "dim": 2}) is None
