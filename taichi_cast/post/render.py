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

Colours are computed on the host (post/colours.py), so the renderer knows nothing about the
simulation: it takes points, colours, radii and meshes. What a run's frame shows (the styles, the
cut, the videos) is post/pictures.py; the simulation never imports either.
"""

import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

from .. import runtime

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

    def focal(self, height: int) -> float:
        """The image scale for a picture `height` pixels high: pixels per unit of lateral
        offset over depth (perspective), or pixels per metre (orthographic)."""
        if self.ortho_height is not None:
            return height / self.ortho_height
        return 0.5 * height / math.tan(math.radians(self.fov_deg) / 2)


def project(points: np.ndarray, camera: Camera, width: int, height: int) -> tuple:
    """Pixel coordinates (N, 2) and depth (N,) of points (N, 3) m, as the renderer's kernels
    project them (Renderer._project), for drawing over a rendered picture."""
    eye, r, u, f = camera.basis()
    d = np.atleast_2d(np.asarray(points, float)) - eye
    x, y, z = d @ r, d @ u, d @ f
    scale = camera.focal(height)
    if camera.ortho_height is None:
        scale = scale / np.maximum(z, 1e-9)
    return np.column_stack([0.5 * width + scale * x, 0.5 * height - scale * y]), z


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
        focal, ortho = camera.focal(self.height), int(camera.ortho_height is not None)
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
