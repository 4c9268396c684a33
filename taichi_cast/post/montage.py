"""Side-by-side pictures of several runs (a sweep's variants): one tile per run, labelled with its
parameter values, all on one colour scale so that colours compare across tiles."""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from .folder import ResolvedNumbers, RunFolder


def _tile_label(img: np.ndarray, lines: list[str]) -> np.ndarray:
    from PIL import Image, ImageDraw

    from .colours import text_lines
    pil = Image.fromarray(img)
    text_lines(ImageDraw.Draw(pil), lines, max(11, img.shape[0] // 18), spacing=1.25)
    return np.asarray(pil)


def _fmt_time(t: float) -> str:
    return f"t = {t * 1000:.1f} ms" if t < 1 else f"t = {t:.2f} s"


def make_montage(folders: list[Path], labels: list[dict], out: Path, mode: str = "temperature",
                 tile_width: int | None = None, fps: float = 10.0, arch: str = "cpu",
                 max_frames: int = 240) -> dict:
    """OUT/montage.png (every run's last frame) and OUT/montage.mp4 (the runs over time: each
    tile shows its latest frame at or before the montage's time and holds its last one when its
    run ended sooner). labels: per run, {parameter: value}."""
    from .colours import CMAPS, LABELS, colour_map, overlay, scale_for
    from .pictures import VideoWriter, render_snapshot
    from .render import Camera, Renderer, camera_preset, lift

    t_start = time.perf_counter()
    out = Path(out)
    runs = []
    for folder in folders:
        run = RunFolder(folder)
        frames = run.frames()
        case = run.resolved_case()
        first = run.read_frame(frames[0])
        fill_map = run.fill_map() if mode == "fill" else None
        runs.append({"run": run, "frames": frames, "times": run.frame_times(),
                     "numbers": ResolvedNumbers.of(case),
                     "first": first, "n_max": max(len(first["kind"]), run.frame_size(-1)),
                     "fill_map": fill_map, "scale": scale_for(mode, folder, first, case)})
    # one colour scale for all: the coldest start to the hottest melt (or the latest arrival)
    scale = (min(r["scale"][0] for r in runs), max(r["scale"][1] for r in runs))
    lut = colour_map(CMAPS[mode])
    dim = runs[0]["first"]["x"].shape[1]
    pts = np.concatenate([lift(r["first"]["x"]) for r in runs])
    lo, hi = pts.min(axis=0), pts.max(axis=0)

    n = len(runs)
    cols = math.ceil(math.sqrt(n))
    nrows = math.ceil(n / cols)
    tw = tile_width or (640 if n <= 4 else 480)
    th = (tw * 9 // 16) // 2 * 2
    cam: Camera = camera_preset("iso" if dim == 3 else "front", lo, hi, tw / th, dim)
    ren = Renderer(tw, th, max(r["n_max"] for r in runs), arch=arch)
    size = max(12, nrows * th // 40)
    margin = (7 * size + max(8, cols * tw // 80)) // 2 * 2
    H, W = nrows * th, cols * tw + margin

    def tile(r, k) -> np.ndarray:
        return render_snapshot(ren, r["run"].read_frame(r["frames"][k]), mode, scale, lut, cam,
                               0.5 * r["numbers"].spacing, r["fill_map"],
                               centre=0.5 * (lo + hi))

    # the montage's clock: the frames of the longest run, thinned to max_frames
    longest = max(runs, key=lambda r: r["times"][-1])
    clock = longest["times"]
    if len(clock) > max_frames:
        clock = clock[np.unique(np.linspace(0, len(clock) - 1, max_frames).round().astype(int))]
    cache: dict[int, tuple[int, np.ndarray]] = {}

    def compose(T: float) -> np.ndarray:
        canvas = np.zeros((H, W, 3), np.uint8)
        canvas[:] = (31, 33, 38)
        for i, r in enumerate(runs):
            k = int(np.searchsorted(r["times"], T + 1e-9, side="right") - 1)
            k = max(k, 0)
            if cache.get(i, (None,))[0] != k:
                cache[i] = (k, tile(r, k))
            t_k = float(r["times"][k])
            lines = [f"{key} = {val}" for key, val in labels[i].items()] or ["base case"]
            lines.append(_fmt_time(t_k) + ("  (run ended)" if k == len(r["times"]) - 1
                                           and t_k < T - 1e-9 else ""))
            img = _tile_label(cache[i][1], lines)
            y, x = (i // cols) * th, (i % cols) * tw
            canvas[y:y + th, x:x + tw] = img
        return overlay(canvas, [], scale, lut, LABELS[mode])

    video = VideoWriter(out / "montage.mp4", fps)
    try:
        for T in clock:
            video.add(compose(float(T)))
    finally:
        video.close()
    import imageio.v2 as iio
    final = compose(max(float(r["times"][-1]) for r in runs))
    iio.imwrite(out / "montage.png", final)
    return {"picture": str(out / "montage.png"), "video": str(out / "montage.mp4"),
            "frames": video.frames, "mode": mode, "scale": list(scale), "tiles": n,
            "size": [W, H], "seconds": time.perf_counter() - t_start}
