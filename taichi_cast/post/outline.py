"""The casting's own shape as a faint outline over a 3D picture, as casting viewers draw it: the
creases of the case's STL (faces meeting at more than OUTLINE_CREASE_DEG) and, per camera, its
silhouette (edges between a face turned to the camera and one turned away), drawn over the
melt and the cut-open mould alike. At a coarse spacing the sampled sand is grey on grey; the
outline shows the part the melt is filling.

numpy only: the edges are projected with the renderer's camera (post/render.py Camera) and
drawn as 1-pixel lines blended into the image.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .render import Camera, project

OUTLINE_CREASE_DEG = 30.0          # a crease sharper than this is drawn from every side
OUTLINE_COLOUR = (205, 228, 255)   # a light blue-white: seen on the grey sand and the dark
OUTLINE_ALPHA = 0.55               # background, faint over the melt


@dataclass
class CastingOutline:
    """The STL's edges, m: creases (E, 2, 3) always drawn; the face pairs of smooth edges
    (their endpoints and the two faces' normals and centroids) for the silhouette."""
    creases: np.ndarray
    smooth: np.ndarray                 # (S, 2, 3) endpoints of the smooth edges
    normals: np.ndarray                # (S, 2, 3) the two faces' normals
    centroids: np.ndarray              # (S, 2, 3) the two faces' centroids

    def segments(self, camera: Camera) -> np.ndarray:
        """Creases and the silhouette seen from the camera, (E, 2, 3) m."""
        eye = np.asarray(camera.eye, float)
        facing = np.einsum("sfk,sfk->sf", self.normals, eye - self.centroids) > 0
        rim = facing[:, 0] != facing[:, 1]
        return np.concatenate([self.creases, self.smooth[rim]])


def casting_outline(case: dict) -> CastingOutline | None:
    """The outline of a 3D case's STL mould (its resolved [mould] table: stl, units, scale,
    rotate, translate), in the simulation's coordinates; None for a box mould, a 2D case or an
    STL that cannot be read any more (the pictures are drawn without it)."""
    mould = case.get("mould") or {}
    if case.get("dim") != 3 or not mould.get("stl"):
        return None
    from ..errors import TaichiCastError
    from ..setup.mould import load_mesh
    try:
        mesh, _ = load_mesh(mould["stl"], mould.get("units", "m"), mould.get("scale", 1.0),
                            mould.get("rotate", (0.0, 0.0, 0.0)),
                            mould.get("translate", (0.0, 0.0, 0.0)))
    except (TaichiCastError, OSError, ValueError):
        return None
    pairs = mesh.face_adjacency                      # (P, 2) faces sharing an edge
    edges = mesh.face_adjacency_edges                # (P, 2) its two vertices
    sharp = mesh.face_adjacency_angles > math.radians(OUTLINE_CREASE_DEG)
    v = np.asarray(mesh.vertices, float)
    # open borders (edges of one face only) are creases too
    counts = np.bincount(mesh.edges_unique_inverse, minlength=len(mesh.edges_unique))
    border = mesh.edges_unique[counts == 1]
    creases = np.concatenate([v[edges[sharp]], v[border]]).reshape(-1, 2, 3)
    normals = np.asarray(mesh.face_normals, float)
    centroids = np.asarray(mesh.triangles_center, float)
    smooth = ~sharp
    return CastingOutline(creases=creases, smooth=v[edges[smooth]],
                          normals=normals[pairs[smooth]], centroids=centroids[pairs[smooth]])


def draw_outline(img: np.ndarray, outline: CastingOutline, camera: Camera,
                 colour=OUTLINE_COLOUR, alpha: float = OUTLINE_ALPHA) -> np.ndarray:
    """The image (H, W, 3) uint8 with the outline seen from `camera` blended in."""
    seg = outline.segments(camera)
    if not len(seg):
        return img
    h, w = img.shape[:2]
    px, z = project(seg.reshape(-1, 3), camera, w, h)
    px, z = px.reshape(-1, 2, 2), z.reshape(-1, 2)
    px = px[np.all(z > 0, axis=1)]                   # both ends in front of the camera
    # every segment sampled at one point per pixel of its length
    length = np.ceil(np.abs(px[:, 1] - px[:, 0]).max(axis=1)).astype(np.int64) + 1
    length = np.minimum(length, 4 * max(w, h))       # a segment grazing the eye
    which = np.repeat(np.arange(len(px)), length)
    start = np.cumsum(length) - length
    t = (np.arange(len(which)) - start[which]) / np.maximum(length[which] - 1, 1)
    p = px[which, 0] + t[:, None] * (px[which, 1] - px[which, 0])
    ix, iy = np.floor(p[:, 0]).astype(np.int64), np.floor(p[:, 1]).astype(np.int64)
    ok = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
    mask = np.zeros((h, w), bool)
    mask[iy[ok], ix[ok]] = True
    out = img.astype(np.float32)
    out[mask] = (1 - alpha) * out[mask] + alpha * np.asarray(colour, np.float32)
    return (out + 0.5).astype(np.uint8)
