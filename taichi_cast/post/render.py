"""Headless renderer in Taichi kernels: pictures and videos of a run on a machine with no display
and no GPU. It draws three kinds of primitive into one depth buffer:

    spheres     the particles (the mould, and the melt in the particle style)
    flat discs  the plane's cut through particles' spheres: the mould's cut face at a
                section (a clean flat surface, each pixel coloured by the nearest particle)
                and, in 2D, the melt as one filled region
    triangles   the melt's reconstructed surface (post/surface.py), per-vertex colours and
                normals interpolated perspective-correctly

A frame is a handful of kernels:

    clear   every pixel's key to "empty"
    splat   project each particle through the camera (pinhole, or orthographic for 2D cases) and,
            for every pixel inside its projected disc, the depth of the sphere's front surface
            there (or of the plane, for a flat disc); the nearest wins through one 64-bit
            atomic_min of (depth bits << 32 | index): positive f32 depths order like their bit
            patterns, so no lock and no second pass
    raster  the same for each triangle, over the pixels of its screen bounding box (edge
            functions), with index = particle capacity + triangle
    shade   the winning primitive's colour times a Lambert term (the exact ray-sphere normal; the
            interpolated vertex normal plus a small highlight for the metal; the plane for a
            disc), background where nothing landed

Colours are computed on the host from the snapshot (numpy: a colour map lookup per particle or
vertex), so the renderer knows nothing about the simulation: it takes points, colours, radii and
meshes. The simulation never imports this module; `render_run` reads saved snapshots.
"""

import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

from .. import runtime
from ..kinds import MELT_KINDS, WALL

EMPTY = np.uint64(0xFFFFFFFFFFFFFFFF)
MAX_RADIUS_PX = 48            # a particle covers at most (2 x 48 + 1)^2 pixels: bounds the cost
BACKGROUND = (0.12, 0.13, 0.15)


@dataclass
class Camera:
    eye: tuple
    target: tuple
    up: tuple = (0.0, 0.0, 1.0)
    fov_deg: float = 35.0
    ortho_height: float | None = None     # metres visible vertically; None = perspective

    def basis(self):
        eye = np.asarray(self.eye, float)
        f = np.asarray(self.target, float) - eye
        f /= np.linalg.norm(f)
        r = np.cross(f, np.asarray(self.up, float))
        if np.linalg.norm(r) < 1e-9:                       # looking along up: pick another
            r = np.cross(f, np.array([0.0, 1.0, 0.0]))
        r /= np.linalg.norm(r)
        u = np.cross(r, f)
        return eye, r, u, f


PRESETS = ("iso", "front", "side", "top")


def lift(points: np.ndarray) -> np.ndarray:
    """2D positions (x, z) into 3D (x, 0, z): 2D cases are drawn in the x-z plane."""
    points = np.asarray(points, np.float32)
    if points.shape[1] == 3:
        return points
    out = np.zeros((len(points), 3), np.float32)
    out[:, 0] = points[:, 0]
    out[:, 2] = points[:, 1]
    return out


def camera_preset(name: str, lower, upper, aspect: float, dim: int = 3) -> Camera:
    """A camera that frames the box [lower, upper]: 'iso', 'front' (looking along +y), 'side'
    (along -x) or 'top' (down -z). 2D cases get an orthographic front view."""
    lo, hi = lift(np.asarray([lower]))[0].astype(float), lift(np.asarray([upper]))[0].astype(float)
    if name not in PRESETS:
        raise ValueError(f"camera '{name}' is unknown: choose one of {', '.join(PRESETS)}")
    centre = 0.5 * (lo + hi)
    size = hi - lo
    if dim == 2:
        # the whole box with a 5 % margin, whichever of width or height limits
        height = 1.1 * max(size[2], size[0] / aspect)
        return Camera(eye=tuple(centre - np.array([0, 1.0, 0])), target=tuple(centre),
                      ortho_height=float(height))
    radius = 0.5 * float(np.linalg.norm(size))
    fov = 35.0
    dist = radius / math.sin(math.radians(fov) / 2) * 1.05
    direction = {"iso": np.array([1.0, -1.3, 0.9]), "front": np.array([0.0, -1.0, 0.0]),
                 "side": np.array([1.0, 0.0, 0.0]), "top": np.array([0.0, 0.0, 1.0])}[name]
    direction = direction / np.linalg.norm(direction)
    up = (0.0, 1.0, 0.0) if name == "top" else (0.0, 0.0, 1.0)
    return Camera(eye=tuple(centre + dist * direction), target=tuple(centre), up=up, fov_deg=fov)


MAX_TRIANGLE_PX = 256         # a triangle's screen box beyond this per side is not drawn (the
                              # camera inside the melt): bounds the cost like MAX_RADIUS_PX
SECTION_DEPTH_BIAS = 0.01     # flat discs: depth + this x in-plane distance, so the nearest
                              # particle's disc wins each pixel of a cut face (a Voronoi mosaic,
                              # not the lowest index); 1 % of a spacing at most, never seen
FLAT_SHADE = 0.92             # the cut face is lit evenly: a section, not a shape


@ti.data_oriented
class Renderer:
    """Renders up to `capacity` particles (spheres or flat discs) and any number of triangles into
    a width x height RGB image (uint8)."""

    def __init__(self, width: int, height: int, capacity: int, arch: str = "cpu"):
        if width < 16 or height < 16 or width % 2 or height % 2:
            raise ValueError(f"image size {width} x {height}: give even sizes of at least 16 "
                             f"(video encoders need even sizes)")
        runtime.init(arch)
        self.width, self.height, self.capacity = int(width), int(height), int(capacity)
        self.pos = ti.Vector.field(3, ti.f32, shape=capacity)
        self.col = ti.Vector.field(3, ti.f32, shape=capacity)
        self.rad = ti.field(ti.f32, shape=capacity)
        self.flat = ti.field(ti.i32, shape=capacity)                # 1: a disc in the plane
        self.screen = ti.Vector.field(4, ti.f32, shape=capacity)   # sx, sy, r_px, depth
        self.key = ti.field(ti.u64, shape=(width, height))
        self.img = ti.Vector.field(3, ti.f32, shape=(width, height))
        self.last_timings = {}

    @ti.kernel
    def _clear(self):
        for px, py in self.key:
            self.key[px, py] = ti.u64(0xFFFFFFFFFFFFFFFF)

    @ti.func
    def _pixel_ray(self, px, py, eye, r, u, f, focal, ortho: ti.i32):
        """Origin and direction (world) of the ray through a pixel's centre."""
        cx = (px + 0.5 - 0.5 * self.width) / focal
        cy = -(py + 0.5 - 0.5 * self.height) / focal
        origin = eye
        direction = f
        if ortho == 1:
            origin = eye + cx * r + cy * u
        else:
            direction = cx * r + cy * u + f
        return origin, direction

    @ti.kernel
    def _splat(self, n: ti.i32, eye: ti.types.vector(3, ti.f32), r: ti.types.vector(3, ti.f32),
               u: ti.types.vector(3, ti.f32), f: ti.types.vector(3, ti.f32), focal: ti.f32,
               ortho: ti.i32, plane_p: ti.types.vector(3, ti.f32),
               plane_n: ti.types.vector(3, ti.f32)):
        W, H = self.width, self.height
        for i in range(n):
            centre = self.pos[i]
            flat = self.flat[i]
            c = centre
            if flat == 1:                       # the particle's foot on the plane
                c = centre - (centre - plane_p).dot(plane_n) * plane_n
            d = c - eye
            x, y, z = d.dot(r), d.dot(u), d.dot(f)
            rad = self.rad[i]
            self.screen[i] = ti.Vector([0.0, 0.0, -1.0, 0.0])
            if z > rad or ortho == 1:
                scale = focal
                if ortho == 0:
                    scale = focal / z
                sx = 0.5 * W + scale * x
                sy = 0.5 * H - scale * y
                # a disc seen obliquely still fits the circle of its radius
                rpx = ti.min(scale * rad, MAX_RADIUS_PX)
                self.screen[i] = ti.Vector([sx, sy, rpx, z])
                x0 = ti.max(0, ti.cast(ti.floor(sx - rpx), ti.i32))
                x1 = ti.min(W - 1, ti.cast(ti.ceil(sx + rpx), ti.i32))
                y0 = ti.max(0, ti.cast(ti.floor(sy - rpx), ti.i32))
                y1 = ti.min(H - 1, ti.cast(ti.ceil(sy + rpx), ti.i32))
                for px in range(x0, x1 + 1):
                    for py in range(y0, y1 + 1):
                        depth = -1.0
                        if flat == 1:
                            o, dr = self._pixel_ray(px, py, eye, r, u, f, focal, ortho)
                            den = dr.dot(plane_n)
                            if ti.abs(den) > 1e-12:
                                hit = o + (plane_p - o).dot(plane_n) / den * dr
                                # the plane cuts the particle's sphere in a disc: the face is
                                # the plane's cut through the union of the spheres
                                off = (hit - centre).norm()
                                if off < rad:
                                    depth = ti.max((hit - eye).dot(f), 0.0) + 1.0 \
                                        + SECTION_DEPTH_BIAS * off
                        else:
                            ox = (px + 0.5 - sx) / ti.max(rpx, 1e-6)
                            oy = (py + 0.5 - sy) / ti.max(rpx, 1e-6)
                            q = ox * ox + oy * oy
                            if q < 1.0 or (rpx < 0.75 and px == ti.cast(sx, ti.i32)
                                           and py == ti.cast(sy, ti.i32)):
                                # depth of the sphere's front surface at this pixel, kept > 0
                                depth = ti.max(z - rad * ti.sqrt(ti.max(1.0 - q, 0.0)), 0.0) \
                                    + 1.0
                        if depth > 0.0:
                            bits = ti.cast(ti.bit_cast(depth, ti.u32), ti.u64)
                            ti.atomic_min(self.key[px, py], (bits << 32) | ti.cast(i, ti.u64))

    @ti.kernel
    def _project(self, nv: ti.i32, verts: ti.types.ndarray(dtype=ti.f32, ndim=2),
                 vscreen: ti.types.ndarray(dtype=ti.f32, ndim=2),
                 eye: ti.types.vector(3, ti.f32), r: ti.types.vector(3, ti.f32),
                 u: ti.types.vector(3, ti.f32), f: ti.types.vector(3, ti.f32), focal: ti.f32,
                 ortho: ti.i32):
        for k in range(nv):
            d = ti.Vector([verts[k, 0], verts[k, 1], verts[k, 2]]) - eye
            x, y, z = d.dot(r), d.dot(u), d.dot(f)
            scale = focal
            if ortho == 0:
                scale = focal / ti.max(z, 1e-9)
            vscreen[k, 0] = 0.5 * self.width + scale * x
            vscreen[k, 1] = 0.5 * self.height - scale * y
            vscreen[k, 2] = z

    @ti.func
    def _barycentric(self, tris: ti.template(), vscreen: ti.template(), t, px, py,
                     ortho: ti.i32):
        """Screen-space weights of the pixel centre in triangle t (any < 0: outside), its depth
        and the perspective-correct weights for interpolating vertex values."""
        a, b, c = tris[t, 0], tris[t, 1], tris[t, 2]
        ax, ay, az = vscreen[a, 0], vscreen[a, 1], vscreen[a, 2]
        bx, by, bz = vscreen[b, 0], vscreen[b, 1], vscreen[b, 2]
        cx, cy, cz = vscreen[c, 0], vscreen[c, 1], vscreen[c, 2]
        area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        qx, qy = px + 0.5, py + 0.5
        w = ti.Vector([-1.0, -1.0, -1.0])
        if ti.abs(area) > 1e-12:
            w0 = ((bx - qx) * (cy - qy) - (by - qy) * (cx - qx)) / area
            w1 = ((cx - qx) * (ay - qy) - (cy - qy) * (ax - qx)) / area
            w = ti.Vector([w0, w1, 1.0 - w0 - w1])
        depth = w[0] * az + w[1] * bz + w[2] * cz
        pw = w
        if ortho == 0:                          # 1/z is linear on the screen, z is not
            iz = w[0] / az + w[1] / bz + w[2] / cz
            depth = 1.0 / ti.max(iz, 1e-20)
            pw = ti.Vector([w[0] / az, w[1] / bz, w[2] / cz]) * depth
        return w, depth, pw

    @ti.kernel
    def _raster(self, nt: ti.i32, tris: ti.types.ndarray(dtype=ti.i32, ndim=2),
                vscreen: ti.types.ndarray(dtype=ti.f32, ndim=2), ortho: ti.i32):
        W, H = self.width, self.height
        base = ti.cast(self.capacity, ti.u64)
        for t in range(nt):
            a, b, c = tris[t, 0], tris[t, 1], tris[t, 2]
            zmin = ti.min(vscreen[a, 2], vscreen[b, 2], vscreen[c, 2])
            if zmin > 1e-6 or ortho == 1:
                lo_x = ti.min(vscreen[a, 0], vscreen[b, 0], vscreen[c, 0])
                hi_x = ti.max(vscreen[a, 0], vscreen[b, 0], vscreen[c, 0])
                lo_y = ti.min(vscreen[a, 1], vscreen[b, 1], vscreen[c, 1])
                hi_y = ti.max(vscreen[a, 1], vscreen[b, 1], vscreen[c, 1])
                x0 = ti.max(0, ti.cast(ti.floor(lo_x), ti.i32))
                x1 = ti.min(W - 1, ti.cast(ti.ceil(hi_x), ti.i32))
                y0 = ti.max(0, ti.cast(ti.floor(lo_y), ti.i32))
                y1 = ti.min(H - 1, ti.cast(ti.ceil(hi_y), ti.i32))
                if x1 - x0 <= MAX_TRIANGLE_PX and y1 - y0 <= MAX_TRIANGLE_PX:
                    for px in range(x0, x1 + 1):
                        for py in range(y0, y1 + 1):
                            w, depth, _ = self._barycentric(tris, vscreen, t, px, py, ortho)
                            if w.min() >= 0.0:
                                bits = ti.cast(ti.bit_cast(ti.max(depth, 0.0) + 1.0, ti.u32),
                                               ti.u64)
                                ti.atomic_min(self.key[px, py],
                                              (bits << 32) | (base + ti.cast(t, ti.u64)))

    @ti.kernel
    def _shade(self, bg: ti.types.vector(3, ti.f32), light: ti.types.vector(3, ti.f32),
               tris: ti.types.ndarray(dtype=ti.i32, ndim=2),
               vscreen: ti.types.ndarray(dtype=ti.f32, ndim=2),
               vcol: ti.types.ndarray(dtype=ti.f32, ndim=2),
               vnrm: ti.types.ndarray(dtype=ti.f32, ndim=2),
               r: ti.types.vector(3, ti.f32), u: ti.types.vector(3, ti.f32),
               f: ti.types.vector(3, ti.f32), ortho: ti.i32):
        cap = self.capacity
        for px, py in self.key:
            k = self.key[px, py]
            c = bg
            if k != ti.u64(0xFFFFFFFFFFFFFFFF):
                i = ti.cast(k & ti.u64(0xFFFFFFFF), ti.i32)
                if i >= cap:                                   # a triangle of the surface
                    t = i - cap
                    _, _, pw = self._barycentric(tris, vscreen, t, px, py, ortho)
                    col = ti.Vector([0.0, 0.0, 0.0])
                    nw = ti.Vector([0.0, 0.0, 0.0])
                    for m in ti.static(range(3)):
                        v = tris[t, m]
                        col += pw[m] * ti.Vector([vcol[v, 0], vcol[v, 1], vcol[v, 2]])
                        nw += pw[m] * ti.Vector([vnrm[v, 0], vnrm[v, 1], vnrm[v, 2]])
                    normal = ti.Vector([nw.dot(r), nw.dot(u), nw.dot(f)])  # camera frame
                    normal = normal / ti.max(normal.norm(), 1e-12)
                    if normal[2] > 0.0:                        # seen from inside: two-sided
                        normal = -normal
                    lam = ti.max(normal.dot(light), 0.0)
                    half = light + ti.Vector([0.0, 0.0, -1.0])
                    half = half / half.norm()
                    spec = ti.pow(ti.max(normal.dot(half), 0.0), 40.0)
                    c = col * (0.4 + 0.6 * lam) + 0.25 * spec
                elif self.flat[i] == 1:                        # a disc of a cut face
                    c = self.col[i] * FLAT_SHADE
                else:
                    s = self.screen[i]
                    ox = (px + 0.5 - s[0]) / ti.max(s[2], 1e-6)
                    oy = -(py + 0.5 - s[1]) / ti.max(s[2], 1e-6)
                    q = ti.min(ox * ox + oy * oy, 1.0)
                    normal = ti.Vector([ox, oy, -ti.sqrt(1.0 - q)])  # camera frame, z forward
                    lam = ti.max(normal.dot(light), 0.0)
                    c = self.col[i] * (0.45 + 0.55 * lam)
            self.img[px, py] = c

    def render(self, points: np.ndarray, colours: np.ndarray, radius, camera: Camera,
               background=BACKGROUND, flat=None, plane=None, mesh=None) -> np.ndarray:
        """points (N, 3) or (N, 2) m, colours (N, 3) in 0..1, radius (scalar or N) m -> image
        (height, width, 3) uint8. flat: (N,) bool, the particles drawn as discs of their radius
        lying in `plane` ([point, normal], 3D); mesh: (vertices (V, 3), triangles (T, 3),
        vertex colours (V, 3), vertex normals (V, 3)) drawn with the particles."""
        import time
        t0 = time.perf_counter()
        pts = lift(points)
        n = len(pts)
        if n > self.capacity:
            raise ValueError(f"{n} particles but the renderer holds {self.capacity}")
        eye, r, u, f = camera.basis()
        if camera.ortho_height is not None:
            focal, ortho = self.height / camera.ortho_height, 1
        else:
            focal, ortho = 0.5 * self.height / math.tan(math.radians(camera.fov_deg) / 2), 0
        vec = lambda a: ti.Vector(list(np.asarray(a, float)), dt=ti.f32)   # noqa: E731
        eye_v, r_v, u_v, f_v = vec(eye), vec(r), vec(u), vec(f)
        self._clear()
        if n:
            buf = np.zeros((self.capacity, 3), np.float32)
            buf[:n] = pts
            self.pos.from_numpy(buf)
            buf[:n] = np.asarray(colours, np.float32)
            self.col.from_numpy(buf)
            rad = np.zeros(self.capacity, np.float32)
            rad[:n] = radius
            self.rad.from_numpy(rad)
            flags = np.zeros(self.capacity, np.int32)
            if flat is not None:
                flags[:n] = np.asarray(flat, bool)
            self.flat.from_numpy(flags)
            if plane is None:
                plane_p, plane_n = np.zeros(3), np.array([0.0, 0.0, 1.0])
            else:
                plane_p = lift(np.asarray([plane[0]], float))[0]
                plane_n = lift(np.asarray([plane[1]], float))[0]
                plane_n = plane_n / np.linalg.norm(plane_n)
            self._splat(n, eye_v, r_v, u_v, f_v, focal, ortho, vec(plane_p), vec(plane_n))
        t1 = time.perf_counter()
        tris = np.zeros((1, 3), np.int32)
        vscreen = np.zeros((1, 3), np.float32)
        vcol = np.zeros((1, 3), np.float32)
        vnrm = np.zeros((1, 3), np.float32)
        if mesh is not None and len(mesh[1]):
            verts = np.ascontiguousarray(mesh[0], np.float32)
            tris = np.ascontiguousarray(mesh[1], np.int32)
            vcol = np.ascontiguousarray(mesh[2], np.float32)
            vnrm = np.ascontiguousarray(mesh[3], np.float32)
            if self.capacity + len(tris) >= 2 ** 32:
                raise ValueError(f"{len(tris)} triangles: more than the depth keys can index")
            vscreen = np.zeros((len(verts), 3), np.float32)
            self._project(len(verts), verts, vscreen, eye_v, r_v, u_v, f_v, focal, ortho)
            self._raster(len(tris), tris, vscreen, ortho)
        t2 = time.perf_counter()
        light = np.array([-0.4, 0.5, -0.75])
        self._shade(ti.Vector(list(background), dt=ti.f32),
                    vec(light / np.linalg.norm(light)), tris, vscreen, vcol, vnrm,
                    r_v, u_v, f_v, ortho)
        img = self.img.to_numpy()                      # (W, H, 3)
        out = (np.clip(img.transpose(1, 0, 2), 0.0, 1.0) * 255 + 0.5).astype(np.uint8)
        self.last_timings = {"particles_s": t1 - t0, "triangles_s": t2 - t1,
                             "shade_s": time.perf_counter() - t2}
        return out


# ---------------------------------------------------------------- colours, overlays, videos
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
                    timings: dict | None = None) -> np.ndarray:
    """One frame's picture. The melt coloured by `mode`: particles, or (style 'surface') its
    reconstructed surface in 3D and one filled region in 2D. The mould as particles, clipped by
    `clip` ([point, normal]: the side the normal points to is not drawn) or, in 3D with
    `centre`, cut away between the camera and the plane through `centre` facing it; in 3D the
    cut shows as a flat face coloured like the mould (the melt is never cut). `radius` is half
    the spacing. `timings`, if given, receives the reconstruction's and the drawing's seconds."""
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
        if melt.any():
            mesh, recon_s = surface_mesh(snap, melt, value, scale, lut, dx, smoothing_ratio)
        draw &= ~melt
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
    if timings is not None:
        timings["reconstruct_s"] = timings.get("reconstruct_s", 0.0) + recon_s
        timings["draw_s"] = timings.get("draw_s", 0.0) + (time.perf_counter() - t1) \
            + (t1 - t0 - recon_s)
    return img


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


class VideoWriter:
    """Frames streamed to an MP4 (libx264, yuv420p) and, optionally, PNGs: never all in memory.
    With png_dir, every frame as frame_00000.png ...; with png_names too ({frame number: [names]},
    the key frames), only those frames, as NAME.png."""

    def __init__(self, path, fps: float, png_dir=None, png_names=None):
        import imageio.v2 as iio
        from pathlib import Path

        from .folder import KEY_FRAMES
        self.path = Path(path)
        self.png_dir = Path(png_dir) if png_dir else None
        self.png_names = png_names
        self.pngs = 0
        if self.png_dir:
            self.png_dir.mkdir(parents=True, exist_ok=True)
            # the PNGs of an earlier render (every frame, or other key frames) would pass for
            # this one's
            for old in [*self.png_dir.glob("frame_*.png"),
                        *(self.png_dir / f"{n}.png" for n in KEY_FRAMES)]:
                old.unlink(missing_ok=True)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = iio.get_writer(str(self.path), fps=fps, codec="libx264",
                                      pixelformat="yuv420p", quality=None, macro_block_size=2,
                                      output_params=["-crf", "23", "-preset", "veryfast"])
        self.frames = 0

    def add(self, img: np.ndarray):
        if self.png_dir:
            import imageio.v2 as iio
            names = ([f"frame_{self.frames:05d}"] if self.png_names is None
                     else self.png_names.get(self.frames, []))
            for name in names:
                iio.imwrite(self.png_dir / f"{name}.png", img)
                self.pngs += 1
        self._writer.append_data(img)
        self.frames += 1

    def close(self):
        self._writer.close()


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
    render_snapshot(*args, style="surface", smoothing_ratio=smoothing_ratio)
    t0 = time.perf_counter()
    render_snapshot(*args, style="surface", smoothing_ratio=smoothing_ratio)
    cost = time.perf_counter() - t0
    if cost <= SURFACE_BUDGET_S:
        return "surface", (f"auto: 3D, {cost:.2f} s per frame at {n_melt} melt particles, "
                           f"within the {SURFACE_BUDGET_S} s budget")
    return "particles", (f"auto: the surface costs {cost:.2f} s per frame at {n_melt} melt "
                         f"particles, over the {SURFACE_BUDGET_S} s budget")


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

    from .folder import RunFolder

    run = RunFolder(run_dir)
    frames = run.frames()
    if not frames:
        raise FileNotFoundError(f"{run.frames_dir} holds no frame_*.npz: run the case first "
                                f"(taichi-cast run CASE --out {run.path})")
    case = run.resolved_case()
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
    dx = float(case["sph"]["spacing"])
    name = out_name or mode
    png = {True: "all", False: "none"}.get(png, png)      # a bool: [render] png before issue 18
    if png not in ("key", "all", "none"):
        raise ValueError(f"png={png!r}: give 'key' (the key frames), 'all' or 'none'")
    keys = run.key_frames() if png == "key" else {}
    names = {}
    for key, at in keys.items():
        names.setdefault(at["frame"], []).append(key)
    writer = VideoWriter(run.video_path(name), fps, run.png_dir(name) if png != "none" else None,
                         names if png == "key" else None)
    ratio = float(case["sph"].get("smoothing_ratio", 1.3))
    centre = 0.5 * (lo + hi)
    style, reason = choose_style(style, ren, run.read_frame(frames[-1]), mode, scale, lut, cam,
                                 dx, ratio, fill_map, clip, centre)
    timings = {}
    t0 = time.perf_counter()
    fill_hist = manifest.get("fill", {}).get("history", [])
    try:
        for f in frames:
            snap = run.read_frame(f)
            img = render_snapshot(ren, snap, mode, scale, lut, cam, 0.5 * dx, fill_map, clip,
                                  centre=centre, style=style, smoothing_ratio=ratio,
                                  timings=timings)
            t = float(snap["t"])
            fill = next((ff for tt, ff in fill_hist if abs(tt - t) < 1e-9), None)
            lines = [case["name"], f"t = {t * 1000:.1f} ms" if t < 1 else f"t = {t:.2f} s"]
            if fill is not None:
                lines.append(f"fill {fill * 100:.0f} %")
            writer.add(overlay(img, lines, scale, lut, LABELS[mode]))
    finally:
        writer.close()
    seconds = time.perf_counter() - t0
    return {"video": str(writer.path), "frames": writer.frames, "seconds": seconds,
            "ms_per_frame": 1000 * seconds / max(writer.frames, 1), "png": png,
            "style": style, "style_reason": reason,
            "reconstruct_ms_per_frame": 1000 * timings.get("reconstruct_s", 0.0)
            / max(writer.frames, 1),
            "draw_ms_per_frame": 1000 * timings.get("draw_s", 0.0) / max(writer.frames, 1),
            "pngs": writer.pngs, "key_frames": keys}
