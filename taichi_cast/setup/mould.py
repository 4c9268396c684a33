"""Moulds from STL: load, check, and sample into cavity and wall particles on the lattice.

Two roles (`[mould] role`):
- "cavity": the STL is the casting itself (part, gating, risers, as foundries export it); the
  cavity is its inside and the mould is generated around it: the lattice points outside the cavity
  within `wall_layers` spacings of it. With `opening = "top"` (default) the cavity's highest
  lattice layer (the pouring cup's mouth, or the top of an open feeder) is left without a wall
  above it, so melt can enter.
- "mould": the STL is the mould body with the cavity inside; the cavity is the empty region
  connected to `seed` inside the mesh's bounding box (it may reach the top face there: that is the
  opening), and the walls are the mould material within `wall_layers` of the cavity.
Both work in 2D through `section`: the plane normal to an axis at an offset; the 2D coordinates are
the two other axes in their order (gravity along the last).

Sampling is a scan conversion of the triangles onto the particle lattice, the approach measured
in shared/stack-notes.md: for every lattice column along one axis, the crossings of the column with
the triangles, signed by the triangle's orientation, summed along the column (a winding number)
give inside/outside for every point at once. The lattice is offset by irrational fractions of dx so
no face passes exactly through a lattice point and no column runs exactly along an edge. Wall
layers come from a Euclidean distance transform (scipy.ndimage), the cavity of a mould body from a
connected-component label. A sample is cached (keyed by the STL's content hash and every sampling
parameter) in $TAICHI_CAST_CACHE or ~/.cache/taichi_cast/moulds.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import CaseError, require_file
from .lattice import exposed_faces

UNITS = {"m": 1.0, "mm": 1e-3, "in": 0.0254}
AXES = "xyz"
# lattice offset in units of dx: fractions of irrational numbers, so faces of CAD models (vertices
# on round numbers) never contain a lattice point and columns never run along an edge
LATTICE_OFFSET = np.array([math.sqrt(2) - 1.0, math.sqrt(3) - 1.5, math.pi - 3.0]) * 0.1
MAX_EXTENT_M = 100.0
CACHE_VERSION = 1


class MouldError(CaseError):
    """An STL that cannot be used as given (exit code 2 like every case error)."""


@dataclass
class MeshReport:
    path: str
    faces: int
    bbox_m: list
    volume_m3: float
    watertight: bool
    winding_consistent: bool
    warnings: list = field(default_factory=list)


@dataclass
class SampledMould:
    """The mould on the particle lattice: point k sits at origin + (k + 1/2) dx."""
    dim: int
    dx: float
    origin: np.ndarray            # (dim,) m
    cavity: np.ndarray            # bool, lattice shape
    wall: np.ndarray              # bool, lattice shape
    opening: np.ndarray           # bool, the cavity points at the open top (inlet region)
    exposed: np.ndarray           # int8, per lattice point: faces on the mould's outer surface
    report: MeshReport
    seconds: float = 0.0
    cached: bool = False

    @property
    def shape(self):
        return self.cavity.shape

    @property
    def upper(self) -> np.ndarray:
        return self.origin + np.asarray(self.shape) * self.dx

    def points(self, mask: np.ndarray) -> np.ndarray:
        idx = np.argwhere(mask)
        return self.origin + (idx + 0.5) * self.dx

    @property
    def cavity_volume(self) -> float:
        return float(self.cavity.sum()) * self.dx ** self.dim

    def facts(self) -> dict:
        opening = self.points(self.opening)
        return {
            "bbox_m": self.report.bbox_m, "volume_m3": self.report.volume_m3,
            "watertight": self.report.watertight, "faces": self.report.faces,
            "cavity_volume_m3": self.cavity_volume,
            "cavity_particles": int(self.cavity.sum()), "wall_particles": int(self.wall.sum()),
            "lattice_shape": list(self.shape), "spacing_m": self.dx,
            "opening_bbox_m": ([opening.min(axis=0).tolist(), opening.max(axis=0).tolist()]
                               if len(opening) else None),
            "seconds": self.seconds, "cached": self.cached, "warnings": self.report.warnings,
        }


# ------------------------------------------------------------------ loading and checks
def load_mesh(path, units="m", scale=1.0, rotate=(0.0, 0.0, 0.0), translate=(0.0, 0.0, 0.0),
              repair=False, spacing=None):
    """The STL as a trimesh in metres, checked; returns (mesh, report)."""
    import trimesh

    p = Path(path)
    # a path from the command line is relative to the current folder (a case's own are resolved
    # against the case file before they come here)
    where = "" if p.is_absolute() else f" (a relative path is read from {Path.cwd()})"
    require_file(p, f"STL '{p}'", f"give the path of the STL file inside it{where}",
                 f"give the path of an STL file{where}", MouldError)
    if p.stat().st_size == 0:
        raise MouldError(f"mould STL '{p}' is empty (0 bytes): export the part again from CAD.")
    try:
        mesh = trimesh.load(str(p), file_type="stl", force="mesh", process=True)
    except Exception as err:  # trimesh raises many kinds for unreadable files
        raise MouldError(f"mould STL '{p}' could not be read as STL ({type(err).__name__}: {err}). "
                         f"Is it an STL file? Export it as ASCII or binary STL.") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise MouldError(f"mould STL '{p}' holds no triangles: it is empty or not an STL file.")
    warnings = []
    degenerate = ~mesh.nondegenerate_faces()
    if degenerate.any():
        mesh.update_faces(~degenerate)
        mesh.remove_unreferenced_vertices()
        warnings.append(f"removed {int(degenerate.sum())} degenerate (zero-area) faces")
    if not mesh.is_watertight:
        edges = trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1)
        open_edges = mesh.edges_sorted[edges]
        where = mesh.vertices[open_edges.ravel()]
        msg = (f"mould STL '{p}' is not watertight: {len(open_edges)} open edges (holes), around "
               f"{np.round(where.min(axis=0), 4).tolist()} .. {np.round(where.max(axis=0), 4).tolist()} "
               f"(file units)")
        if not repair:
            raise MouldError(msg + ". Close the holes in CAD, or set mould.repair = true to let "
                                   "trimesh fill them.")
        trimesh.repair.fill_holes(mesh)
        trimesh.repair.fix_normals(mesh)
        if not mesh.is_watertight:
            raise MouldError(msg + "; mould.repair could not close them: repair the mesh in CAD.")
        warnings.append(msg + "; repaired (mould.repair = true)")
    if not mesh.is_winding_consistent:
        trimesh.repair.fix_winding(mesh)
        warnings.append("inconsistent triangle winding fixed")
    if mesh.volume < 0:
        mesh.invert()
        warnings.append("normals pointed inwards (negative volume): inverted")
    factor = UNITS[units] * float(scale)
    mesh.apply_scale(factor)
    rx, ry, rz = (math.radians(a) for a in rotate)
    for angle, axis in ((rx, [1, 0, 0]), (ry, [0, 1, 0]), (rz, [0, 0, 1])):
        if angle:
            mesh.apply_transform(trimesh.transformations.rotation_matrix(angle, axis))
    mesh.apply_translation(np.asarray(translate, float))
    ext = mesh.extents
    if ext.max() > MAX_EXTENT_M:
        raise MouldError(
            f"mould STL '{p}' is {ext.max():.4g} m across with units = '{units}': far too large "
            f"for a casting. The file is most likely in other units: set mould.units "
            f"('mm' for most CAD exports).")
    if spacing is not None and ext.min() < 3 * spacing:
        raise MouldError(
            f"mould STL '{p}' is only {ext.min():.3g} m thick on its thinnest axis with units = "
            f"'{units}', less than 3 x sph.spacing ({spacing} m): either the units are wrong "
            f"(mould.units) or the spacing is too coarse for the part.")
    report = MeshReport(path=str(p), faces=len(mesh.faces), bbox_m=mesh.bounds.tolist(),
                        volume_m3=float(mesh.volume), watertight=bool(mesh.is_watertight),
                        winding_consistent=bool(mesh.is_winding_consistent), warnings=warnings)
    return mesh, report


# ------------------------------------------------------------------ scan conversion
def _ray_axes(ray: int):
    """In-plane axes (a, b) such that (a, b, ray) is a cyclic (right-handed) triple."""
    return (ray + 1) % 3, (ray + 2) % 3


def inside_mask(vertices: np.ndarray, faces: np.ndarray, origin, shape, dx: float,
                ray: int = 2) -> np.ndarray:
    """Lattice points (origin + (k + 1/2) dx, 3D shape) inside a closed, outward-oriented
    triangle mesh, by signed crossings along columns parallel to axis `ray`."""
    origin = np.asarray(origin, float)
    shape = tuple(int(s) for s in shape)
    a, b = _ray_axes(ray)
    tri = vertices[faces]                                     # (F, 3, 3)
    # index-space coordinates: lattice point k is at u = k
    u = (tri - origin) / dx - 0.5
    ua, ub, ur = u[:, :, a], u[:, :, b], u[:, :, ray]
    # twice the signed area in the (a, b) plane: its sign is the sign of the normal's ray component
    d = ((ua[:, 1] - ua[:, 0]) * (ub[:, 2] - ub[:, 0])
         - (ub[:, 1] - ub[:, 0]) * (ua[:, 2] - ua[:, 0]))
    keep = np.abs(d) > 1e-14
    i0 = np.maximum(np.ceil(ua.min(axis=1)), 0).astype(np.int64)
    i1 = np.minimum(np.floor(ua.max(axis=1)), shape[a] - 1).astype(np.int64)
    j0 = np.maximum(np.ceil(ub.min(axis=1)), 0).astype(np.int64)
    j1 = np.minimum(np.floor(ub.max(axis=1)), shape[b] - 1).astype(np.int64)
    na = np.where(keep, np.maximum(i1 - i0 + 1, 0), 0)
    nb = np.where(keep, np.maximum(j1 - j0 + 1, 0), 0)
    counts = na * nb
    delta = np.zeros((shape[a], shape[b], shape[ray] + 1), dtype=np.int32)
    chunk = 4_000_000
    starts = np.concatenate([[0], np.cumsum(counts)])
    t_begin = 0
    while t_begin < len(counts):
        # a block of triangles with at most `chunk` candidate columns (memory stays bounded)
        t_end = int(np.searchsorted(starts, starts[t_begin] + chunk, side="right"))
        t_end = max(t_end - 1, t_begin + 1)
        sel = np.arange(t_begin, t_end)
        c = counts[sel]
        if c.sum() > 0:
            t = np.repeat(sel, c)
            local = np.arange(int(c.sum())) - np.repeat(np.cumsum(c) - c, c)
            ci = i0[t] + local % na[t]
            cj = j0[t] + local // na[t]
            pa, pb = ci.astype(float), cj.astype(float)
            # edge functions of the point against the three edges (barycentric numerators)
            e0 = (ua[t, 2] - ua[t, 1]) * (pb - ub[t, 1]) - (ub[t, 2] - ub[t, 1]) * (pa - ua[t, 1])
            e1 = (ua[t, 0] - ua[t, 2]) * (pb - ub[t, 2]) - (ub[t, 0] - ub[t, 2]) * (pa - ua[t, 2])
            e2 = (ua[t, 1] - ua[t, 0]) * (pb - ub[t, 0]) - (ub[t, 1] - ub[t, 0]) * (pa - ua[t, 0])
            dt = d[t]
            hit = np.where(dt > 0, (e0 >= 0) & (e1 >= 0) & (e2 >= 0),
                           (e0 <= 0) & (e1 <= 0) & (e2 <= 0))
            t, ci, cj = t[hit], ci[hit], cj[hit]
            lam = np.stack([e0[hit], e1[hit], e2[hit]], axis=1) / dt[hit][:, None]
            r_hit = np.sum(lam * ur[t], axis=1)
            # first lattice index beyond the crossing; entering (normal against the ray) adds 1
            k = np.clip(np.floor(r_hit).astype(np.int64) + 1, 0, shape[ray])
            sign = np.where(d[t] > 0, -1, 1).astype(np.int32)
            np.add.at(delta, (ci, cj, k), sign)
        t_begin = t_end
    winding = np.cumsum(delta, axis=2)[:, :, : shape[ray]]
    inside = winding > 0
    # back from (a, b, ray) order to (x, y, z)
    order = np.argsort([a, b, ray])
    return np.transpose(inside, order)


# ------------------------------------------------------------------ sampling
def _distance_to(mask: np.ndarray) -> np.ndarray:
    """Euclidean distance (in spacings) from every lattice point to the nearest point of mask."""
    from scipy import ndimage
    return ndimage.distance_transform_edt(~mask)


def sample(mould, case_dir: Path, dim: int, dx: float, layers: int, use_cache: bool = True,
           log=None) -> SampledMould:
    """Sample the case's STL mould (a `case.Mould` with `stl`) onto the lattice of spacing dx with
    `layers` wall layers."""
    path = (case_dir / mould.stl) if not Path(mould.stl).is_absolute() else Path(mould.stl)
    shown = f"mould.stl = '{mould.stl}'" + ("" if str(path) == mould.stl else f" ({path})")
    require_file(path, shown,
                 "give the path of the STL file inside it, relative to the case file",
                 "give the path of an STL file, relative to the case file", MouldError)
    data = path.read_bytes()
    params = {"v": CACHE_VERSION, "dim": dim, "dx": dx, "units": mould.units,
              "scale": mould.scale, "rotate": list(mould.rotate), "translate": list(mould.translate),
              "role": mould.role, "layers": layers, "seed": mould.seed, "opening": mould.opening,
              "section": mould.section.model_dump() if mould.section else None,
              "repair": mould.repair}
    key = hashlib.sha256(data + json.dumps(params, sort_keys=True).encode()).hexdigest()[:24]
    cache_file = cache_dir() / f"{key}.npz"
    if use_cache and cache_file.is_file():
        try:
            s = _load_cached(cache_file)
            if log:
                log(f"mould: {path.name} sampled before, read from the cache ({cache_file}; "
                    f"--no-cache samples it again)")
            return s
        except Exception:  # a damaged cache entry is sampled again
            pass
    t0 = time.perf_counter()
    mesh, report = load_mesh(path, mould.units, mould.scale, mould.rotate, mould.translate,
                             mould.repair, spacing=dx)
    lo, hi = mesh.bounds
    if mould.role == "cavity":
        # room for the wall layers generated around the casting
        margin = (layers + 1) * dx
        origin3 = lo - margin + LATTICE_OFFSET * dx
        shape3 = np.ceil((hi + margin - origin3) / dx).astype(int)
    else:
        # the mould body's own box, so the exterior around a box-shaped flask is not empty space
        origin3 = lo + LATTICE_OFFSET * dx
        shape3 = np.maximum(np.floor((hi - origin3) / dx).astype(int), 1)
    if dim == 2:
        if mould.section is None:
            raise MouldError("a 2D case with an STL mould needs mould.section (the plane to cut, "
                             "e.g. section = {normal = \"y\", offset = 0.0}).")
        n = AXES.index(mould.section.normal)
        off = float(mould.section.offset)
        if not lo[n] < off < hi[n]:
            raise MouldError(f"mould.section.offset = {off} m misses the part, which spans "
                             f"{lo[n]:.4g} .. {hi[n]:.4g} m along {mould.section.normal}.")
        origin3[n] = off - 0.5 * dx
        shape3[n] = 1
        in_plane = [k for k in range(3) if k != n]
        ray = in_plane[-1]
    else:
        ray = 2
    n_points = int(np.prod(shape3))
    if n_points > 400_000_000:
        raise MouldError(f"sampling {path.name} at spacing {dx} m needs a lattice of "
                         f"{n_points:.3g} points: raise sph.spacing.")
    solid = inside_mask(mesh.vertices, mesh.faces, origin3, shape3, dx, ray=ray)
    if dim == 2:
        solid = solid.squeeze(axis=n)
        origin = origin3[in_plane]
    else:
        origin = origin3
    cavity, wall, opening = _roles(mould, solid, origin, dx, layers, path)
    exposed = exposed_faces(wall, wall | cavity)
    s = SampledMould(dim=dim, dx=dx, origin=origin, cavity=cavity, wall=wall, opening=opening,
                     exposed=exposed, report=report, seconds=time.perf_counter() - t0)
    if use_cache:
        _save_cached(cache_file, s)
    return s


def _roles(mould, solid, origin, dx, layers, path):
    vertical = solid.ndim - 1
    if mould.role == "cavity":
        cavity = solid
        if not cavity.any():
            raise MouldError(f"{path.name}: no lattice point falls inside the part at spacing "
                             f"{dx} m: the part is thinner than the spacing (or the section "
                             f"misses it). Reduce sph.spacing.")
        wall = ~cavity & (_distance_to(cavity) <= layers + 1e-9)
        opening = np.zeros_like(cavity)
        if mould.opening == "top":
            top = np.max(np.nonzero(cavity.any(axis=tuple(range(vertical))))[0])
            opening_cols = np.take(cavity, top, axis=vertical)
            sl = [slice(None)] * cavity.ndim
            sl[vertical] = top
            opening[tuple(sl)] = opening_cols
            # no wall above the mouth: the melt comes in from there
            above = np.zeros_like(cavity)
            sl[vertical] = slice(top + 1, None)
            above[tuple(sl)] = np.expand_dims(opening_cols, vertical)
            wall &= ~above
        return cavity, wall, opening
    # role = "mould": the cavity is the empty region around the seed
    from scipy import ndimage
    empty = ~solid
    if mould.seed is None:
        raise MouldError("mould.role = 'mould' needs mould.seed: a point (x, y, z in m, after "
                         "units and transform) inside the cavity.")
    seed = np.asarray(mould.seed, float)
    if solid.ndim == 2:
        seed = np.delete(seed, AXES.index(mould.section.normal))
    idx = np.floor((seed - origin) / dx).astype(int)
    if np.any(idx < 0) or np.any(idx >= solid.shape):
        raise MouldError(f"mould.seed {mould.seed} lies outside the mould body: give a point "
                         f"inside the cavity (m, after units and transform).")
    if solid[tuple(idx)]:
        raise MouldError(f"mould.seed {mould.seed} lies in the mould material, not in the "
                         f"cavity: move it into the empty space inside the mould.")
    labels, _ = ndimage.label(empty)
    cavity = labels == labels[tuple(idx)]
    for axis in range(solid.ndim):
        for end in (0, -1):
            if axis == vertical and end == -1:
                continue                   # reaching the top face is the opening
            if np.take(cavity, end, axis=axis).any():
                face = f"{'-+'[end == -1]}axis {axis}"
                raise MouldError(
                    f"{path.name}: the empty region around mould.seed reaches the side of the "
                    f"mould body ({face} face of its bounding box): the cavity is not enclosed. "
                    f"Close the mould, give a seed in the right cavity, or use role = 'cavity' "
                    f"with an STL of the casting.")
    opening = np.zeros_like(cavity)
    sl = [slice(None)] * cavity.ndim
    sl[vertical] = -1
    opening[tuple(sl)] = np.take(cavity, -1, axis=vertical)
    wall = solid & (_distance_to(cavity) <= layers + 1e-9)
    return cavity, wall, opening


# ------------------------------------------------------------------ cache
def cache_dir() -> Path:
    root = os.environ.get("TAICHI_CAST_CACHE")
    d = Path(root) if root else Path.home() / ".cache" / "taichi_cast" / "moulds"
    d.mkdir(parents=True, exist_ok=True)
    return d


def _save_cached(path: Path, s: SampledMould):
    # a name of this process's own: two runs sampling the same mould at once (a sweep, parallel
    # tests) must not rename each other's half-written file
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
    np.savez_compressed(tmp, dim=s.dim, dx=s.dx, origin=s.origin, cavity=s.cavity, wall=s.wall,
                        opening=s.opening, exposed=s.exposed, seconds=s.seconds,
                        report=json.dumps(s.report.__dict__))
    os.replace(tmp, path)


def _load_cached(path: Path) -> SampledMould:
    with np.load(path, allow_pickle=False) as f:     # a cache file never runs code
        rep = MeshReport(**json.loads(str(f["report"])))
        return SampledMould(dim=int(f["dim"]), dx=float(f["dx"]), origin=f["origin"],
                            cavity=f["cavity"], wall=f["wall"], opening=f["opening"],
                            exposed=f["exposed"], report=rep, seconds=float(f["seconds"]),
                            cached=True)


# ------------------------------------------------------------------ preview
def preview(s: SampledMould, path, title: str = ""):
    """A picture of the sampled lattice: sections through the cavity's centre (3D: the three
    axis planes, plus the cavity seen from above), cavity blue, mould grey, opening red."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    label = np.zeros(s.shape, dtype=np.int8)
    label[s.wall] = 1
    label[s.cavity] = 2
    label[s.opening] = 3
    cmap = ListedColormap(["white", "0.6", "tab:blue", "tab:red"])
    centre = np.round(np.argwhere(s.cavity).mean(axis=0)).astype(int) if s.cavity.any() else \
        np.array(s.shape) // 2
    lo, dx = s.origin, s.dx
    if s.dim == 2:
        panels = [("section", label, (0, 1))]
    else:
        panels = [(f"z = {(lo[2] + (centre[2] + 0.5) * dx) * 1e3:.1f} mm",
                   label[:, :, centre[2]], (0, 1)),
                  (f"y = {(lo[1] + (centre[1] + 0.5) * dx) * 1e3:.1f} mm",
                   label[:, centre[1], :], (0, 2)),
                  (f"x = {(lo[0] + (centre[0] + 0.5) * dx) * 1e3:.1f} mm",
                   label[centre[0], :, :], (1, 2))]
    n = len(panels) + (1 if s.dim == 3 else 0)
    fig, axes = plt.subplots(1, n, figsize=(4.6 * n, 4.4), squeeze=False)
    names = "xyz"
    for ax, (name, img, (a, b)) in zip(axes[0], panels):
        ext = [lo[a] * 1e3, (lo[a] + img.shape[0] * dx) * 1e3,
               lo[b] * 1e3, (lo[b] + img.shape[1] * dx) * 1e3]
        ax.imshow(img.T, origin="lower", extent=ext, cmap=cmap, vmin=0, vmax=3,
                  interpolation="nearest")
        ax.set(title=name, xlabel=f"{names[a]} (mm)", ylabel=f"{names[b]} (mm)")
    if s.dim == 3:
        ax = axes[0][-1]
        depth = s.cavity.sum(axis=2) * dx * 1e3
        ext = [lo[0] * 1e3, (lo[0] + s.shape[0] * dx) * 1e3, lo[1] * 1e3,
               (lo[1] + s.shape[1] * dx) * 1e3]
        im = ax.imshow(np.where(depth > 0, depth, np.nan).T, origin="lower", extent=ext,
                       cmap="viridis")
        fig.colorbar(im, ax=ax, label="cavity depth (mm)", shrink=0.8)
        ax.set(title="cavity seen from above", xlabel="x (mm)", ylabel="y (mm)")
    f = s.facts()
    fig.suptitle(f"{title}  cavity {f['cavity_particles']:,} particles "
                 f"({f['cavity_volume_m3'] * 1e6:.4g} cm³), mould {f['wall_particles']:,}, "
                 f"dx = {s.dx * 1e3:.3g} mm   (blue cavity, grey mould, red opening)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
