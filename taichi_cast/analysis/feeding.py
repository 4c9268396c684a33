"""Feeding and shrinkage porosity: where the solidification shrinkage of a casting ends up.

A356 is some 5.4 % smaller as a solid than as a liquid (rho 2,427 -> 2,566 kg/m3; the material's
`solidification_shrinkage` beta = 1 - rho_l / rho_s). Liquid that is still connected to a feeder
(a riser, the pouring cup, an open top: melt whose free surface is open to the air) draws metal
from it, and the feeder's level drops (pipe shrinkage); liquid cut off from every feeder feeds its
own shrinkage and leaves a cavity where it freezes last. This module follows that through the
frames of a finished run, on the cavity lattice of fill_map.npz, with numpy and scipy.ndimage
only (no Taichi): it runs after the simulation and does not change it.

The model, per pair of consecutive frames (docs/model.md, "Feeding and shrinkage porosity"):

1. Liquid cells: cavity cells holding a melt particle with f_s below its material's
   `feeding_solid_fraction` (0.7 for A356: the end of mass feeding; beyond it the dendrite
   network is coherent and liquid no longer flows to the feeder in bulk). Face-connected liquid
   cells form a liquid region (scipy.ndimage.label, the convention of defects.py).
2. Open air: empty cavity cells (no metal, or metal drained into the casting as pipe) connected
   to the cavity's open top (an STL mould's opening, the top row of a box without a lid). A
   region is *fed* when one of its cells lies in the open top or shares a face with open air;
   otherwise it is *isolated*. Empty cells sealed inside the melt (a trapped bubble) feed
   nothing, and a permeable sand wall lets air out but no metal in, so neither counts.
3. Shrinkage: a melt particle whose f_s rose by d f_s since the last frame shrank by
   beta * d f_s * m / rho_l (its volume as a liquid; per metre of depth in 2D). That deficit is
   charged to the liquid region the particle is in; a particle past the feeding limit is charged
   to the region it last belonged to (interdendritic feeding from the liquid that surrounded it
   when it crossed the limit), to the nearest of that region's descendants where it has split.
   Following the lineage, and not simply the nearest liquid, keeps a pocket from being fed
   through a solid wall by an unrelated region. Once every descendant has frozen no liquid path
   is left: the particle's further shrinkage stays where it is, as dispersed porosity (below the
   2 % of a macro pore; the Niyama map beside it is the criterion for that).
4. A fed region's deficit is taken from its top (against gravity): its highest liquid layer of
   cells is emptied first, uniformly across the layer, then the next one, so the level falls as a
   flat surface; emptied cells are open air for the next frame, so the free surface follows the
   pipe down. The pipe's depth is the distance from the original top of the metal to the lowest
   emptied level.
5. An isolated region keeps its deficit; when it splits, the deficit is shared among the parts
   by their liquid volume; when it vanishes (all its cells past the feeding limit) the deficit
   becomes porosity in its last cells, the least solid one first (the last to freeze), each
   filled to a porosity fraction of 1 before the next, spreading ring by ring into the
   neighbouring metal where those are full.

Conservation by construction: porosity + pipe + the deficit of isolated liquid not yet frozen
equals the sum of beta * d f_s * volume over every particle and frame (what does not balance is
only remelting, d f_s < 0, which is recorded, not given back). Limits: the thermal solution does
not see the pipe or the pores (the emptied cells go on cooling as metal); the lattice resolves a
pipe or a pocket to a cell; frames a long time apart resolve when a region is cut off to a frame
(heat_frame_interval); liquid shrinkage above the liquidus and the solid's contraction are not
counted (they are not beta).

Volumes are m3, and m3 per metre of depth (= m2) in 2D, as the particle masses are.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Optional

import numpy as np
from scipy import ndimage

from ..kinds import MELT_KINDS
from .feeding_report import REGION_MIN_FRACTION, _cells, _face, build_report, fraction, \
    headline, pipes, porosity_regions, summary_line

__all__ = ["FeedingError", "FeedingMaterials", "FeedingResult", "liquid_regions", "drain_top",
           "deposit", "analyse_frames", "analyse_run", "materials_of_run", "write_porosity",
           "porosity_regions", "pipes", "headline", "summary_line", "REGION_MIN_FRACTION"]

# a cell drained to within this of empty is open air for the next frame (round-off of the sums)
_EMPTY = 1e-9


class FeedingError(ValueError):
    """A run or an input the feeding analysis cannot use; the message names the fix."""


@dataclass(frozen=True)
class FeedingMaterials:
    """Per material index (run.json's `materials` list): name, beta, feeding limit, rho_l."""
    names: list
    shrinkage: np.ndarray          # beta = 1 - rho_l / rho_s
    feeding_solid_fraction: np.ndarray
    density: np.ndarray            # of the liquid, kg/m3 (particle volume = mass / density)

    def __post_init__(self):
        n = len(self.names)
        for key in ("shrinkage", "feeding_solid_fraction", "density"):
            if np.shape(getattr(self, key)) != (n,):
                raise FeedingError(f"FeedingMaterials.{key} needs one value per material ({n})")
        if np.any(~(self.density > 0)):
            raise FeedingError("every material needs a positive density (kg/m3)")
        if np.any((self.shrinkage < 0) | (self.shrinkage >= 0.5)):
            raise FeedingError("solidification_shrinkage must lie in [0, 0.5) (A356 0.054)")
        if np.any((self.feeding_solid_fraction <= 0) | (self.feeding_solid_fraction > 1)):
            raise FeedingError("feeding_solid_fraction must lie in (0, 1] (about 0.7)")


@dataclass
class FeedingResult:
    """The report (plain JSON types) and, per particle of the last frame, the porosity and the
    pipe (volume fractions of its cell: emptied by a shrinkage cavity, drained into the casting)."""
    report: dict
    porosity: np.ndarray
    pipe: np.ndarray
    volume: np.ndarray = field(repr=False)   # per particle, m3 (m2 in 2D)
    x: np.ndarray = field(repr=False)


# ----------------------------------------------------------------------- region logic
def liquid_regions(liquid: np.ndarray, metal: np.ndarray, cavity: np.ndarray,
                   open_top: np.ndarray) -> tuple[np.ndarray, int, np.ndarray]:
    """Label the liquid regions and say which are fed.

    liquid: cells holding liquid (f_s below the feeding limit); metal: cells holding any metal;
    cavity: the cavity; open_top: cavity cells open to the atmosphere from above. Returns
    (labels, n, fed): labels 1..n on the liquid cells (face connectivity, 0 elsewhere), fed a
    bool array of length n + 1 (fed[0] unused). A region is fed when a cell of it lies in
    open_top or shares a face with open air: empty cavity cells (cavity & ~metal) connected to
    open_top."""
    liquid, metal = np.asarray(liquid, bool), np.asarray(metal, bool)
    cavity, open_top = np.asarray(cavity, bool), np.asarray(open_top, bool)
    for name, a in (("metal", metal), ("cavity", cavity), ("open_top", open_top)):
        if a.shape != liquid.shape:
            raise FeedingError(f"{name} has shape {a.shape}, liquid has {liquid.shape}")
    structure = _face(liquid.ndim)
    labels, n = ndimage.label(liquid, structure=structure)
    fed = np.zeros(n + 1, bool)
    if n == 0:
        return labels, n, fed
    air = cavity & ~metal
    air_labels, _ = ndimage.label(air, structure=structure)
    open_ids = np.unique(air_labels[open_top & air])
    open_air = np.isin(air_labels, open_ids[open_ids > 0])
    feeders = (liquid & open_top) | (liquid & ndimage.binary_dilation(open_air, structure))
    fed[np.unique(labels[feeders])] = True
    fed[0] = False
    return labels, n, fed


def drain_top(volume: float, candidates: np.ndarray, height: np.ndarray,
              capacity: np.ndarray) -> tuple[np.ndarray, float]:
    """Take `volume` from the top of a fed region: the candidates' capacities (m3 each, the
    metal left in their cells) emptied layer by layer from the highest `height` (an integer row
    along 'up'), uniformly within a layer. Returns (taken per candidate, what is left over:
    more than the region holds)."""
    taken = np.zeros(len(candidates))
    left = float(volume)
    if left <= 0 or not len(candidates):
        return taken, max(left, 0.0)
    rows = np.unique(height)[::-1]
    for row in rows:
        here = height == row
        cap = capacity[here]
        total = float(cap.sum())
        if total <= 0:
            continue
        if total <= left:
            taken[here] = cap
            left -= total
        else:
            taken[here] = cap * (left / total)
            left = 0.0
            break
    return taken, left


def deposit(volume: float, seed: np.ndarray, reach: np.ndarray, cell_of: np.ndarray,
            order_key: np.ndarray, capacity: np.ndarray) -> tuple[np.ndarray, float]:
    """Place `volume` of porosity starting in the lattice cells `seed`: the particles there
    (cell_of: each particle's flat cell index, -1 outside) in ascending `order_key` (the least
    solid, the last to freeze, first), each filled to its capacity before the next; when the
    seed's particles are full, the next ring of `reach` cells around it (face neighbours: the
    cells holding melt, full ones included, so that porosity spreads past a pore already full),
    and so on. Returns (per particle volume placed, what could not be placed)."""
    placed = np.zeros(len(cell_of))
    left = float(volume)
    if left <= 0:
        return placed, 0.0
    structure = _face(seed.ndim)
    seed = np.asarray(seed, bool)
    done = np.zeros(seed.shape, bool)
    ring = seed & reach
    if not ring.any():                   # the seed's melt moved on: start around it
        done = seed.copy()
        ring = ndimage.binary_dilation(seed, structure) & reach & ~seed
    flat_ok = cell_of >= 0
    while left > 0 and ring.any():
        in_ring = np.zeros(len(cell_of), bool)
        in_ring[flat_ok] = ring.ravel()[cell_of[flat_ok]]
        idx = np.nonzero(in_ring & (capacity > 0))[0]
        for i in idx[np.argsort(order_key[idx], kind="stable")]:
            take = min(float(capacity[i]), left)
            placed[i] = take
            left -= take
            if left <= 0:
                break
        done |= ring
        ring = ndimage.binary_dilation(done, structure) & reach & ~done
    return placed, max(left, 0.0)


# ----------------------------------------------------------------------- the analysis
def _marked(flat: np.ndarray, which: np.ndarray, shape) -> np.ndarray:
    """The lattice (of `shape`) with the cells of the particles `which` set (flat: each
    particle's flat cell index, >= 0 for those)."""
    cells = np.zeros(int(np.prod(shape)), bool)
    cells[flat[which]] = True
    return cells.reshape(shape)


@dataclass
class _Region:
    parent: int                 # id of the region it came from in the previous frame (0: new)
    fed: bool
    cells: int
    deficit: float = 0.0        # shrinkage not yet fed or placed (isolated regions), m3
    isolated_since: Optional[float] = None
    liquid_at_isolation: float = 0.0


def analyse_frames(frames: Iterable[dict], *, cavity: np.ndarray, open_top: np.ndarray,
                   origin, dx: float, materials: FeedingMaterials, up_axis: Optional[int] = None,
                   up_sign: float = 1.0) -> FeedingResult:
    """The feeding analysis over snapshots in time order (each a dict with t, x, kind, fs, mass,
    material; particle i the same in every frame, later frames may append particles).

    cavity, open_top: the cavity lattice and its cells open to the atmosphere (fill_map.npz);
    origin, dx: the lattice (cell k centred at origin + (k + 0.5) dx); up_axis / up_sign: the
    direction against gravity (default: the last axis, up = +)."""
    cavity = np.asarray(cavity, bool)
    open_top = np.asarray(open_top, bool)
    shape, dim = cavity.shape, cavity.ndim
    if open_top.shape != shape:
        raise FeedingError(f"open_top has shape {open_top.shape}, cavity has {shape}")
    open_top = open_top & cavity
    origin = np.asarray(origin, float).reshape(-1)
    if origin.shape != (dim,) or not (np.isfinite(dx) and dx > 0):
        raise FeedingError(f"the lattice needs {dim} origin components and dx > 0")
    up_axis = dim - 1 if up_axis is None else int(up_axis)
    n_mat = len(materials.names)

    n = 0
    fs_prev = np.zeros(0)
    volume = np.zeros(0)
    porosity = np.zeros(0)           # volume of pore per particle, m3
    pipe = np.zeros(0)               # volume drained from the particle's cell, m3
    owner = np.zeros(0, np.int64)    # the region a particle last belonged to (0: none)
    regions: dict[int, _Region] = {}
    prev_ids = np.zeros(shape, np.int64)     # lattice: region id of each liquid cell last frame
    next_id = 1
    totals = {"shrinkage": 0.0, "remelted": 0.0, "dispersed": 0.0, "unplaced": 0.0,
              "pipe_overflow": 0.0}
    cut_off = []                     # isolated regions as they vanished: what they left
    frames_seen, t, snap = 0, None, None

    for snap in frames:
        frames_seen += 1
        t = float(snap["t"])
        kind = np.asarray(snap["kind"])
        m_idx = np.asarray(snap["material"]).astype(np.int64)
        if m_idx.size and (m_idx.min() < 0 or m_idx.max() >= n_mat):
            raise FeedingError(f"a particle's material index {int(m_idx.max())} is outside the "
                               f"run's {n_mat} materials")
        fs = np.asarray(snap["fs"], float)
        n_now = len(kind)
        if n_now < n:
            raise FeedingError(f"frame at t = {t:g} s holds {n_now} particles, the one before "
                               f"{n}: frames must keep their particles (a pour only appends)")
        if n_now > n:                            # particles that appeared (a pour)
            grow = n_now - n
            fs_prev = np.concatenate([fs_prev, fs[n:]])
            porosity, pipe = np.concatenate([porosity, np.zeros(grow)]), \
                np.concatenate([pipe, np.zeros(grow)])
            owner = np.concatenate([owner, np.zeros(grow, np.int64)])
            volume = np.concatenate([volume, np.zeros(grow)])
            n = n_now
        melt = np.isin(kind, MELT_KINDS)
        volume = np.where(melt, np.asarray(snap["mass"], float) / materials.density[m_idx],
                          volume)
        beta = materials.shrinkage[m_idx]
        limit = materials.feeding_solid_fraction[m_idx]
        idx, flat = _cells(snap["x"], origin, dx, shape)
        in_cav = melt & (flat >= 0)
        in_cav[in_cav] = cavity.ravel()[flat[in_cav]]
        left_frac = 1.0 - (porosity + pipe) / np.where(volume > 0, volume, 1.0)
        drained = left_frac <= _EMPTY
        metal_p = in_cav & ~drained
        liquid_p = metal_p & (fs < limit)
        metal = _marked(flat, metal_p, shape)
        # porosity spreads through every cell holding melt, those already full of porosity
        # included (a region's last cells may be: its rest goes into the metal beyond them);
        # it is placed only where there is room (capacity)
        held = _marked(flat, in_cav, shape)
        liquid = _marked(flat, liquid_p, shape)

        labels, n_lab, fed_raw = liquid_regions(liquid, metal, cavity, open_top)
        # each region now comes from the region of the previous frame it overlaps most
        ids = np.zeros(n_lab + 1, np.int64)
        children: dict[int, list[int]] = {}
        new_regions: dict[int, _Region] = {}
        if n_lab:
            cells_per = np.bincount(labels.ravel(), minlength=n_lab + 1)
            both = (labels > 0) & (prev_ids > 0)
            parent_of = np.zeros(n_lab + 1, np.int64)
            if both.any():
                pairs, counts = np.unique(np.stack([labels[both], prev_ids[both]]), axis=1,
                                          return_counts=True)
                order = np.lexsort((-counts, pairs[0]))     # per label, the biggest overlap first
                first = np.unique(pairs[0][order], return_index=True)[1]
                parent_of[pairs[0][order][first]] = pairs[1][order][first]
            for lab in range(1, n_lab + 1):
                rid = next_id
                next_id += 1
                ids[lab] = rid
                par = int(parent_of[lab])
                reg = _Region(parent=par, fed=bool(fed_raw[lab]), cells=int(cells_per[lab]))
                old = regions.get(par)
                if old is not None and not reg.fed:
                    reg.isolated_since = old.isolated_since
                    reg.liquid_at_isolation = old.liquid_at_isolation
                if not reg.fed and reg.isolated_since is None:
                    reg.isolated_since = t
                new_regions[rid] = reg
                children.setdefault(par, []).append(rid)
        cur_ids = ids[labels]
        for rid, reg in new_regions.items():
            if not reg.fed and reg.isolated_since == t:
                # cut off now: the liquid it holds is what it has to feed from
                reg.liquid_at_isolation = float(volume[liquid_p & (
                    cur_ids.ravel()[np.maximum(flat, 0)] == rid)].sum())

        # ownership: liquid particles belong to their region; the others follow their lineage
        new_owner = np.zeros(n, np.int64)
        new_owner[liquid_p] = cur_ids.ravel()[flat[liquid_p]]
        follow = ~liquid_p & (owner > 0)
        nearest = None
        for par in np.unique(owner[follow]):
            kids = children.get(int(par), [])
            mine = follow & (owner == par)
            if len(kids) == 1:
                new_owner[mine] = kids[0]
            elif len(kids) > 1:
                if nearest is None:
                    nearest = ndimage.distance_transform_edt(
                        ~liquid, return_distances=False, return_indices=True)
                who = np.nonzero(mine)[0]
                inside = flat[who] >= 0
                pick = np.zeros(len(who), np.int64)
                if inside.any():
                    near_cell = tuple(nearest[(slice(None), *idx[who[inside]].T)])
                    pick[inside] = cur_ids[near_cell]
                bad = ~np.isin(pick, kids)
                if bad.any():                 # nearest liquid is another lineage: nearest kid
                    centres = np.array([np.argwhere(cur_ids == k).mean(axis=0) for k in kids])
                    d = np.linalg.norm(idx[who[bad]][:, None, :] - centres[None], axis=2)
                    pick[bad] = np.asarray(kids)[np.argmin(d, axis=1)]
                new_owner[who] = pick
        owner = new_owner

        # the shrinkage since the last frame
        dfs = np.where(melt, fs - fs_prev, 0.0)
        charge = beta * np.clip(dfs, 0.0, None) * volume
        totals["shrinkage"] += float(charge.sum())
        totals["remelted"] += float((beta * np.clip(-dfs, 0.0, None) * volume).sum())
        fs_prev = np.where(melt, fs, fs_prev)
        capacity = lambda: np.where(metal_p, np.maximum(volume - porosity - pipe, 0.0), 0.0)

        # regions that vanished since the last frame: their deficit into their last cells
        for par, reg in regions.items():
            if par in children or reg.deficit <= 0:
                continue
            placed, lost = deposit(reg.deficit, prev_ids == par, held, flat, fs, capacity())
            porosity += placed
            totals["unplaced"] += lost
            cut_off.append({"vanished_s": t, "isolated_since_s": reg.isolated_since,
                            "liquid_at_isolation_m3": reg.liquid_at_isolation,
                            "porosity_m3": reg.deficit - lost})
        # split deficits go to the parts by their liquid volume
        for par, kids in children.items():
            old = regions.get(par)
            if old is None or old.deficit <= 0:
                continue
            cells = np.array([new_regions[k].cells for k in kids], float)
            for k, share in zip(kids, cells / cells.sum()):
                new_regions[k].deficit += old.deficit * share
        # this frame's charges: to the owning region, or in place
        owned = owner > 0
        if owned.any():
            sums = np.bincount(owner[owned], weights=charge[owned], minlength=next_id)
            for rid in np.nonzero(sums)[0]:
                new_regions[int(rid)].deficit += float(sums[rid])
        stray = ~owned & (charge > 0)
        if stray.any():
            cap = np.maximum(volume - porosity - pipe, 0.0)
            fit = np.minimum(charge, cap)
            porosity[stray] += fit[stray]
            totals["dispersed"] += float(fit[stray].sum())
            over = float((charge - fit)[stray].sum())
            if over > 0:                          # a full cell: around it, as a pore
                seed = _marked(flat, stray & (flat >= 0), shape)
                placed, lost = deposit(over, seed, held, flat, fs, capacity())
                porosity += placed
                totals["unplaced"] += lost
        # fed regions take theirs from the top of their liquid
        height = idx[:, up_axis] * (1 if up_sign >= 0 else -1)
        for rid, reg in new_regions.items():
            if not reg.fed or reg.deficit <= 0:
                continue
            cand = np.nonzero(liquid_p & (owner == rid))[0]
            taken, left = drain_top(reg.deficit, cand, height[cand], capacity()[cand])
            pipe[cand] += taken
            if left > 0:
                totals["pipe_overflow"] += left
            reg.deficit = left
        regions = new_regions
        prev_ids = cur_ids

    if frames_seen == 0:
        raise FeedingError("no frames to analyse: run the case first")
    pending = sum(r.deficit for r in regions.values())
    # complete: every melt particle solid, so no deficit is left pending
    all_solid = not np.any(np.isin(snap["kind"], MELT_KINDS) & (np.asarray(snap["fs"]) < 1.0))
    report = build_report(t=t, frames=frames_seen, x=np.asarray(snap["x"], float),
                          volume=volume, porosity=porosity, pipe=pipe, totals=totals,
                          pending=pending, cavity=cavity, origin=origin, dx=dx, up_axis=up_axis,
                          up_sign=up_sign, cut_off=cut_off, materials=materials,
                          complete=all_solid and pending == 0)
    return FeedingResult(report=report, porosity=np.clip(fraction(porosity, volume), 0, 1),
                         pipe=np.clip(fraction(pipe, volume), 0, 1), volume=volume,
                         x=np.asarray(snap["x"], float))


# ----------------------------------------------------------------------- a run folder
FRAME_KEYS = ("t", "x", "kind", "fs", "mass", "material")


def materials_of_run(run, names: Optional[list] = None) -> FeedingMaterials:
    """The run's materials (run.json's list, in its order, or `names`) with the case's
    overrides (case.resolved.toml's [materials])."""
    from ..case.materials import PRESETS
    from ..case.models import MaterialSpec
    names = list(run.manifest()["materials"] if names is None else names)
    specs = run.resolved_case().get("materials", {})
    mats = []
    for name in names:
        if name == "wall" and name not in specs:
            # the mould's slot of the material table (setup/resolve.py): never shrinks
            mats.append(None)
        elif name in specs:
            mats.append(MaterialSpec(**specs[name]).build(name))
        elif name in PRESETS:
            mats.append(PRESETS[name])
        else:
            raise FeedingError(f"material '{name}' of run.json is neither a preset nor in "
                               f"case.resolved.toml's [materials]: the folder is incomplete")
    return FeedingMaterials(
        names=names,
        shrinkage=np.array([m.solidification_shrinkage if m else 0.0 for m in mats], float),
        feeding_solid_fraction=np.array([m.feeding_solid_fraction if m else 1.0 for m in mats],
                                        float),
        density=np.array([m.density if m else 1.0 for m in mats], float))


def _up_direction(case: dict, dim: int) -> tuple[int, float]:
    g = np.asarray(case.get("gravity") or [0.0] * (dim - 1) + [-9.81], float)
    if not np.any(g):
        return dim - 1, 1.0                   # no gravity: 'up' is +last axis by convention
    axis = int(np.argmax(np.abs(g)))
    return axis, -float(np.sign(g[axis]))


def analyse_run(run, material_names: Optional[list] = None) -> FeedingResult:
    """The feeding analysis of a finished run folder (`run`: a post.folder.RunFolder; its
    frames, fill_map.npz, case.resolved.toml and run.json's material list, or `material_names`
    in its place: the runner's, before run.json is written)."""
    if not run.has_frames() or not run.fill_map_path.exists():
        raise FeedingError(f"'{run.path}' holds no frames or no fill_map.npz: run the case "
                           f"first (taichi-cast run CASE --out {run.path})")
    fm = run.fill_map()
    if "open_top" not in fm:
        raise FeedingError(f"{run.fill_map_path} has no open_top mask (written before the "
                           f"feeding analysis existed): run the case again")
    case = run.resolved_case()
    cavity = np.asarray(fm["cavity"], bool)
    axis, sign = _up_direction(case, cavity.ndim)
    frames = (run.read_frame(p, FRAME_KEYS) for p in run.frames())
    return analyse_frames(frames, cavity=cavity, open_top=fm["open_top"], origin=fm["origin"],
                          dx=fm["dx"], materials=materials_of_run(run, material_names),
                          up_axis=axis, up_sign=sign)


def write_porosity(run, result: FeedingResult) -> str:
    """Put the per-particle `porosity` and `pipe` (volume fractions) into the last frame of
    `run` (a RunFolder; rewritten atomically, every other array kept)."""
    path = run.frames()[-1]
    n = run.frame_size(-1)
    if len(result.porosity) != n:
        raise FeedingError(f"{path.name} holds {n} particles, the analysis {len(result.porosity)}")
    run.update_frame(path, {"porosity": result.porosity.astype(np.float32),
                            "pipe": result.pipe.astype(np.float32)})
    return str(path)
