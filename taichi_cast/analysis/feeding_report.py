"""The report of the feeding analysis (analysis/feeding.py): shrinkage cavities and pipes on
the cavity lattice, the run.json section, summary.json's headline and the line `taichi-cast run`
prints. numpy and scipy.ndimage only; volumes in m3 (per metre of depth in 2D)."""
from __future__ import annotations

import numpy as np
from scipy import ndimage

# a cell whose porosity fraction reaches this is part of a shrinkage cavity (a macro pore) in the
# report's regions; below it is dispersed porosity (at most beta times the f_s left when the last
# liquid around it froze: 0.054 * 0.3 = 1.6 % for A356)
REGION_MIN_FRACTION = 0.02
# a shrinkage cavity the particles resolve spans at least two spacings each way: 2 x 2 cells in
# 2D, 2 x 2 x 2 in 3D. A smaller pocket (the demo's were single cells, each the last liquid
# particle of a tiny region cut off by the particles' noisy freezing order) is below the
# resolution: its volume is real shrinkage but where it sits is noise; it is reported as
# dispersed porosity, with the pockets' count and volume
CAVITY_MIN_CELLS = {2: 4, 3: 8}
# the report lists the largest regions and pipes; the totals count all of them
MAX_LISTED = 20


def _face(dim: int) -> np.ndarray:
    return ndimage.generate_binary_structure(dim, 1)


def _cells(x: np.ndarray, origin: np.ndarray, dx: float, shape) -> tuple[np.ndarray, np.ndarray]:
    """Each point's lattice cell (the cell containing it) as an index row and a flat index
    (-1 outside the lattice or not finite)."""
    with np.errstate(invalid="ignore"):
        rel = (np.asarray(x, float) - origin) / dx
    ok = np.all(np.isfinite(rel), axis=1)
    idx = np.zeros(rel.shape, np.int64)
    idx[ok] = np.floor(rel[ok]).astype(np.int64)
    ok &= np.all((idx >= 0) & (idx < np.asarray(shape)), axis=1)
    flat = np.full(len(x), -1, np.int64)
    if ok.any():
        flat[ok] = np.ravel_multi_index(tuple(idx[ok].T), shape)
    return idx, flat


def fraction(v: np.ndarray, volume: np.ndarray) -> np.ndarray:
    """v / volume per particle, 0 where the volume is 0 (no melt there)."""
    return np.where(volume > 0, v / np.where(volume > 0, volume, 1.0), 0.0)


def volume_unit(dim: int) -> tuple[str, float]:
    """The unit the reports give volumes in and its factor from m3: cm3, or cm2 of the section
    (m3 per metre of depth) in 2D."""
    return ("cm3", 1e6) if dim == 3 else ("cm2", 1e4)


def _label_particles(x, hit, cavity_shape, origin, dx):
    """Face-connected lattice regions of the cells holding a `hit` particle: (idx, labels, n,
    each particle's label: 0 where not hit or outside the lattice)."""
    idx, flat = _cells(x, np.asarray(origin, float), dx, cavity_shape)
    hit = hit & (flat >= 0)
    mask = np.zeros(int(np.prod(cavity_shape)), bool)
    mask[flat[hit]] = True
    labels, n = ndimage.label(mask.reshape(cavity_shape), structure=_face(len(cavity_shape)))
    lab = np.zeros(len(x), np.int64)
    lab[hit] = labels.ravel()[flat[hit]]
    return idx, labels, n, lab


# ----------------------------------------------------------------------- the report
def _up(x: np.ndarray, up_axis: int, up_sign: float) -> np.ndarray:
    return x[:, up_axis] * (1.0 if up_sign >= 0 else -1.0)


def _point(v) -> list:
    return [float(c) for c in v]


def porosity_regions(x: np.ndarray, porosity_m3: np.ndarray, volume: np.ndarray, cavity_shape,
                     origin, dx: float, min_fraction: float = REGION_MIN_FRACTION) -> list:
    """The shrinkage cavities: face-connected cells holding a particle whose porosity fraction
    is at least `min_fraction`, largest volume first; each {volume_m3, centroid_m (weighted by
    pore volume), bbox_m ([min], [max] of the particles' positions), particles, cells,
    max_fraction}."""
    frac = fraction(porosity_m3, volume)
    _, labels, n, lab = _label_particles(x, frac >= min_fraction, cavity_shape, origin, dx)
    out = []
    for k in range(1, n + 1):
        mine = lab == k
        w = porosity_m3[mine]
        out.append({"volume_m3": float(w.sum()),
                    "centroid_m": _point(np.average(x[mine], axis=0, weights=w)),
                    "bbox_m": [_point(x[mine].min(axis=0)), _point(x[mine].max(axis=0))],
                    "particles": int(mine.sum()), "cells": int(np.sum(labels == k)),
                    "max_fraction": float(frac[mine].max())})
    return sorted(out, key=lambda r: -r["volume_m3"])


def pipes(x: np.ndarray, pipe_m3: np.ndarray, volume: np.ndarray, cavity_shape, origin,
          dx: float, up_axis: int, up_sign: float = 1.0) -> list:
    """The pipes: face-connected cells drained into the casting, largest first; each
    {volume_m3, depth_m (from the top of the metal there to the lowest emptied level),
    mean_depth_m (volume over the pipe's area at its top), top_m, bottom_m (along up),
    centroid_m, bbox_m, particles, surface_m (its width at the top in 2D, area in 3D)}."""
    frac = fraction(pipe_m3, volume)
    idx, _, n, lab = _label_particles(x, pipe_m3 > 0, cavity_shape, origin, dx)
    up = _up(x, up_axis, up_sign)
    dim = len(cavity_shape)
    out = []
    for k in range(1, n + 1):
        mine = lab == k
        top_cell = up[mine] + 0.5 * dx               # each cell's top; the void is its top part
        top = float(top_cell.max())
        bottom = float((top_cell - frac[mine] * dx).min())
        row = idx[mine][:, up_axis]
        highest = row == (row.max() if up_sign >= 0 else row.min())
        surface = float(highest.sum()) * dx ** (dim - 1)
        vol = float(pipe_m3[mine].sum())
        sign = 1.0 if up_sign >= 0 else -1.0
        out.append({"volume_m3": vol, "depth_m": top - bottom, "mean_depth_m": vol / surface,
                    "top_m": sign * top, "bottom_m": sign * bottom,
                    "centroid_m": _point(np.average(x[mine], axis=0, weights=pipe_m3[mine])),
                    "bbox_m": [_point(x[mine].min(axis=0)), _point(x[mine].max(axis=0))],
                    "particles": int(mine.sum()), "surface_m": surface})
    return sorted(out, key=lambda r: -r["volume_m3"])


def build_report(*, t, frames, x, volume, porosity, pipe, totals, pending, cavity, origin, dx,
            up_axis, up_sign, cut_off, materials, complete) -> dict:
    dim = cavity.ndim
    found = porosity_regions(x, porosity, volume, cavity.shape, origin, dx)
    min_cells = CAVITY_MIN_CELLS[dim]
    regions = [r for r in found if r["cells"] >= min_cells]
    pockets = [r for r in found if r["cells"] < min_cells]
    pipe_list = pipes(x, pipe, volume, cavity.shape, origin, dx, up_axis, up_sign)
    por, pip = float(porosity.sum()), float(pipe.sum())
    macro = float(sum(r["volume_m3"] for r in regions))
    charged = totals["shrinkage"]
    net = charged - totals["remelted"]
    accounted = por + pip + pending
    used = [k for k, b in enumerate(materials.shrinkage) if b > 0]
    return {
        "analysed": True, "complete": bool(complete), "dim": dim, "frames": frames, "t_end_s": t,
        "volume_unit": "m3" if dim == 3 else "m3 per metre of depth (m2): 2D",
        "materials": {materials.names[k]: {
            "solidification_shrinkage": float(materials.shrinkage[k]),
            "feeding_solid_fraction": float(materials.feeding_solid_fraction[k])} for k in used},
        "shrinkage_m3": net,
        "porosity_m3": por, "macro_porosity_m3": macro, "dispersed_porosity_m3": por - macro,
        "pipe_m3": pip,
        "pipe_depth_m": max((p["depth_m"] for p in pipe_list), default=None),
        "pending_m3": pending,
        "balance": {"accounted_m3": accounted, "charged_m3": charged,
                    "remelted_m3": totals["remelted"], "unplaced_m3": totals["unplaced"],
                    "relative_error": (accounted - net) / net if net > 0 else 0.0},
        "regions": len(regions), "porosity_regions": regions[:MAX_LISTED],
        "cavity_min_cells": min_cells,
        "pockets_below_resolution": {"count": len(pockets),
                                     "volume_m3": float(sum(r["volume_m3"] for r in pockets)),
                                     "largest": pockets[:MAX_LISTED]},
        "pipes": pipe_list[:MAX_LISTED],
        "cut_off_regions": len(cut_off),
        "cut_off": sorted(cut_off, key=lambda r: -r["porosity_m3"])[:MAX_LISTED],
        "region_min_fraction": REGION_MIN_FRACTION,
    }


def headline(report: dict) -> dict:
    """summary.json's `feeding`: porosity and pipe in cm3 (cm2 of the section in 2D), the
    deepest pipe in mm, where the largest cavity is, and the balance."""
    unit, scale = volume_unit(report["dim"])
    biggest = report["porosity_regions"][0] if report["porosity_regions"] else None
    pipe = report["pipes"][0] if report["pipes"] else None
    return {
        "complete": report["complete"],
        f"porosity_{unit}": report["porosity_m3"] * scale,
        f"macro_porosity_{unit}": report["macro_porosity_m3"] * scale,
        f"pipe_{unit}": report["pipe_m3"] * scale,
        "pipe_depth_mm": None if report["pipe_depth_m"] is None else report["pipe_depth_m"] * 1e3,
        "pipe_at_m": pipe["centroid_m"] if pipe else None,
        "porosity_regions": report["regions"],
        "largest_porosity_at_m": biggest["centroid_m"] if biggest else None,
        f"largest_porosity_{unit}": biggest["volume_m3"] * scale if biggest else None,
        "balance_relative_error": report["balance"]["relative_error"],
    }


def summary_line(report: dict) -> str:
    """One line for `taichi-cast run`: porosity, where, and the pipe."""
    h = headline(report)
    dim = report["dim"]
    unit = volume_unit(dim)[0]
    words = [f"shrinkage porosity {h[f'porosity_{unit}']:.3g} {unit}"
             + (" (2D section)" if dim == 2 else "")]
    if h["largest_porosity_at_m"] is not None:
        c = ", ".join(f"{v * 1e3:.0f}" for v in h["largest_porosity_at_m"])
        words[0] += (f", {h['porosity_regions']} cavit{'y' if h['porosity_regions'] == 1 else 'ies'}"
                     f", the largest {h[f'largest_porosity_{unit}']:.3g} {unit} at ({c}) mm")
    pockets = (report.get("pockets_below_resolution") or {}).get("count", 0)
    if pockets:
        words[0] += (f" ({pockets} pocket{'s' if pockets > 1 else ''} smaller than 2 spacings "
                     f"across counted as dispersed)")
    if h["pipe_depth_mm"] is not None:
        words.append(f"pipe {h[f'pipe_{unit}']:.3g} {unit}, {h['pipe_depth_mm']:.3g} mm deep")
    else:
        words.append("no pipe (no feeder)")
    if not h["complete"]:
        words.append("melt not all solid: incomplete")
    return "; ".join(words)
