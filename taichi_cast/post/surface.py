"""The melt as a surface: a triangle mesh reconstructed from the particles with splashsurf
(PyPI `pysplashsurf`, from the group that wrote SPlisHSPlasH), the particles' values interpolated
onto its vertices.

splashsurf maps the particles onto a marching-cubes grid as the colour field
c(x) = sum_j (m / rho_j) W(x - x_j, h), rho_j by SPH summation, and extracts c = iso. Its
parameters come from the run, not from taste:

    particle radius   dx / 2 (a lattice particle holds dx^3, splashsurf's m / rho0 = (2 r)^3)
    smoothing length  the run's h = smoothing_ratio * dx (physics.md eq. 5, support 2h), which
                      splashsurf takes in particle radii: 2 * smoothing_ratio
    cube size         half a spacing: finer than the particles, a few pixels at 1280 x 720
    iso level         the value where a flat face of lattice particles reconstructs half a
                      spacing beyond its last row, i.e. where the particles' own volume ends
                      (`iso_level`: measured on a small lattice slab with these same parameters,
                      once per smoothing ratio; 0.63 at h = 1.3 dx)

so a resting block of melt reconstructs to its own volume (tests: a box and a sphere within 5 %).
The mesh gets a few passes of splashsurf's weighted Laplacian smoothing (Loeschner et al. 2023),
its normals more.
"""
import functools
from dataclasses import dataclass, field

import numpy as np

CUBE_PER_SPACING = 0.5          # marching-cubes cell, in spacings
# weighted Laplacian smoothing passes of the mesh: each shrinks a convex body a little (a box of
# 20^3 particles: 0.998 of its volume unsmoothed, 0.980 after 5 passes, 0.953 after 15), so few;
# the shading's smoothness comes from the normals' own passes, which move nothing
SMOOTHING_ITERS = 5
NORMAL_SMOOTHING_ITERS = 10


@dataclass
class MeltSurface:
    """A triangle mesh (m) with per-vertex normals and values."""
    vertices: np.ndarray                    # (V, 3) float32
    triangles: np.ndarray                   # (T, 3) int32
    normals: np.ndarray                     # (V, 3) float32, outward
    point_data: dict = field(default_factory=dict)   # name -> (V,) or (V, 3) float32
    seconds: float = 0.0                    # reconstruction time

    @property
    def empty(self) -> bool:
        return len(self.triangles) == 0

    def volume(self) -> float:
        """Enclosed volume (m^3) by the divergence theorem (exact for a closed mesh)."""
        if self.empty:
            return 0.0
        v = self.vertices.astype(np.float64)[self.triangles]
        return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)


class SurfaceError(RuntimeError):
    """splashsurf could not reconstruct a surface from these particles."""


ISO_NUDGE = 1e-4    # relative: moves a face by some 1e-4 dx


def _pipeline(points: np.ndarray, dx: float, smoothing_ratio: float, iso: float,
              attributes: dict | None = None, smoothing_iters: int = SMOOTHING_ITERS,
              cube_per_spacing: float = CUBE_PER_SPACING):
    """splashsurf's pipeline. splashsurf 0.14 stops ('marching cubes ... triangle connectivity
    error ... This is a bug') where grid values fall exactly on the iso level, which a lattice
    of particles on a grid aligned with it can do (a 14 x 14 x 12 lattice slab, cubes of one
    spacing, iso 0.6350216: every time); the level nudged by ISO_NUDGE then works, so that is
    tried next, then one global grid instead of its subdomains."""
    tries = ((iso, True), (iso * (1 + ISO_NUDGE), True), (iso * (1 - ISO_NUDGE), False))
    for level, subdomains in tries:
        try:
            return _splashsurf(points, dx, smoothing_ratio, level, attributes, smoothing_iters,
                               subdomains, cube_per_spacing)
        except RuntimeError as err:
            first = str(err).strip().splitlines()
    raise SurfaceError(f"splashsurf found no surface for {len(points)} particles "
                       f"({first[0] if first else 'no message'})")


def _splashsurf(points, dx, smoothing_ratio, iso, attributes, smoothing_iters, subdomains,
                cube_per_spacing=CUBE_PER_SPACING):
    import pysplashsurf
    radius = 0.5 * dx
    return pysplashsurf.reconstruction_pipeline(
        np.ascontiguousarray(points, np.float64),
        attributes_to_interpolate=attributes or {},
        particle_radius=radius, rest_density=1000.0,
        smoothing_length=2.0 * smoothing_ratio,
        cube_size=2.0 * cube_per_spacing,
        iso_surface_threshold=iso,
        mesh_smoothing_iters=smoothing_iters, mesh_smoothing_weights=smoothing_iters > 0,
        normals_smoothing_iters=NORMAL_SMOOTHING_ITERS if smoothing_iters > 0 else None,
        mesh_cleanup=True, compute_normals=True, multi_threading=True,
        subdomain_grid=subdomains, subdomain_grid_auto_disable=True)


def _face_offset(smoothing_ratio: float, iso: float) -> float:
    """Where a flat face of lattice particles (dx = 1, last row at z = -0.5) reconstructs at
    this iso level, minus where the particles' volume ends (z = 0)."""
    n_side, n_deep = 14, 2 * int(np.ceil(2 * smoothing_ratio)) + 2
    g = np.stack(np.meshgrid(np.arange(n_side), np.arange(n_side), np.arange(n_deep),
                             indexing="ij"), -1).reshape(-1, 3).astype(np.float64)
    pts = g + 0.5
    pts[:, 2] -= n_deep                        # last row at z = -0.5, the volume's face at 0
    mesh, _ = _pipeline(pts, 1.0, smoothing_ratio, iso, smoothing_iters=0)
    v = np.asarray(mesh.mesh.vertices)
    centre = 0.5 * n_side
    top = v[(np.abs(v[:, 0] - centre) < 2.5) & (np.abs(v[:, 1] - centre) < 2.5) & (v[:, 2] > -2)]
    if not len(top):
        raise RuntimeError(f"splashsurf found no surface at iso {iso} (smoothing ratio "
                           f"{smoothing_ratio}); the calibration slab is too small")
    return float(np.median(top[:, 2]))


@functools.lru_cache(maxsize=8)
def iso_level(smoothing_ratio: float) -> float:
    """The iso level that puts a flat lattice face where the particles' volume ends, for this
    smoothing ratio (secant iterations on `_face_offset`, which is nearly linear in the iso
    level; a few hundredths of a second each)."""
    a, b = 0.5, 0.7
    fa, fb = _face_offset(smoothing_ratio, a), _face_offset(smoothing_ratio, b)
    for _ in range(6):
        if abs(fb) < 2e-3 or fb == fa:
            break
        a, fa, b = b, fb, b - fb * (b - a) / (fb - fa)
        b = float(np.clip(b, 0.2, 0.95))
        fb = _face_offset(smoothing_ratio, b)
    return round(float(b), 4)


def reconstruct(points: np.ndarray, dx: float, smoothing_ratio: float,
                values: dict | None = None) -> MeltSurface:
    """The surface of the melt particles `points` (N, 3) m, with `values` (name -> (N,) or
    (N, 3)) interpolated onto its vertices by splashsurf's SPH interpolation (normalised:
    a constant stays that constant to 1e-12)."""
    import time
    t0 = time.perf_counter()
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"the surface needs 3D positions, got shape {points.shape}")
    if len(points) < 4:
        return MeltSurface(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32),
                           np.zeros((0, 3), np.float32),
                           {k: np.zeros((0,) + np.shape(v)[1:], np.float32)
                            for k, v in (values or {}).items()})
    attrs = {k: np.ascontiguousarray(v, np.float64) for k, v in (values or {}).items()}
    mesh, _ = _pipeline(points, dx, smoothing_ratio, iso_level(float(smoothing_ratio)), attrs)
    verts = np.asarray(mesh.mesh.vertices, np.float32)
    tris = np.asarray(mesh.mesh.triangles).astype(np.int32)
    data = {k: np.asarray(v, np.float32) for k, v in mesh.point_attributes.items()}
    normals = data.pop("normals", None)
    if normals is None:
        normals = np.zeros_like(verts)
    return MeltSurface(verts, tris, normals.astype(np.float32), data,
                       time.perf_counter() - t0)


# ---------------------------------------------------------------- meshes for other tools
MESH_FORMATS = ("vtk", "obj", "ply")


def melt_values(snap: dict, fill_map: dict | None) -> dict:
    """The per-particle values a melt surface carries: T (C), fs, fill time (s: when melt first
    reached the particle's cell, -1 never) and t_solid (s, -1 not yet)."""
    from .colours import mode_values
    out = {"T": np.asarray(snap["T"], np.float64), "fs": np.asarray(snap["fs"], np.float64)}
    fill = mode_values(snap, "fill", fill_map) if fill_map is not None else None
    out["fill_time"] = (np.asarray(fill, np.float64) if fill is not None
                        else np.full(len(snap["kind"]), -1.0))
    if "t_solid" in snap:
        out["t_solid"] = np.asarray(snap["t_solid"], np.float64)
    return out


def write_mesh(surf: MeltSurface, path, fmt: str = "vtk"):
    """One surface as VTK (legacy 4.2, binary, with every point value: ParaView), PLY (with the
    values as vertex properties: Blender, MeshLab) or OBJ (geometry and normals)."""
    import meshio
    if fmt not in MESH_FORMATS:
        raise ValueError(f"surface format '{fmt}' is unknown: choose one of "
                         f"{', '.join(MESH_FORMATS)}")
    point_data = {} if fmt == "obj" else {k: np.asarray(v) for k, v in surf.point_data.items()}
    if fmt != "obj":
        point_data["normals"] = surf.normals
    mesh = meshio.Mesh(surf.vertices.astype(np.float64), [("triangle", surf.triangles)],
                       point_data=point_data)
    kwargs = {"binary": True} if fmt in ("vtk", "ply") else {}
    # legacy VTK 4.2: what every ParaView reads, and meshio writes a frame with no melt yet in
    # it (an empty mesh) there, where its 5.1 writer fails
    meshio.write(str(path), mesh, file_format={"vtk": "vtk42", "obj": "obj", "ply": "ply"}[fmt],
                 **kwargs)


def _melt_surface(snap: dict, dx: float, ratio: float, fill_map) -> MeltSurface:
    from ..kinds import MELT_KINDS
    melt = np.isin(snap["kind"], MELT_KINDS)
    values = {k: v[melt] for k, v in melt_values(snap, fill_map).items()}
    return reconstruct(np.asarray(snap["x"])[melt], dx, ratio, values)


def export_surfaces(run_dir, fmt: str = "vtk") -> dict:
    """Every frame's melt surface of a 3D run as <run_dir>/surface/melt_NNNNN.<fmt>, and for VTK
    the series surface/melt.pvd (ParaView opens it with the frames' times)."""
    import time
    from .folder import FRAME_PATTERN, RunFolder
    if fmt not in MESH_FORMATS:
        raise ValueError(f"surface format '{fmt}' is unknown: choose one of "
                         f"{', '.join(MESH_FORMATS)}")
    run = RunFolder(run_dir)
    frames = run.frames()
    if not frames:
        raise FileNotFoundError(f"{run.frames_dir} holds no {FRAME_PATTERN}: run the case first")
    first = run.read_frame(frames[0], keys=("x",))
    if first["x"].shape[1] != 3:
        raise ValueError("surface meshes are for 3D runs; a 2D run's melt is the section "
                         "itself (the ParaView series in paraview/ holds it)")
    numbers = run.numbers()
    dx, ratio = numbers.spacing, numbers.smoothing_ratio
    fill_map = run.fill_map()
    out = run.surface_dir
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    written, times, recon = [], [], 0.0
    failed = 0
    for f in frames:
        snap = run.read_frame(f)
        try:
            surf = _melt_surface(snap, dx, ratio, fill_map)
        except SurfaceError:                 # an empty mesh keeps the series on its frames
            failed += 1
            surf = reconstruct(np.zeros((0, 3)), dx, ratio)
        recon += surf.seconds
        path = out / f"melt_{len(written):05d}.{fmt}"
        write_mesh(surf, path, fmt)
        written.append(path)
        times.append(float(snap["t"]))
    series = None
    if fmt == "vtk":
        series = out / "melt.pvd"
        lines = ['<?xml version="1.0"?>',
                 '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
                 "  <Collection>"]
        lines += [f'    <DataSet timestep="{t:.9g}" group="" part="0" file="{p.name}"/>'
                  for p, t in zip(written, times)]
        lines += ["  </Collection>", "</VTKFile>", ""]
        series.write_text("\n".join(lines))
    return {"folder": str(out), "meshes": len(written), "format": fmt, "failed": failed,
            "series": str(series) if series else None,
            "seconds": time.perf_counter() - t0, "reconstruct_s": recon,
            "bytes": sum(p.stat().st_size for p in out.iterdir())}


def casting_surface(run_dir) -> str | None:
    """The final casting's surface of a 3D run, with its solidification time, fill time, T and
    fs as point data: <run_dir>/casting_surface.vtk. None for 2D runs or runs without melt."""
    from .folder import RunFolder
    run = RunFolder(run_dir)
    if not run.has_frames():
        return None
    snap = run.frame(-1)
    if snap["x"].shape[1] != 3:
        return None
    numbers = run.numbers()
    try:
        surf = _melt_surface(snap, numbers.spacing, numbers.smoothing_ratio, run.fill_map())
    except SurfaceError:
        return None
    if surf.empty:
        return None
    write_mesh(surf, run.casting_surface_path, "vtk")
    return str(run.casting_surface_path)
