"""Defects watched during a casting run, and the defect summary at its end (summary.json).

`DefectWatch` holds the host state of the per-frame watches, in plain attributes (numbers,
dicts, numpy arrays), so a checkpoint finds and saves it like any other host state:

- the defect maps of the current step (trapped air, unfilled cavity), computed once per step:
  a frame's snapshot and the entrapment watch both ask, and the masks do not depend on the
  particles' order;
- air trapped during the fill: every cell ever trapped, the largest trapped volume (when,
  where, which regions) and the first time any air was trapped;
- melt through an STL mould's wall: the lattice cells that are neither cavity nor wall (and the
  top of the cavity along the spill axis), computed on the first check.

`defect_summary` reads misrun, cold shuts and entrapment from the last snapshot, the maps, the
arrival times and what the watch collected. Everything is handed in: nothing here knows the
Simulation. The lattice analysis underneath is defects.py; scipy is imported only when used.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..errors import InstabilityError
from ..kinds import FLUID, FROZEN, MELT_KINDS


def _no_peak() -> dict:
    return {"peak_volume_m3": 0.0, "peak_time_s": None, "peak_centroid_m": None,
            "peak_regions": []}


@dataclass
class DefectWatch:
    """The per-frame defect watches' state for one run; `reset(shape)` starts it over."""
    ever_trapped: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    entrapment_peak: dict = field(default_factory=_no_peak)
    entrapment_first: float | None = None
    maps_step: int = -1               # the step the cached maps belong to (-1: none)
    maps: tuple | None = None         # (regions, trapped, unfilled) of that step
    exterior: np.ndarray | None = None  # STL moulds: lattice cells neither cavity nor wall
    cavity_top: float = 1e30          # ... and the cavity's top along the spill axis

    @classmethod
    def fresh(cls, shape) -> "DefectWatch":
        w = cls()
        w.reset(shape)
        return w

    def reset(self, shape):
        """Nothing seen yet, on a cavity lattice of this shape."""
        self.ever_trapped = np.zeros(shape, dtype=bool)
        self.entrapment_peak = _no_peak()
        self.entrapment_first = None
        self.maps_step = -1
        self.maps = None
        self.exterior = None
        self.cavity_top = 1e30

    # ------------------------------------------------------------ maps
    def defect_maps(self, step: int, x: np.ndarray, kind: np.ndarray, cavity: np.ndarray,
                    vents: np.ndarray, arrival: Callable[[], np.ndarray], origin: np.ndarray,
                    dx: float, min_cells: int):
        """Lattice masks now: (air regions, trapped air, unfilled cavity). Trapped air is empty
        cavity with no way to a vent; unfilled cavity was never reached by melt (`arrival()`
        gives the arrival times, -1 where never; it is called only when the maps are computed).
        Computed once per step."""
        if self.maps is not None and self.maps_step == step:
            return self.maps
        from . import defects
        melt = defects.melt_cells(x[np.isin(kind, MELT_KINDS)], origin, dx, cavity.shape)
        regions, labels = defects.air_regions(cavity, melt, vents, origin, dx,
                                              min_cells=min_cells)
        trapped_ids = [k + 1 for k, r in enumerate(regions) if r["trapped"]]
        trapped = np.isin(labels, trapped_ids) if trapped_ids else np.zeros_like(melt)
        unfilled = cavity & (arrival() < 0)
        self.maps_step = step
        self.maps = (regions, trapped, unfilled)
        return self.maps

    # ------------------------------------------------------------ watches
    def watch_entrapment(self, regions: list, trapped: np.ndarray, t: float):
        """Per frame of the flow stage: air enclosed by melt with no way to a vent. Air is not
        simulated, so the melt later fills such a pocket anyway; in the mould the air would
        stay there (gas porosity): the pockets seen during the fill are the entrapment risk."""
        if not trapped.any():
            return
        self.ever_trapped |= trapped
        vol = float(sum(r["volume_m3"] for r in regions if r["trapped"]))
        if vol > self.entrapment_peak["peak_volume_m3"]:
            big = [r for r in regions if r["trapped"]]
            self.entrapment_peak = {"peak_volume_m3": vol, "peak_time_s": t,
                                    "peak_centroid_m": big[0]["centroid_m"],
                                    "peak_regions": big[:10]}
        if self.entrapment_first is None:
            self.entrapment_first = t

    def watch_walls(self, x: np.ndarray, kind: np.ndarray, t: float, *, cavity: np.ndarray,
                    wall: np.ndarray, origin: np.ndarray, dx: float, spill_axis: int,
                    spill_sign: float, wall_layers: int, sound_speed: float):
        """Per frame of the flow stage, for STL moulds (cavity and wall: the sampled mould's
        lattice masks): melt in a lattice cell that is neither cavity nor mould wall has gone
        through the wall (it would otherwise fall outside the mould, or rest on its outer face,
        unseen by the domain check). Raises InstabilityError."""
        if self.exterior is None:
            self.exterior = ~(cavity | wall)
            if spill_axis >= 0:
                centres = origin + (np.argwhere(cavity) + 0.5) * dx
                up = spill_sign * centres[:, spill_axis]
                self.cavity_top = float(up.max()) + 0.5 * dx if len(up) else 1e30
        melt = (kind == FLUID) | (kind == FROZEN)
        if not melt.any():
            return
        x = x[melt]
        idx = np.floor((x - origin) / dx).astype(np.int64)
        inside = np.all((idx >= 0) & (idx < np.asarray(cavity.shape)), axis=1)
        through = np.zeros(len(x), bool)
        through[inside] = self.exterior[tuple(idx[inside].T)]
        if spill_axis >= 0:
            # above the cavity's top is the pour's stream and the rim, where melt rises out of
            # the mould and the spill rule takes over: only melt lower down came through a wall
            through &= spill_sign * x[:, spill_axis] < self.cavity_top
        if through.any():
            where = ", ".join(f"{v:.4g}" for v in x[through][0])
            raise InstabilityError(
                f"{int(through.sum())} melt particle(s) went through the mould wall by t = "
                f"{t:.6g} s (for example at ({where}) m, outside the mould): the wall "
                f"({wall_layers} layers) did not hold the impact. Raise mould.wall_layers, "
                f"or sph.max_expected_speed to the real impact speed (sound speed now "
                f"{sound_speed:.3g} m/s), or lower the pour speed; a section thinner than 3 "
                f"spacings also needs a smaller sph.spacing. Frames written so far are kept.")


def particle_flags(x: np.ndarray, kind: np.ndarray, trapped: np.ndarray, unfilled: np.ndarray,
                   origin: np.ndarray, dx: float) -> dict:
    """Per particle: melt bordering trapped air (entrapment) and frozen melt bordering a region
    the melt never reached (misrun front)."""
    from . import defects
    melt = np.isin(kind, MELT_KINDS)
    entrap = melt & defects.particle_flags(x, origin, dx, trapped)
    front = (kind == FROZEN) & defects.particle_flags(x, origin, dx, unfilled)
    return {"entrapment": entrap, "misrun_front": front}


def no_flags(n: int) -> dict:
    """The per-particle defect flags where no casting is analysed."""
    return {"entrapment": np.zeros(n, bool), "misrun_front": np.zeros(n, bool)}


def defect_summary(*, x: np.ndarray, kind: np.ndarray, t_cold_shut: np.ndarray,
                   entrapment: np.ndarray, maps: tuple, arrival: np.ndarray, cavity: np.ndarray,
                   opening: np.ndarray | None, origin: np.ndarray, dx: float, min_cells: int,
                   fill_threshold: float, cold_shut_margin: float, pour_over: bool,
                   front_contacts: int, ever_trapped: np.ndarray,
                   entrapment_first: float | None, entrapment_peak: dict,
                   fill_fraction: float | None = None) -> dict:
    """Misrun, cold shuts and trapped air (summary.json): flags, where, when.

    x, kind, t_cold_shut, entrapment: the last snapshot (particles in id order; entrapment its
    per-particle flag); maps: DefectWatch.defect_maps of that state; arrival: when each cavity
    cell first held melt (-1: never); opening: an STL mould's pouring opening (None without
    one); pour_over: nothing is poured any more; front_contacts: melt fronts that met (any
    temperature); ever_trapped, entrapment_first, entrapment_peak: what the watch collected;
    fill_fraction: the fill by mass (solver/fill.py), so that a pour that stopped short is never
    called filled because the melt it has touches every part of the cavity.
    """
    from scipy import ndimage

    from . import defects
    dim = cavity.ndim
    regions, trapped, unfilled = maps
    # what stayed empty but is open to the pouring opening is headspace (a cup or sprue is
    # not poured to the brim), not a misrun
    lab, _ = ndimage.label(unfilled, ndimage.generate_binary_structure(dim, 1))
    if opening is None:
        opening = np.zeros_like(unfilled)
    head_ids = np.unique(lab[opening & (lab > 0)])
    headspace = np.isin(lab, head_ids[head_ids > 0])
    arrival = np.where(headspace, 0.0, arrival)
    unfilled_regions = defects.misrun_regions(cavity, arrival, origin, dx, min_cells=min_cells)
    unfilled_frac = float(sum(r["fraction"] for r in unfilled_regions))
    # a misrun: part of the cavity never reached, and the melt around it froze (the front
    # stopped). Where the melt around an empty pocket is mostly liquid, the melt went past it:
    # that is trapped air or a run still under way, not a misrun.
    melt_now = np.isin(kind, MELT_KINDS)
    lab2, _ = ndimage.label(cavity & (arrival < 0), ndimage.generate_binary_structure(dim, 1))
    misrun_frac = 0.0
    front = 0
    for r in unfilled_regions:
        # the region's label: the most common label inside its box
        lo_c = np.floor((np.asarray(r["bbox_m"][0]) - origin) / dx).astype(int)
        hi_c = np.floor((np.asarray(r["bbox_m"][1]) - origin) / dx).astype(int) + 1
        box = lab2[tuple(slice(a, b) for a, b in zip(lo_c, hi_c))]
        ids, counts = np.unique(box[box > 0], return_counts=True)
        region_id = int(ids[np.argmax(counts)]) if len(ids) else 0
        border = melt_now & defects.particle_flags(x, origin, dx, lab2 == region_id)
        share = float(np.mean(kind[border] == FROZEN)) if border.any() else 0.0
        r["frozen_border_share"] = share
        r["misrun"] = share >= 0.5
        if r["misrun"]:
            misrun_frac += r["fraction"]
            front += int(np.sum(border & (kind == FROZEN)))
    short = misrun_frac > 1.0 - fill_threshold
    misrun = bool(short and pour_over)
    if misrun:
        why = (f"the melt froze before the cavity filled: {misrun_frac * 100:.1f} % of the "
               f"cavity was never reached, behind {front} frozen front particles")
    elif short:
        why = "the front froze, but the run ended while the melt was still being poured"
    elif unfilled_frac > 1.0 - fill_threshold:
        why = (f"{unfilled_frac * 100:.1f} % of the cavity never reached, but the melt around "
               f"it is still liquid: trapped air, too little metal, or a run ended early")
    elif fill_fraction is not None and fill_fraction < fill_threshold:
        why = (f"every part of the cavity was reached, but the melt fills "
               f"{fill_fraction * 100:.1f} % of it (process.fill_threshold "
               f"{fill_threshold * 100:.3g} %)")
    else:
        why = "the cavity filled"
    cold = t_cold_shut >= 0
    cold_regions = []
    if cold.any():
        cells = defects.melt_cells(x[cold], origin, dx, cavity.shape)
        lab, count = ndimage.label(ndimage.binary_dilation(cells, np.ones((3,) * dim)))
        idx = np.floor((x[cold] - origin) / dx).astype(int)
        idx = np.clip(idx, 0, np.asarray(cavity.shape) - 1)
        ids = lab[tuple(idx.T)]
        for k in range(1, count + 1):
            sel = ids == k
            if not sel.any():
                continue
            pts = x[cold][sel]
            cold_regions.append({
                "particles": int(sel.sum()),
                "first_s": float(t_cold_shut[cold][sel].min()),
                "centroid_m": [float(v) for v in pts.mean(axis=0)],
                "bbox_m": [[float(v) for v in pts.min(axis=0)],
                           [float(v) for v in pts.max(axis=0)]]})
        cold_regions.sort(key=lambda r: -r["particles"])
    trapped_regions = [r for r in regions if r["trapped"]]
    return {
        "analysed": True,
        "misrun": {"flag": misrun, "why": why, "unfilled_fraction": unfilled_frac,
                   "misrun_fraction": misrun_frac,
                   "headspace_fraction": float(headspace.sum() / cavity.sum()),
                   "regions": unfilled_regions,
                   "frozen_front_particles": front},
        "cold_shut": {"flag": bool(cold.any()), "particles": int(cold.sum()),
                      "margin_K": cold_shut_margin,
                      "front_contacts": int(front_contacts),
                      "regions": cold_regions[:20]},
        "entrapment": {
            "flag": bool(trapped_regions) or bool(ever_trapped.any()),
            "at_end": {"regions": trapped_regions[:20],
                       "trapped_air_volume_m3": float(sum(r["volume_m3"]
                                                          for r in trapped_regions)),
                       "particles_bordering": int(np.sum(entrapment))},
            "during_fill": {"first_s": entrapment_first,
                            "cells_ever_trapped": int(ever_trapped.sum()),
                            "volume_ever_trapped_m3": float(ever_trapped.sum()) * dx ** dim,
                            **entrapment_peak},
            "note": "air is not simulated: the melt fills a pocket after it is enclosed, "
                    "where the air would stay; checked at every frame of the flow stage"},
    }
