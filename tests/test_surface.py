"""The melt as a surface (post/surface.py, splashsurf) and its drawing (post/render.py, post/pictures.py): closed
surfaces of the particles' own volume, values carried onto the vertices, triangles rasterised
where they are, and frames that change only where the melt is."""
import numpy as np
import pytest

pytest.importorskip("pysplashsurf", reason="the surface style needs pysplashsurf (a dependency)")

from taichi_cast.kinds import FLUID, WALL                      # noqa: E402
from taichi_cast.post import surface                          # noqa: E402
from taichi_cast.post.colours import colour_map                 # noqa: E402
from taichi_cast.post.pictures import render_snapshot          # noqa: E402
from taichi_cast.post.render import BACKGROUND, Camera, Renderer  # noqa: E402

DX = 0.004


def _lattice(shape, origin=None):
    g = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1)
    return (g.reshape(-1, len(shape)) + 0.5) * DX + np.asarray(origin or np.zeros(len(shape)))


def _closed(surf) -> bool:
    """Every edge shared by exactly two triangles."""
    t = surf.triangles.astype(np.int64)
    edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return bool(len(t)) and bool(np.all(counts == 2))


@pytest.mark.parametrize("shape", ["box", "sphere"])
def test_a_resting_block_reconstructs_closed_to_its_own_volume(shape):
    """A box of 20^3 lattice particles and a ball of radius 10 dx: the surface is closed and
    holds the particles' volume N dx^3 within 5 % (measured 0.980 and 0.983; with splashsurf's
    usual iso level 0.5 instead of the one derived for h = 1.3 dx, 1.05 and 1.07; with 15
    smoothing passes 0.953 and 0.930)."""
    if shape == "box":
        pts = _lattice((20, 20, 20))
    else:
        c = _lattice((24, 24, 24))
        c -= c.mean(axis=0)
        pts = c[np.linalg.norm(c, axis=1) < 10 * DX]
    surf = surface.reconstruct(pts, DX, 1.3)
    assert _closed(surf)
    assert surf.volume() / (len(pts) * DX ** 3) == pytest.approx(1.0, abs=0.05)
    # and it lies where the particles are: half a spacing beyond the outermost centres
    lo, hi = pts.min(axis=0) - 0.5 * DX, pts.max(axis=0) + 0.5 * DX
    assert np.all(surf.vertices.min(axis=0) > lo - 0.25 * DX)
    assert np.all(surf.vertices.max(axis=0) < hi + 0.25 * DX)


def test_the_iso_level_puts_a_flat_face_where_the_particles_volume_ends():
    iso = surface.iso_level(1.3)
    assert 0.55 < iso < 0.7                       # splashsurf's usual 0.6 is near, not it
    assert abs(surface._face_offset(1.3, iso)) < 0.01          # in spacings
    # a wider kernel smears the face further out: a higher level brings it back
    assert surface.iso_level(2.0) > surface.iso_level(1.0)


def test_values_are_carried_onto_the_vertices():
    pts = _lattice((12, 12, 12))
    surf = surface.reconstruct(pts, DX, 1.3, {"T": np.full(len(pts), 655.0), "z": pts[:, 2]})
    assert np.allclose(surf.point_data["T"], 655.0, atol=1e-3)      # normalised interpolation
    # a linear field: the SPH sum near a free face reaches inward only (one-sided), so the
    # vertex value lags its height by up to 0.61 dx (measured), never a whole spacing
    err = np.abs(surf.point_data["z"] - surf.vertices[:, 2])
    assert err.max() < 0.75 * DX
    assert err.mean() < 0.4 * DX


def test_a_triangle_covers_its_own_area_and_hides_what_is_behind_it():
    W = H = 96
    cam = Camera(eye=(0.0, -1.0, 0.0), target=(0.0, 0.0, 0.0), ortho_height=1.0)
    # a triangle of 0.5 x 0.5 (half of it: 0.125 m^2 of the 1 m^2 seen) facing the camera
    verts = np.array([[-0.25, 0.0, -0.25], [0.25, 0.0, -0.25], [-0.25, 0.0, 0.25]], np.float32)
    tris = np.array([[0, 1, 2]], np.int32)
    red = np.tile([1.0, 0.0, 0.0], (3, 1)).astype(np.float32)
    normals = np.tile([0.0, -1.0, 0.0], (3, 1)).astype(np.float32)
    ren = Renderer(W, H, 4)
    bg = np.round(np.array(BACKGROUND) * 255).astype(np.uint8)
    img = ren.render(np.zeros((0, 3)), np.zeros((0, 3)), 0.01, cam,
                     mesh=(verts, tris, red, normals))
    covered = np.any(img != bg, axis=2).mean()
    assert covered == pytest.approx(0.125, rel=0.03)
    # a blue particle behind the triangle is hidden, in front of it shows
    blue = np.array([[0.0, 0.0, 1.0]])
    for y, seen in ((0.2, False), (-0.2, True)):
        img = ren.render(np.array([[-0.1, y, -0.1]]), blue, 0.03, cam,
                         mesh=(verts, tris, red, normals))
        px = img[int(0.6 * H), int(0.4 * W)].astype(int)         # x = -0.1, z = -0.1
        assert (px[2] > px[0]) == seen, (y, px)


def _cup_snapshot():
    """A block of hot melt resting in an open mould box: a 3D snapshot."""
    melt = _lattice((10, 10, 8), origin=(2 * DX, 2 * DX, 2 * DX))
    box = _lattice((14, 14, 12))
    inner = np.all((box > 2 * DX) & (box < 12 * DX), axis=1) | (box[:, 2] > 10 * DX)
    mould = box[~inner]
    x = np.concatenate([melt, mould])
    kind = np.concatenate([np.full(len(melt), FLUID), np.full(len(mould), WALL)]).astype(np.int32)
    T = np.where(kind == FLUID, 690.0, 20.0 + 400.0 * np.exp(-np.abs(x[:, 0] - 7 * DX) / DX))
    return {"x": x, "kind": kind, "T": T, "fs": np.zeros(len(x)), "v": np.zeros_like(x)}


def test_the_surface_frame_differs_only_where_the_melt_is():
    snap = _cup_snapshot()
    lut = colour_map("inferno")
    W, H = 160, 120
    centre = 0.5 * (snap["x"].min(axis=0) + snap["x"].max(axis=0))
    cam = Camera(eye=tuple(centre + np.array([0.08, -0.1, 0.09])), target=tuple(centre))
    ren = Renderer(W, H, len(snap["kind"]))
    args = (ren, snap, "temperature", (20.0, 700.0), lut, cam, 0.5 * DX, None, None, centre)
    particles = render_snapshot(*args, style="particles")
    timings = {}
    surf = render_snapshot(*args, style="surface", timings=timings)
    assert timings["reconstruct_s"] > 0 and timings["draw_s"] > 0
    # where the melt lands: the melt alone in the particle style, widened by 2 pixels
    melt_only = dict(snap, kind=np.where(snap["kind"] == FLUID, FLUID, 99).astype(np.int32))
    alone = render_snapshot(ren, melt_only, "temperature", (20.0, 700.0), lut, cam, 0.5 * DX,
                            style="particles")
    bg = np.round(np.array(BACKGROUND) * 255).astype(np.uint8)
    from scipy.ndimage import binary_dilation
    melt_px = binary_dilation(np.any(alone != bg, axis=2), iterations=2)
    differ = np.any(particles != surf, axis=2)
    assert differ[melt_px].mean() > 0.5              # the melt is drawn differently
    assert not differ[~melt_px].any()               # the mould and its cut face are the same
    # the cut face: flat, so pixels of the section in both styles agree and carry the mould's
    # temperature (the warm strip at x = 7 dx is brighter than the cold face beside it)
    assert (~melt_px & np.any(surf != bg, axis=2)).mean() > 0.05


def test_the_2d_surface_style_fills_the_melt_region():
    """In 2D the surface style draws the melt as one region: a lattice block's interior is
    covered; particle discs of half a spacing leave the gaps between them (pi/4 covered)."""
    melt = _lattice((30, 20))
    snap = {"x": melt, "kind": np.full(len(melt), FLUID, np.int32),
            "T": np.full(len(melt), 690.0), "fs": np.zeros(len(melt)), "v": np.zeros_like(melt)}
    lut = colour_map("inferno")
    W, H = 240, 160
    centre = melt.mean(axis=0)
    cam = Camera(eye=(centre[0], -1.0, centre[1]), target=(centre[0], 0.0, centre[1]),
                 ortho_height=30 * DX)
    ren = Renderer(W, H, len(melt))
    bg = np.round(np.array(BACKGROUND) * 255).astype(np.uint8)
    cover = {}
    for style in ("particles", "surface"):
        img = render_snapshot(ren, snap, "temperature", (20.0, 700.0), lut, cam, 0.5 * DX,
                              style=style)
        inner = img[H // 2 - 30: H // 2 + 30, W // 2 - 50: W // 2 + 50]
        cover[style] = np.any(inner != bg, axis=2).mean()
    assert cover["surface"] > 0.999
    assert cover["particles"] == pytest.approx(np.pi / 4, abs=0.06)


# ---------------------------------------------------------------- a 3D run's surfaces
MOULDS = __import__("pathlib").Path(__file__).parent.parent / "moulds"


@pytest.fixture(scope="module")
def poured(tmp_path_factory):
    """gravity_plate --quick (the STL die, a pour) to 0.03 s, rendered as a run renders by
    default at a small size: the melt drawn as a surface ('auto'), the casting's surface and the
    surface maps written."""
    from taichi_cast.case import load_case, quick_case
    from taichi_cast.post.folder import RunFolder
    from taichi_cast.run.runner import run_case
    out = tmp_path_factory.mktemp("surface") / "run"
    case = quick_case(load_case(MOULDS / "gravity_plate.toml",
                                ["end_time=0.03", "render.size=[192, 108]",
                                 'render.modes=["temperature"]']))
    run_case(case, out, quiet=True)
    return RunFolder(out)


def test_a_3d_run_draws_its_melt_as_a_surface_and_says_why(poured):
    video = poured.manifest()["render"]["videos"]["temperature"]
    assert video["style"] == "surface", video["style_reason"]
    assert "within the 0.5 s budget" in video["style_reason"]
    assert video["reconstruct_ms_per_frame"] > 0 and video["draw_ms_per_frame"] > 0
    assert poured.surface_maps_picture.exists()
    assert poured.manifest()["size_bytes"]["surfaces"] > 0


def _read(path):
    import meshio
    return meshio.read(str(path))


def test_the_casting_surface_carries_the_results(poured):
    mesh = _read(poured.casting_surface_path)
    tris = mesh.cells_dict["triangle"]
    assert len(tris) > 100
    snap = poured.frame(-1)
    melt = np.isin(snap["kind"], (0, 2, 3))
    T = mesh.point_data["T"]
    # the interpolation stays within the melt's own range (a normalised SPH average)
    assert snap["T"][melt].min() - 1e-3 <= T.min() and T.max() <= snap["T"][melt].max() + 1e-3
    for key in ("fs", "fill_time", "t_solid", "normals"):
        assert key in mesh.point_data, key
    # where the melt is: every vertex within the smoothing length h = 1.3 dx of a melt particle
    # (measured 1.05 dx at most, at the splashes: the colour field a few loose particles sum)
    from scipy.spatial import cKDTree
    dx = poured.numbers().spacing
    dist, _ = cKDTree(snap["x"][melt]).query(mesh.points)
    assert dist.max() < 1.3 * dx


@pytest.mark.parametrize("fmt", ["vtk", "ply", "obj"])
def test_the_render_command_writes_a_mesh_per_frame(poured, fmt, capsys):
    from taichi_cast.cli import main
    assert main(["render", str(poured.path), "--surface-mesh", "--surface-format", fmt,
                 "--no-video"]) == 0
    n = len(poured.frames())
    meshes = sorted(poured.surface_dir.glob(f"melt_*.{fmt}"))
    assert len(meshes) == n and f"{n} {fmt.upper()} meshes" in capsys.readouterr().out
    last = _read(meshes[-1])
    assert len(last.cells_dict["triangle"]) > 100
    if fmt != "obj":
        assert "T" in last.point_data and "fill_time" in last.point_data
    if fmt == "vtk":                         # the series ParaView opens, with the frames' times
        import xml.etree.ElementTree as ET
        sets = ET.parse(poured.surface_dir / "melt.pvd").getroot().iter("DataSet")
        rows = [(float(d.get("timestep")), d.get("file")) for d in sets]
        assert [f for _, f in rows] == [m.name for m in meshes]
        assert np.allclose([t for t, _ in rows], poured.frame_times())


def test_a_surface_splashsurf_stops_on_is_made_with_the_level_nudged():
    """splashsurf 0.14 fails ('marching cubes ... This is a bug') where grid values land on the
    iso level exactly: a lattice slab on cubes of one spacing at iso 0.6350216 does, every time.
    The pipeline nudges the level by 1e-4 and gets the surface."""
    n_deep = 12
    pts = _lattice((14, 14, n_deep)) / DX - np.array([0.0, 0.0, n_deep])   # dx = 1
    iso = 0.6350216297567426
    with pytest.raises(RuntimeError):
        surface._splashsurf(pts, 1.0, 1.3, iso, None, 0, True, cube_per_spacing=1.0)
    mesh, _ = surface._pipeline(pts, 1.0, 1.3, iso, smoothing_iters=0, cube_per_spacing=1.0)
    top = np.asarray(mesh.mesh.vertices)
    assert len(top) and abs(np.median(top[top[:, 2] > -2, 2])) < 0.1
