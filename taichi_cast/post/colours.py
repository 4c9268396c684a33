"""Colours of a run's pictures: the colour modes, their fixed scales for a whole run, the value
each particle is coloured by, the mould's colours, and the text and colour bar laid over a
frame (Pillow). Host-side numpy: the renderer (post/render.py) takes the colours as they come."""
import numpy as np

from ..kinds import MELT_KINDS, WALL

COLOR_MODES = ("temperature", "fill", "solid_fraction", "speed")
MOULD_GREY = np.array([0.62, 0.63, 0.66], np.float32)
CMAPS = {"temperature": "inferno", "fill": "viridis", "solid_fraction": "cividis",
         "speed": "plasma"}
LABELS = {"temperature": "T (°C)", "fill": "melt arrived (s)", "solid_fraction": "solid fraction",
          "speed": "speed (m/s)"}


def colour_map(name: str) -> np.ndarray:
    """(256, 3) float lookup table of a matplotlib colour map."""
    import matplotlib
    return matplotlib.colormaps[name](np.linspace(0, 1, 256))[:, :3].astype(np.float32)


def scale_for(mode: str, run_dir=None, first=None, case=None) -> tuple[float, float]:
    """The fixed colour scale of a mode for a whole run: temperature from ambient (the coldest
    thing at the start) to the pour temperature, fill from 0 to the last arrival, f_s 0..1, speed
    0..the case's expected maximum."""
    if mode == "temperature":
        lo = float(np.min(first["T"])) if first is not None and len(first["T"]) else 20.0
        hi = lo + 1.0
        if first is not None:
            melt = np.isin(first["kind"], MELT_KINDS)
            if melt.any():
                hi = max(hi, float(first["T"][melt].max()))
        if case is not None and case.get("inlet"):
            hi = max(hi, float(case["inlet"]["temperature"]))
        return lo, hi
    if mode == "solid_fraction":
        return 0.0, 1.0
    if mode == "speed":
        v = (case or {}).get("sph", {}).get("max_expected_speed") or 1.0
        return 0.0, float(v)
    if mode == "fill":
        if run_dir is not None:
            from .folder import RunFolder
            arr = RunFolder(run_dir).fill_map()["arrival"]
            top = float(arr.max()) if (arr >= 0).any() else 1.0
            return 0.0, max(top, 1e-6)
        return 0.0, 1.0
    raise ValueError(f"colour mode '{mode}' is unknown: choose one of {', '.join(COLOR_MODES)}")


def mode_values(snap: dict, mode: str, fill_map: dict | None = None) -> np.ndarray:
    """The value each particle is coloured by in a mode (fill: the arrival time of the fill
    map's cell it sits in)."""
    kind = snap["kind"]
    if mode == "temperature":
        return np.asarray(snap["T"], np.float32)
    if mode == "solid_fraction":
        return np.asarray(snap["fs"], np.float32)
    if mode == "speed":
        return np.linalg.norm(snap["v"], axis=1).astype(np.float32)
    if mode == "fill":
        value = np.zeros(len(kind), np.float32)
        if fill_map is not None:
            idx = np.floor((snap["x"] - fill_map["origin"]) / fill_map["dx"]).astype(int)
            shape = np.asarray(fill_map["arrival"].shape)
            ok = np.all((idx >= 0) & (idx < shape), axis=1)
            value[ok] = fill_map["arrival"][tuple(idx[ok].T)]
        return value
    raise ValueError(f"colour mode '{mode}' is unknown: choose one of {', '.join(COLOR_MODES)}")


def value_colours(value: np.ndarray, scale: tuple[float, float], lut: np.ndarray) -> np.ndarray:
    lo, hi = scale
    t = np.clip((np.asarray(value, np.float32) - lo) / max(hi - lo, 1e-30), 0.0, 1.0)
    return lut[(t * 255).astype(int)]


def mould_colours(colours: np.ndarray, mode: str, section: bool = False) -> np.ndarray:
    """The mould by its temperature in the temperature mode, paler than the melt so the melt
    stands out; grey otherwise (the cut face a little more coloured: it shows the die's heat)."""
    if mode != "temperature":
        return np.broadcast_to(MOULD_GREY, colours.shape).copy()
    keep = 0.6 if section else 0.55
    return keep * colours + (1.0 - keep) * MOULD_GREY


def particle_colours(snap: dict, mode: str, scale: tuple[float, float], lut: np.ndarray,
                     fill_map: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(mask of particles drawn, their colours): melt by the mode, the mould grey (by its own
    temperature in the temperature mode); what left the simulation is not drawn."""
    kind = snap["kind"]
    draw = np.isin(kind, MELT_KINDS) | (kind == WALL)
    colours = value_colours(mode_values(snap, mode, fill_map), scale, lut)
    wall = kind == WALL
    colours[wall] = mould_colours(colours[wall], mode)
    return draw, colours[draw]


def text_lines(draw, lines: list[str], size: int, spacing: float = 1.3):
    """Lines of text from the top-left corner of a Pillow drawing; returns the font used."""
    from PIL import ImageFont
    try:
        font = ImageFont.load_default(size=size)
    except TypeError:                                  # Pillow < 10.1
        font = ImageFont.load_default()
    y = size // 2
    for line in lines:
        draw.text((size // 2, y), line, fill=(235, 235, 235), font=font)
        y += int(size * spacing)
    return font


def overlay(img: np.ndarray, lines: list[str], scale: tuple[float, float], lut: np.ndarray,
            label: str) -> np.ndarray:
    """Text in the top-left corner and a labelled colour bar on the right (Pillow)."""
    from PIL import Image, ImageDraw

    h, w = img.shape[:2]
    pil = Image.fromarray(img)
    draw = ImageDraw.Draw(pil)
    size = max(12, h // 40)
    font = text_lines(draw, lines, size)
    bar_h, bar_w = int(0.5 * h), max(8, w // 80)
    x0, y0 = w - 5 * size - bar_w, (h - bar_h) // 2
    for k in range(bar_h):
        c = lut[int(255 * (1 - k / max(bar_h - 1, 1)))]
        draw.line([(x0, y0 + k), (x0 + bar_w, y0 + k)], fill=tuple(int(255 * v) for v in c))
    lo, hi = scale
    for frac in (0.0, 0.5, 1.0):
        v = lo + frac * (hi - lo)
        text = f"{v:.0f}" if abs(hi - lo) >= 20 else f"{v:.3g}"
        draw.text((x0 + bar_w + 4, y0 + int((1 - frac) * bar_h) - size // 2), text,
                  fill=(235, 235, 235), font=font)
    draw.text((x0 - size, y0 - int(1.6 * size)), label, fill=(235, 235, 235), font=font)
    return np.asarray(pil)
