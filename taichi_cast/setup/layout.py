"""The initial particles of a case, as numpy arrays: melt blocks on the lattice (inside an STL
cavity where there is one), wall particles (box walls or the sampled mould, with their exposed
outer faces), the inlet's pool, hydrostatic densities; the cavity, vent and spill geometry; and
the checks that an inlet and the outlets sit where melt can flow."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..case import Case
from ..errors import CaseError, ResourceError
from ..kinds import POOL
from . import lattice
from .inflow import InletPlan, buffer_points, plan_inlet
from .resolve import GAMMA, Resolved

OPENING_UNDER_INLET = 3     # cavity_code of the opening's cells in the inlet's stream


@dataclass
class SpillRule:
    """Where the top is open (an STL mould's opening, a box without a top wall), melt leaving
    the domain through the top face, or anywhere above the top of the walls (over the rim), has
    spilled: counted, not an error. Anywhere else it went through a wall: an error."""
    axis: int = -1                  # the axis against gravity (-1: no gravity)
    sign: float = 1.0               # +1 when 'up' is +axis
    wall_top: float = 1e30          # the walls' top along 'up' (plus half a spacing)
    top_face: float = 1e30          # the domain's top face along 'up'
    top_open: bool = False
    rim_spill: bool = False         # an STL opening: melt above it and beside it spilled
    rim_level: float = 1e30         # the opening's level along 'up' (plus half a spacing)
    # the columns (along 'up') over the pouring opening, widened by one cell, on the mould
    # lattice without its 'up' axis: melt beside them has gone over the rim
    rim_columns: np.ndarray | None = None
    rim_origin: tuple = ()          # the lattice origin on the other axes, m


@dataclass
class ParticleLayout:
    """Everything the solver uploads at t = 0, in memory order: melt, walls, then the pool the
    inlet draws from (not yet in play)."""
    x: np.ndarray
    v: np.ndarray
    T: np.ndarray
    material: np.ndarray
    kind: np.ndarray
    rho: np.ndarray
    exposed: np.ndarray
    n_fluid: int
    n_wall: int
    n_pool: int
    cavity_mask: np.ndarray          # lattice cells of the cavity (the whole box without STL)
    cavity_code: np.ndarray          # int8 per cell: 0 not cavity, 1 cavity, 2 its opening,
                                     # 3 the opening under the inlet's stream
    vent_mask: np.ndarray            # cavity cells through which air can leave
    spill: SpillRule
    inlet: InletPlan | None = None
    inlet_material: int = 0

    @property
    def n(self) -> int:
        return self.n_fluid + self.n_wall + self.n_pool


def build_layout(case: Case, res: Resolved, mould_sample=None) -> ParticleLayout:
    lo, hi, dx = case.domain.lower, case.domain.upper, res.dx
    d = case.dim
    mats = case.fluid_materials()
    mat_index = {m: k for k, m in enumerate(mats)}
    seen = set()
    xs, vs, ts, ms = [], [], [], []
    for blk in case.fluid:
        idx = lattice.block_lattice_indices(lo, hi, dx, blk.lower, blk.upper)
        if mould_sample is not None:
            idx = idx[mould_sample.cavity[tuple(idx.T)]]     # the block within the cavity
        keys = [tuple(r) for r in idx]
        keep = np.array([k not in seen for k in keys], dtype=bool) if seen else \
            np.ones(len(keys), dtype=bool)
        seen.update(keys)
        idx = idx[keep]
        xs.append(lattice.lattice_to_points(lo, dx, idx))
        vel = blk.velocity or [0.0] * d
        vs.append(np.tile(np.asarray(vel, float), (len(idx), 1)))
        ts.append(np.full(len(idx), case.block_temperature(blk)))
        ms.append(np.full(len(idx), mat_index[blk.resolved_material(case)]))
    x_f = np.concatenate(xs) if xs else np.zeros((0, d))
    v_f = np.concatenate(vs) if vs else np.zeros((0, d))
    t_f = np.concatenate(ts) if ts else np.zeros(0)
    m_f = np.concatenate(ms) if ms else np.zeros(0, dtype=int)
    n_cav = lattice.domain_cells(lo, hi, dx)
    if mould_sample is not None:
        idx_w = np.argwhere(mould_sample.wall)
        exposed_w = mould_sample.exposed[tuple(idx_w.T)]
    elif case.domain.walls == "box":
        idx_w = lattice.box_wall_indices(lo, hi, dx, res.wall_layers, case.domain.wall_faces)
        exposed_w = lattice.exterior_faces(idx_w, n_cav)
    else:
        idx_w = np.zeros((0, d), dtype=int)
        exposed_w = np.zeros(0, dtype=np.int32)
    x_w = lattice.lattice_to_points(lo, dx, idx_w)
    # the cavity on the lattice: the sampled STL cavity, or the whole domain box
    cavity_mask = (mould_sample.cavity if mould_sample is not None
                   else np.ones(tuple(n_cav), dtype=bool))
    check_outlets(case, cavity_mask, mould_sample, dx, x_w)
    if case.outlet:
        # an outlet cuts its hole: the wall particles inside its box go
        keep = ~in_outlets(case, x_w)
        x_w, idx_w, exposed_w = x_w[keep], idx_w[keep], exposed_w[keep]
    n_fluid, n_wall = len(x_f), len(x_w)
    inlet, inlet_material, n_pool = None, 0, 0
    if case.inlet is not None:
        inl_mat = case.material(case.inlet.material)
        g = float(np.linalg.norm(res.gravity))
        inlet = plan_inlet(case, dx, inl_mat.density, lo, res.wall_layers,
                           int(cavity_mask.sum()) - n_fluid, g)
        inlet_material = mat_index[inl_mat]
        hole = inlet_hole(inlet, cavity_mask, lo, dx, idx_w, res.wall_layers)
        if hole is not None:
            # set in the mould wall and facing the cavity: like an outlet, it cuts its hole
            keep = ~hole
            x_w, idx_w, exposed_w = x_w[keep], idx_w[keep], exposed_w[keep]
            n_wall = len(x_w)
        check_inlet_position(inlet, cavity_mask, mould_sample, lo, dx, idx_w,
                             through_wall=hole is not None)
        n_pool = inlet.pool
    if n_fluid == 0 and inlet is None:
        raise ResourceError("the fluid blocks hold no lattice points: enlarge them or reduce "
                            "sph.spacing.")
    mould = case.mould
    T_in = case.inlet.temperature if case.inlet is not None else None
    wall_T = (mould.temperature if mould is not None and mould.material is not None
              else float(np.mean(t_f)) if len(t_f) else T_in)
    rho_init = hydrostatic_density(case, res, x_f, x_w, mats)
    pool = np.zeros(n_pool)
    x = np.concatenate([x_f, x_w, np.zeros((n_pool, d)) + np.asarray(lo)]).astype(np.float64)
    spill = spill_rule(case, res, x[n_fluid:n_fluid + n_wall], mould_sample)
    code = cavity_mask.astype(np.int8)
    if mould_sample is not None:
        code[mould_sample.opening & cavity_mask] = 2
        if inlet is not None:
            opening = np.argwhere(code == 2)
            under = opening[under_the_stream(inlet, opening, lo, dx)]
            code[tuple(under.T)] = OPENING_UNDER_INLET
    return ParticleLayout(
        x=x,
        v=np.concatenate([v_f, np.zeros_like(x_w), np.zeros((n_pool, d))]).astype(np.float32),
        T=np.concatenate([t_f, np.full(n_wall, wall_T), pool + (T_in or 0.0)]).astype(np.float32),
        material=np.concatenate([m_f, np.full(n_wall, len(mats)),
                                 pool + (inlet_material if n_pool else 0)]).astype(np.int32),
        kind=np.concatenate([np.zeros(n_fluid), np.ones(n_wall), pool + POOL]).astype(np.int32),
        rho=np.concatenate([rho_init, pool + (inl_mat.density if n_pool else 0.0)]),
        exposed=np.concatenate([np.zeros(n_fluid, dtype=np.int32), exposed_w,
                                np.zeros(n_pool, dtype=np.int32)]).astype(np.int32),
        n_fluid=n_fluid, n_wall=n_wall, n_pool=n_pool, cavity_mask=cavity_mask,
        cavity_code=code, vent_mask=vents(case, res, cavity_mask, mould_sample, spill),
        spill=spill, inlet=inlet, inlet_material=inlet_material)


def under_the_stream(plan: InletPlan, cells: np.ndarray, lo, dx) -> np.ndarray:
    """Which of the cavity lattice's cells (index rows) lie in the inlet's stream: downstream of
    its plane and, across it, within 5/4 dx (each axis) of one of its lattice points (the
    stream's own columns and the ring around them, where it splashes as it lands). The
    opening's cells there are the stream's, not a pouring cup's: melt standing in them does not
    make a cup full, and an opening the stream covers entirely has no cup (fill.py)."""
    from scipy.spatial import cKDTree
    if not len(cells):
        return np.zeros(0, dtype=bool)
    d = (cells + 0.5) * dx + np.asarray(lo) - plan.centre
    along = d @ plan.normal
    across = d - along[:, None] * plan.normal
    dist, _ = cKDTree(plan.offsets).query(across, p=np.inf, distance_upper_bound=1.25 * dx)
    return np.isfinite(dist) & (along > -dx)


def inlet_hole(plan: InletPlan, cavity_mask, lo, dx, idx_w, wall_layers: int):
    """The wall particles an inlet set in the mould wall cuts away, or None where it is not set
    in a wall. An inlet is in the wall when (nearly) every one of its points has wall in its
    buffer or within a spacing ahead of its plane, and going on along the normal crosses only
    wall (at most the wall's thickness and the buffer's depth) before it meets the cavity: a gate
    through the die, a side or bottom inlet. Its buffer may then reach outside the mould. An
    inlet above the mould with air between it and the wall pours onto the mould: None, and
    check_inlet_position refuses it."""
    if not len(idx_w):
        return None
    wall_at = {tuple(r): k for k, r in enumerate(idx_w)}
    shape = np.asarray(cavity_mask.shape)
    origin = np.asarray(lo, float)
    cut, touching, through = set(), 0, 0
    steps = int(2 * (2 * plan.layers + wall_layers + 3))
    for p0 in plan.centre + plan.offsets:
        hits, in_wall, reached = [], False, False
        for k in range(steps):
            s = -plan.layers * dx + (k + 0.5) * 0.5 * dx      # along the normal from the plane
            c = np.floor((p0 + s * plan.normal - origin) / dx).astype(int)
            if np.all(c >= 0) and np.all(c < shape) and cavity_mask[tuple(c)]:
                reached = True
                break
            w = wall_at.get(tuple(c))
            if w is not None:
                in_wall |= s <= dx
                hits.append(w)
            elif hits and s > dx:
                break                   # out of the wall into air again: not into the cavity
        touching += in_wall
        if in_wall and reached:
            through += 1
            cut.update(hits)
    if touching < 0.9 * plan.points or through < 0.9 * plan.points:
        return None
    hole = np.zeros(len(idx_w), dtype=bool)
    hole[list(cut)] = True
    return hole


def _opening_pieces(mould_sample, limit: int = 3) -> str:
    """Where the cavity's opening is, piece by piece (it may be several separate bits)."""
    from scipy import ndimage
    labels, n = ndimage.label(mould_sample.opening)
    pieces = []
    for k in range(1, n + 1):
        pts = mould_sample.points(labels == k)
        pieces.append((len(pts), pts.min(axis=0), pts.max(axis=0)))
    pieces.sort(key=lambda p: -p[0])
    text = "; ".join(f"{np.round(a, 4).tolist()} .. {np.round(b, 4).tolist()} m ({c} cells)"
                     for c, a, b in pieces[:limit])
    more = f" and {n - limit} smaller pieces" if n > limit else ""
    return (f"the cavity's opening (its highest layer) is {n} piece{'s' if n > 1 else ''}: "
            f"{text}{more}")


def check_inlet_position(plan: InletPlan, cavity_mask, mould_sample, lo, dx, idx_w,
                         through_wall: bool = False):
    """The inlet's buffer must not overlap walls, and (STL moulds) it must pour into the
    cavity's opening rather than onto the mould, unless it is set in the wall facing the cavity
    (inlet_hole cut its way)."""
    pts = buffer_points(plan, dx)
    shape = np.asarray(cavity_mask.shape)
    idx = np.floor((pts - np.asarray(lo)) / dx).astype(int)
    wall_cells = {tuple(r) for r in idx_w}
    hits = np.array([tuple(r) in wall_cells for r in idx], dtype=bool)
    where = f"inlet at {np.round(plan.centre, 4).tolist()} m, normal {np.round(plan.normal, 3).tolist()}"
    opening = ""
    if mould_sample is not None and mould_sample.opening.any():
        opening = f"; {_opening_pieces(mould_sample)}: put the inlet just above one"
    through = (" An inlet set in the mould wall, facing the cavity, cuts its own hole: its "
               "normal must point into the cavity with only wall between.")
    if hits.any():
        raise CaseError(f"the {where} overlaps the walls: {int(hits.sum())} of its "
                        f"{len(pts)} buffer particles (the {plan.layers} layers behind the "
                        f"inlet plane) fall on wall particles{opening}.{through}")
    if mould_sample is None or through_wall:
        return
    # march each inlet point along the normal: the first solid it meets must be cavity
    cav = cavity_mask
    wall = mould_sample.wall
    lost = 0
    steps = int(np.ceil(np.linalg.norm(shape) * 2))
    for p0 in plan.centre + plan.offsets:
        met = None
        for k in range(steps):
            q = np.floor((p0 + (k + 0.5) * 0.5 * dx * plan.normal - np.asarray(lo)) / dx)
            q = q.astype(int)
            if np.any(q < 0) or np.any(q >= shape):
                break
            if cav[tuple(q)]:
                met = "cavity"
                break
            if wall[tuple(q)]:
                met = "wall"
                break
        lost += met != "cavity"
    if lost > 0.1 * plan.points:
        raise CaseError(f"the {where} is not over the cavity's opening: {lost} of its "
                        f"{plan.points} points pour onto the mould or past it{opening}.{through}")


def in_outlets(case: Case, pts: np.ndarray) -> np.ndarray:
    inside = np.zeros(len(pts), dtype=bool)
    for out in case.outlet:
        inside |= np.all((pts >= np.asarray(out.lower)) & (pts <= np.asarray(out.upper)), axis=1)
    return inside


def check_outlets(case: Case, cavity_mask, mould_sample, dx, x_w):
    """Each outlet must reach the cavity or cut through a wall, else no melt ever gets there."""
    lo = case.domain.lower
    cav_pts = lattice.lattice_to_points(lo, dx, np.argwhere(cavity_mask)) \
        if mould_sample is not None else None
    for k, out in enumerate(case.outlet):
        a, b = np.asarray(out.lower), np.asarray(out.upper)
        walls_in = int(np.all((x_w >= a) & (x_w <= b), axis=1).sum())
        if cav_pts is not None:
            reach = bool(np.all((cav_pts >= a - dx) & (cav_pts <= b + dx), axis=1).any())
        else:
            dlo = np.asarray(case.domain.lower) - dx
            dhi = np.asarray(case.domain.upper) + dx
            reach = bool(np.all((a <= dhi) & (b >= dlo)))
        if not reach and walls_in == 0:
            name = out.name or f"outlet{k}"
            raise CaseError(
                f"outlet[{k}] ('{name}', {a.tolist()} .. {b.tolist()} m) touches neither the "
                f"cavity nor a wall, so no melt can reach it: place the box where the melt "
                f"should leave (across the wall at a vent's or overflow's end), in the same "
                f"metres as the domain (the domain spans "
                f"{np.round(lo, 4).tolist()} .. {np.round(case.domain.upper, 4).tolist()} m).")


def hydrostatic_density(case: Case, res: Resolved, x_f, x_w, mats) -> np.ndarray:
    """Initial densities in hydrostatic equilibrium under each block's own free surface:
    rho = rho_0 (1 + rho_0 |g| depth / B)^(1/gamma), eq. (21) inverted, for the melt and the
    wall particles that line it, so the run does not start with a pressure shock."""
    g = np.asarray(res.gravity, float)
    gmag = float(np.linalg.norm(g))
    c2 = res.sound_speed ** 2
    x_all = np.concatenate([x_f, x_w])
    rho = np.full(len(x_all), mats[0].density)
    gdir = g / gmag if gmag > 0 else np.zeros_like(g)
    assigned = np.zeros(len(x_all), dtype=bool)
    for blk in case.fluid:
        r0 = blk.resolved_material(case).density
        lo = np.asarray(blk.lower) - 1e-9
        hi = np.asarray(blk.upper) + 1e-9
        # points of this block, and the wall points that line it (within the wall thickness)
        pad = (res.wall_layers + 0.5) * res.dx
        in_block = np.all((x_all >= lo) & (x_all <= hi), axis=1)
        # the free surface: half a spacing above the block's highest particle (the block's
        # face for a box; the cavity's top where an STL cavity cuts the block)
        fl = in_block & (np.arange(len(x_all)) < len(x_f))
        top = (float(np.min(x_all[fl] @ gdir)) - 0.5 * res.dx
               if gmag > 0 and fl.any() else 0.0)
        lining = np.all((x_all >= lo - pad) & (x_all <= hi + pad), axis=1)
        lining &= (np.arange(len(x_all)) >= len(x_f)) & ((x_all @ gdir) > top)
        sel = (in_block | lining) & ~assigned
        depth = np.maximum(x_all[sel] @ gdir - top, 0.0)
        p = r0 * gmag * depth
        B = c2 * r0 / GAMMA
        rho[sel] = r0 * (1.0 + p / B) ** (1.0 / GAMMA)      # eq. (21) inverted
        assigned |= sel
    return rho


def spill_rule(case: Case, res: Resolved, x_w: np.ndarray, mould_sample) -> SpillRule:
    g = np.asarray(res.gravity, float)
    rule = SpillRule()
    if not np.any(g != 0):
        return rule
    axis = int(np.argmax(np.abs(g)))
    sign = 1.0 if g[axis] < 0 else -1.0           # 'up' along the axis: against gravity
    rule.axis, rule.sign = axis, sign
    if len(x_w):
        rule.wall_top = float(np.max(sign * x_w[:, axis])) + 0.5 * res.dx
    dom = case.domain
    face = ("-+"[int(sign > 0)]) + "xyz"[axis]
    rule.top_face = float(sign * (np.asarray(dom.upper if sign > 0 else dom.lower)[axis])
                          + 0.5 * res.dx)
    rule.top_open = (mould_sample is not None or dom.walls == "none"
                     or (dom.wall_faces is not None and face not in dom.wall_faces))
    # an STL mould's pouring opening: melt higher than the opening (the cavity's top) and beside
    # its columns (widened by one cell) has gone over the rim and would run down the outside of
    # the mould. (Counting it only above the walls' top and outside the opening's bounding box
    # missed melt thrown over the rim on a slant or at a corner of the box: gravity_plate at full
    # resolution had it land outside its round cup below the rim walls' top and be taken for a
    # leak through the wall.)
    if mould_sample is not None and mould_sample.opening.any() and rule.top_open:
        from scipy import ndimage
        op = mould_sample.points(mould_sample.opening)
        rule.rim_level = float(np.max(sign * op[:, axis])) + 0.5 * res.dx
        columns = mould_sample.opening.any(axis=axis)
        rule.rim_columns = ndimage.binary_dilation(columns, np.ones((3,) * columns.ndim, bool))
        rule.rim_origin = tuple(np.delete(np.asarray(mould_sample.origin, float), axis))
        rule.rim_spill = True
    return rule


def vents(case: Case, res: Resolved, cavity_mask, mould_sample, spill: SpillRule) -> np.ndarray:
    """Cavity lattice cells through which air can leave: the open top (an STL mould's
    opening, the top row of a box without a lid), the cells at each outlet, and with a
    permeable (sand) mould every cell along the mould wall."""
    mask = np.zeros(cavity_mask.shape, dtype=bool)
    if mould_sample is not None:
        mask |= mould_sample.opening
    elif spill.top_open and spill.axis >= 0:
        sl = [slice(None)] * mask.ndim
        sl[spill.axis] = -1 if spill.sign > 0 else 0
        mask[tuple(sl)] = True
    if case.mould_permeable():
        # a sand mould breathes: cavity next to the mould wall is vented (beyond the lattice
        # counts as wall: a box domain's cavity is the whole lattice)
        from scipy import ndimage
        mask |= ndimage.binary_dilation(~cavity_mask,
                                        ndimage.generate_binary_structure(mask.ndim, 1),
                                        border_value=1)
    if case.outlet:
        idx = np.argwhere(cavity_mask)
        pts = lattice.lattice_to_points(case.domain.lower, res.dx, idx)
        pad = 1.5 * res.dx
        for out in case.outlet:
            near = np.all((pts >= np.asarray(out.lower) - pad)
                          & (pts <= np.asarray(out.upper) + pad), axis=1)
            mask[tuple(idx[near].T)] = True
    return mask & cavity_mask
