"""The README's surface pictures and the short MP4s in docs/, from finished runs' folders.

    python docs/make_surface_figures.py GRAVITY_PLATE_RUN BEARING_BLOCK_RUN

(the --out folders of `taichi-cast run moulds/gravity_plate.toml` and of
`taichi-cast run moulds/bearing_block.toml`). For each run: docs/<case>_surface.png, three
moments of the pour side by side (the melt's surface by temperature, the mould cut at the
cutaway plane with its own temperature on the cut face, the cut-away half as an outline), and
docs/<case>_surface.mp4, the fill at 640 x 360 (the frames up to the end of the flow stage).
Prints the reconstruction and drawing time per frame.
"""
import sys
from pathlib import Path

import numpy as np

from taichi_cast.post.folder import RunFolder
from taichi_cast.post.colours import CMAPS, LABELS, colour_map, overlay, scale_for
from taichi_cast.post.pictures import VideoWriter, render_snapshot
from taichi_cast.post.render import Renderer, camera_preset, lift

DOCS = Path(__file__).resolve().parent
TILE = (640, 360)


def _setup(run: RunFolder, size):
    case = run.resolved_case()
    frames = run.frames()
    first = run.read_frame(frames[0])
    pts0 = lift(first["x"])
    lo, hi = pts0.min(axis=0), pts0.max(axis=0)
    cam = camera_preset("iso", lo, hi, size[0] / size[1])
    lut = colour_map(CMAPS["temperature"])
    scale = scale_for("temperature", run.path, first, case)
    ren = Renderer(size[0], size[1], max(len(first["kind"]), run.frame_size(-1)))
    return case, frames, cam, lut, scale, ren, 0.5 * (lo + hi)


def _draw(run, k, case, cam, lut, scale, ren, centre, timings):
    snap = run.read_frame(run.frames()[k])
    img = render_snapshot(ren, snap, "temperature", scale, lut, cam,
                          0.5 * float(case["sph"]["spacing"]), centre=centre, style="surface",
                          smoothing_ratio=float(case["sph"]["smoothing_ratio"]), timings=timings)
    t = float(snap["t"])
    return overlay(img, [case["name"], f"t = {t:.2f} s"], scale, lut, LABELS["temperature"])


def figures(run_dir):
    run = RunFolder(run_dir)
    case, frames, cam, lut, scale, ren, centre = _setup(run, TILE)
    times = run.frame_times()
    manifest = run.manifest()
    flow_end = manifest.get("stages", {}).get("flow", {}).get("simulated_s") or times[-1]
    flow = [k for k, t in enumerate(times) if t <= flow_end + 1e-9] or list(range(len(times)))
    timings = {}
    picks = [flow[len(flow) // 4], flow[len(flow) // 2], flow[-1]]
    tiles = [_draw(run, k, case, cam, lut, scale, ren, centre, timings) for k in picks]
    import imageio.v2 as iio
    still = DOCS / f"{case['name']}_surface.png"
    iio.imwrite(still, np.concatenate(tiles, axis=1))
    video = DOCS / f"{case['name']}_surface.mp4"
    writer = VideoWriter(video, fps=15)
    try:
        for k in flow:
            writer.add(_draw(run, k, case, cam, lut, scale, ren, centre, timings))
    finally:
        writer.close()
    n = len(picks) + len(flow)
    print(f"{still.name}, {video.name} ({video.stat().st_size / 1e3:.0f} kB, {len(flow)} "
          f"frames): reconstruction {1000 * timings['reconstruct_s'] / n:.0f} ms, drawing "
          f"{1000 * timings['draw_s'] / n:.0f} ms per {TILE[0]} x {TILE[1]} frame")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for arg in sys.argv[1:]:
        figures(arg)
