"""A run's pictures: one frame's picture (the melt as particles or as its surface, the mould cut
open with its cut face and the cut-away half as an outline) and the videos of a run folder, the
same whether the run is live or long finished. Draws with post/render.py, colours from
post/colours.py, the surface from post/surface.py.
"""
import numpy as np

from ..kinds import MELT_KINDS, WALL
from .colours import (CMAPS, LABELS, colour_map, mode_values, mould_colours, overlay,
                      scale_for, value_colours)
from .render import BACKGROUND, Camera, Renderer, camera_preset, lift

def cutaway(points3: np.ndarray, kind: np.ndarray, camera: Camera, centre) -> np.ndarray:
    """Drop the mould between the camera and the plane through the centre facing it, so the
    melt inside is seen (the melt itself is never cut)."""
    eye = np.asarray(camera.eye, float)
    normal = eye - np.asarray(centre, float)
    normal /= np.linalg.norm(normal)
    front = (points3 - np.asarray(centre)) @ normal > 0
    return ~((kind == WALL) & front)


def clip_mould(points3: np.ndarray, kind: np.ndarray, point, normal) -> np.ndarray:
    """Drop the mould on the normal's side of the plane through `point` (a user's clip)."""
    normal = lift(np.asarray([normal], float))[0] if len(normal) == 2 else np.asarray(normal, float)
    point = lift(np.asarray([point], float))[0] if len(point) == 2 else np.asarray(point, float)
    side = (points3 - point) @ (normal / np.linalg.norm(normal)) > 0
    return ~((kind == WALL) & side)


STYLES = ("particles", "surface")
SECTION_RADIUS = 0.72   # the cut face is the plane through spheres of this many spacings round
                        # the mould particles: a cut along the lattice is closed from 1/sqrt(2)
                        # on, any cut from sqrt(3)/2, but each 0.1 dx over 1/2 narrows a cavity
                        # on the face by 0.2 dx (0.9 hid the bearing block's thin fins); the few
                        # pinholes an oblique cut leaves show the mould's own particles behind
MELT_DISC_2D = 0.75     # 2D surface style: the melt as discs that merge into one region


GHOST_FILL, GHOST_LINE = 0.10, 0.45     # the cut-away mould: a faint veil and its outline


def ghost(img: np.ndarray, removed: np.ndarray, background=BACKGROUND) -> np.ndarray:
    """The picture with the cut-away part of the mould (`removed`, drawn alone) laid over it as
    a faint veil and a light outline, so the whole mould's shape stays readable."""
    bg = np.round(np.asarray(background) * 255).astype(np.uint8)
    cover = np.any(removed != bg, axis=2)
    if not cover.any():
        return img
    inner = cover.copy()
    inner[1:, :] &= cover[:-1, :]
    inner[:-1, :] &= cover[1:, :]
    inner[:, 1:] &= cover[:, :-1]
    inner[:, :-1] &= cover[:, 1:]
    out = img.astype(np.float32)
    light = np.float32(235.0)
    out[cover] = (1 - GHOST_FILL) * out[cover] + GHOST_FILL * light
    edge = cover & ~inner
    out[edge] = (1 - GHOST_LINE) * out[edge] + GHOST_LINE * light
    return (out + 0.5).astype(np.uint8)


def cut_plane(camera: Camera, dim: int, clip=None, centre=None):
    """The plane a 3D picture cuts the mould at, [point, unit normal] (the mould on the
    normal's side is not drawn): the user's clip, else the plane through `centre` facing the
    camera (the cutaway); None where the mould is not cut."""
    if clip is not None:
        point = lift(np.asarray([clip[0]], float))[0].astype(float)
        normal = lift(np.asarray([clip[1]], float))[0].astype(float)
        return point, normal / np.linalg.norm(normal)
    if centre is not None and dim == 3:
        centre = np.asarray(centre, float)
        normal = np.asarray(camera.eye, float) - centre
        return centre, normal / np.linalg.norm(normal)
    return None


def surface_mesh(snap: dict, melt: np.ndarray, value: np.ndarray, scale, lut, dx: float,
                 smoothing_ratio: float):
    """The melt's surface (post/surface.py) as the renderer's mesh tuple, coloured by the mode's
    value interpolated onto the vertices; and the reconstruction's seconds."""
    from .surface import reconstruct
    surf = reconstruct(lift(snap["x"])[melt], dx, smoothing_ratio, {"value": value[melt]})
    colours = value_colours(surf.point_data.get("value", np.zeros(0)), scale, lut)
    return (surf.vertices, surf.triangles, colours, surf.normals), surf.seconds


def render_snapshot(ren: "Renderer", snap: dict, mode: str, scale, lut: np.ndarray,
                    camera: Camera, radius: float, fill_map: dict | None = None, clip=None,
                    centre=None, style: str = "particles", smoothing_ratio: float = 1.3,
                    timings: dict | None = None, outline=None) -> np.ndarray:
    """One frame's picture. The melt coloured by `mode`: particles, or (style 'surface') its
    reconstructed surface in 3D and one filled region in 2D. The mould as particles, clipped by
    `clip` ([point, normal]: the side the normal points to is not drawn) or, in 3D with
    `centre`, cut away between the camera and the plane through `centre` facing it; in 3D the
    cut shows as a flat face coloured like the mould (the melt is never cut). `radius` is half
    the spacing. `timings`, if given, receives the reconstruction's and the drawing's seconds;
    `outline` (post/outline.py, 3D) draws the casting's own shape over the picture."""
    import time
    if style not in STYLES:
        raise ValueError(f"render style '{style}' is unknown: choose one of {', '.join(STYLES)}")
    t0 = time.perf_counter()
    dim = snap["x"].shape[1]
    dx = 2.0 * float(radius)
    pts = lift(snap["x"])
    kind = snap["kind"]
    melt = np.isin(kind, MELT_KINDS)
    wall = kind == WALL
    value = mode_values(snap, mode, fill_map)
    colours = value_colours(value, scale, lut)
    colours[wall] = mould_colours(colours[wall], mode)
    radii = np.full(len(kind), float(radius), np.float32)
    flat = np.zeros(len(kind), bool)
    draw = melt | wall
    plane = cut_plane(camera, dim, clip, centre)
    if plane is not None:
        side = (pts - plane[0]) @ plane[1]
        draw &= ~(wall & (side > 0))
        if dim == 3:
            face = wall & (np.abs(side) < SECTION_RADIUS * dx)
            draw |= face
            flat |= face
            radii[face] = SECTION_RADIUS * dx
            colours[face] = mould_colours(value_colours(value[face], scale, lut), mode,
                                          section=True)
    mesh, recon_s = None, 0.0
    if style == "surface" and dim == 3:
        from .surface import SurfaceError
        try:
            if melt.any():
                mesh, recon_s = surface_mesh(snap, melt, value, scale, lut, dx, smoothing_ratio)
            draw &= ~melt
        except SurfaceError as err:             # this frame's melt as particles, and say so
            if timings is not None:
                timings.setdefault("surface_failed", []).append(str(err))
    elif style == "surface":                   # 2D: the x-z plane's melt as one region
        flat[melt] = True
        radii[melt] = MELT_DISC_2D * dx
        plane = (np.zeros(3), np.array([0.0, 1.0, 0.0]))
    t1 = time.perf_counter()
    img = ren.render(pts[draw], colours[draw], radii[draw], camera, flat=flat[draw],
                     plane=plane, mesh=mesh)
    if dim == 3 and plane is not None:
        removed = wall & ((pts - plane[0]) @ plane[1] > 0)
        if removed.any():
            img = ghost(img, ren.render(pts[removed], colours[removed], float(radius), camera))
    if outline is not None and dim == 3:
        from .outline import draw_outline
        img = draw_outline(img, outline, camera)
    if timings is not None:
        timings["reconstruct_s"] = timings.get("reconstruct_s", 0.0) + recon_s
        timings["draw_s"] = timings.get("draw_s", 0.0) + (time.perf_counter() - t1) \
            + (t1 - t0 - recon_s)
    return img


class VideoWriter:
    """Frames streamed to an MP4 (libx264, yuv420p) and, optionally, PNGs: never all in memory.
    With png_dir, every frame as frame_00000.png ...; with png_names too ({frame number: [names]},
    the key frames), only those frames, as NAME.png."""

    def __init__(self, path, fps: float, png_dir=None, png_names=None):
        import imageio.v2 as iio
        from pathlib import Path

        from .folder import FRAME_PICTURE_PATTERN, KEY_FRAMES
        self.path = Path(path)
        self.png_dir = Path(png_dir) if png_dir else None
        self.png_names = png_names
        self.pngs = 0
        if self.png_dir:
            self.png_dir.mkdir(parents=True, exist_ok=True)
            # the PNGs of an earlier render (every frame, or other key frames) would pass for
            # this one's
            for old in [*self.png_dir.glob(FRAME_PICTURE_PATTERN),
                        *(self.png_dir / f"{n}.png" for n in KEY_FRAMES)]:
                old.unlink(missing_ok=True)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = iio.get_writer(str(self.path), fps=fps, codec="libx264",
                                      pixelformat="yuv420p", quality=None, macro_block_size=2,
                                      output_params=["-crf", "23", "-preset", "veryfast"],
                                      # ffmpeg's own notices ("not enough frames to estimate
                                      # rate" for a short video) are not the user's concern
                                      ffmpeg_log_level="error")
        self.frames = 0

    def add(self, img: np.ndarray):
        if self.png_dir:
            import imageio.v2 as iio

            from .folder import frame_stem
            names = ([frame_stem(self.frames)] if self.png_names is None
                     else self.png_names.get(self.frames, []))
            for name in names:
                iio.imwrite(self.png_dir / f"{name}.png", img)
                self.pngs += 1
        self._writer.append_data(img)
        self.frames += 1

    def close(self):
        self._writer.close()


# a video plays for at least this long: a short run's few frames are shown slower rather than
# flashing by (four frames at 30 fps made a 0.13 s video), never slower than MIN_PLAYBACK_FPS
MIN_VIDEO_SECONDS = 4.0
MIN_PLAYBACK_FPS = 1.0


def playback_fps(fps: float, frames: int) -> float:
    """The video's frame rate: [render] fps, lowered so that `frames` last MIN_VIDEO_SECONDS."""
    return min(fps, max(frames / MIN_VIDEO_SECONDS, MIN_PLAYBACK_FPS))


SURFACE_BUDGET_S = 0.5      # 'auto' draws the melt as a surface in 3D where a frame costs this


def choose_style(style: str, ren: "Renderer", snap: dict, mode: str, scale, lut, camera,
                 dx: float, smoothing_ratio: float, fill_map=None, clip=None, centre=None):
    """(style, reason): 'particles' or 'surface' as asked; 'auto' is the surface in 3D where a
    frame of `snap` (the run's last, the most melt) costs at most SURFACE_BUDGET_S here
    (measured: one frame to compile, one timed), particles otherwise, and in 2D, where a
    section's particles read well."""
    if style != "auto":
        if style not in STYLES:
            raise ValueError(f"render style '{style}' is unknown: choose auto or one of "
                             f"{', '.join(STYLES)}")
        return style, "asked for"
    if snap["x"].shape[1] == 2:
        return "particles", "auto: 2D, a section's particles read well as discs"
    try:
        import pysplashsurf  # noqa: F401
    except ImportError as err:
        return "particles", f"auto: pysplashsurf cannot be imported ({err})"
    import time
    n_melt = int(np.isin(snap["kind"], MELT_KINDS).sum())
    args = (ren, snap, mode, scale, lut, camera, 0.5 * dx, fill_map, clip, centre)
    probe = {}
    render_snapshot(*args, style="surface", smoothing_ratio=smoothing_ratio, timings=probe)
    t0 = time.perf_counter()
    render_snapshot(*args, style="surface", smoothing_ratio=smoothing_ratio, timings=probe)
    cost = time.perf_counter() - t0
    if probe.get("surface_failed"):
        return "particles", f"auto: {probe['surface_failed'][0]}"
    if cost <= SURFACE_BUDGET_S:
        return "surface", (f"auto: 3D, {cost:.2f} s per frame at {n_melt} melt particles, "
                           f"within the {SURFACE_BUDGET_S} s budget")
    return "particles", (f"auto: the surface costs {cost:.2f} s per frame at {n_melt} melt "
                         f"particles, over the {SURFACE_BUDGET_S} s budget")


def frame_lines(name: str, t: float, fill: dict) -> list[str]:
    """The text stamped on a frame: the case, the time, and the fill of a pour or a shot at that
    time (run.json's fill; a released block has no fill to show)."""
    lines = [name, f"t = {t * 1000:.1f} ms" if t < 1 else f"t = {t:.2f} s"]
    if fill.get("applies", True):
        now = next((ff for tt, ff in fill.get("history", []) if abs(tt - t) < 1e-9), None)
        if now is not None:
            lines.append(f"fill {now * 100:.0f} %")
    return lines


def render_run(run_dir, mode: str = "temperature", camera="iso", size=(1280, 720),
               fps: float = 30.0, png="key", arch: str = "cpu", out_name=None,
               clip=None, style: str = "auto") -> dict:
    """Render the saved frames of a run folder into <run_dir>/<mode>.mp4 (and PNGs in
    <run_dir>/png_<mode>/): the same pictures whether the run is live or long finished.
    png: "key" the key frames (RunFolder.key_frames) as end_of_fill.png, mid_solidification.png,
    last.png; "all" every frame as frame_00000.png ...; "none"; True / False: all / none.
    camera: a preset name or a Camera; clip: [[point], [normal]], the mould on the normal's side
    is not drawn (default in 3D: the cutaway facing the camera); style: 'particles',
    'surface' or 'auto' (choose_style)."""
    import time

    from .folder import FRAME_PATTERN, ResolvedNumbers, RunFolder

    run = RunFolder(run_dir)
    frames = run.frames()
    if not frames:
        raise FileNotFoundError(f"{run.frames_dir} holds no {FRAME_PATTERN}: run the case first "
                                f"(taichi-cast run CASE --out {run.path})")
    case = run.resolved_case()
    numbers = ResolvedNumbers.of(case)
    manifest = run.manifest()
    first = run.read_frame(frames[0])
    dim = first["x"].shape[1]
    lut = colour_map(CMAPS[mode])
    scale = scale_for(mode, run.path, first, case)
    fill_map = run.fill_map() if mode == "fill" else None
    pts0 = lift(first["x"])
    lo, hi = pts0.min(axis=0), pts0.max(axis=0)
    w, h = size
    if isinstance(camera, Camera):
        cam = camera
    else:
        cam = camera_preset(camera if dim == 3 else "front", lo, hi, w / h, dim)
    n_max = max(len(first["kind"]), run.frame_size(-1))     # a pour only adds particles
    ren = Renderer(w, h, n_max, arch=arch)
    dx = numbers.spacing
    from .outline import casting_outline
    outline = casting_outline(case)
    name = out_name or mode
    png = {True: "all", False: "none"}.get(png, png)      # a bool: [render] png before issue 18
    if png not in ("key", "all", "none"):
        raise ValueError(f"png={png!r}: give 'key' (the key frames), 'all' or 'none'")
    keys = run.key_frames() if png == "key" else {}
    names = {}
    for key, at in keys.items():
        names.setdefault(at["frame"], []).append(key)
    fps = playback_fps(fps, len(frames))
    writer = VideoWriter(run.video_path(name), fps, run.png_dir(name) if png != "none" else None,
                         names if png == "key" else None)
    ratio = numbers.smoothing_ratio
    centre = 0.5 * (lo + hi)
    style, reason = choose_style(style, ren, run.read_frame(frames[-1]), mode, scale, lut, cam,
                                 dx, ratio, fill_map, clip, centre)
    timings = {}
    t0 = time.perf_counter()
    fill = manifest.get("fill", {})
    try:
        for f in frames:
            snap = run.read_frame(f)
            img = render_snapshot(ren, snap, mode, scale, lut, cam, 0.5 * dx, fill_map, clip,
                                  centre=centre, style=style, smoothing_ratio=ratio,
                                  timings=timings, outline=outline)
            lines = frame_lines(numbers.name, float(snap["t"]), fill)
            writer.add(overlay(img, lines, scale, lut, LABELS[mode]))
    finally:
        writer.close()
    seconds = time.perf_counter() - t0
    return {"video": str(writer.path), "frames": writer.frames, "seconds": seconds,
            "playback_fps": fps, "video_s": writer.frames / fps,
            "ms_per_frame": 1000 * seconds / max(writer.frames, 1), "png": png,
            "style": style, "style_reason": reason,
            "reconstruct_ms_per_frame": 1000 * timings.get("reconstruct_s", 0.0)
            / max(writer.frames, 1),
            "draw_ms_per_frame": 1000 * timings.get("draw_s", 0.0) / max(writer.frames, 1),
            # frames whose surface splashsurf could not make, drawn as particles instead
            "surface_failed_frames": len(timings.get("surface_failed", [])),
            "pngs": writer.pngs, "key_frames": keys}
