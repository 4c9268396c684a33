"""Build the casting geometries as binary STL files (units: millimetres).

Each STL is the CASTING itself -- the metal body a foundry user would export
from CAD: the part plus its gating and risers, as one closed, watertight,
consistently wound solid with z up.  For the gravity castings the pouring
entrance (top of the pouring cup) is the highest flat face of the solid, so
melt can be introduced from above.  The bodies are built from primitives with
manifold3d boolean operations and written next to this script:

1. ``plate_casting.stl`` -- gravity sand casting of a plate.
   Plate 120 x 80 x 12 (x 0..120, y 0..80, z 0..12).  Cylindrical riser,
   diameter 30, standing on the far end of the plate (axis x = 100, y = 40),
   top at z = 60.  Ingate 20 (y) x 10 (z), z 0..10, joining the x = 0 end of
   the plate to a runner bar 15 x 15 (x -36..-21, z 0..15) that is 60 long
   and runs along y (y 2..62) beside the plate.  Sprue, diameter 14, rises
   from the runner's far end (axis x = -28.5, y = 9.5) to z = 95, topped by a
   conical pouring cup (diameter 14 at z = 95, 40 at z = 115).  The cup's
   flat top at z = 115 is the highest face; the riser top (z = 60) is lower.

2. ``step_plate.stl`` -- step plate showing thin sections freezing first.
   Three steps 40 (x) x 60 (y) on a common floor z = 0, thicknesses 5 / 10 /
   20 at x = 0..40 / 40..80 / 80..120.  Fed at the thick end through a short
   ingate 12 (y) x 10 (z) from a vertical sprue, diameter 16 (axis x = 142,
   y = 30), rising from the floor to z = 80, topped by a conical pouring cup
   (diameter 16 at z = 80, 44 at z = 100).  The cup top at z = 100 is the
   highest face.

3. ``thin_lid.stl`` -- thin-walled part for pressure die casting (steel die).
   Lid 100 x 60 x 25 (x 0..100, y 0..60, z 0..25), an open box turned upside
   down: top plate 2.5 thick (z 22.5..25) and four side walls 2.5 thick, open
   at z = 0, which is the parting plane.  On the y = 0 long side, a
   rectangular gate 40 wide (x 30..70), 2 thick (z 0..2), 10 long
   (y -10..0) fed by a runner 15 (x) x 10 (z) running along -y to a biscuit,
   a vertical cylinder of diameter 40 and length 20 (axis x = 50, y = -45,
   z 9..29) sitting on the runner's end.  The biscuit's end face at z = 29 is
   the highest face of the body and is the metal entrance (the shot end).
   On the y = 60 long side, three overflows (12 x 12 x 6 blocks, z 0..6,
   centred at x = 20, 50, 80, y 65..77), each joined to the wall by a
   channel 6 wide x 1.5 thick (z 0..1.5).

4. ``crucible_cup.stl`` -- the quickest demo: a cup-shaped metal body, outer
   diameter 50, height 40 (z 0..40), wall 4, bottom 5.  Its flat annular rim
   at z = 40 is the highest face.

5. ``gravity_plate.stl`` -- a small plate for a 3D gravity pour that runs in minutes: plate
   50 x 40 x 12 (x 0..50, y 0..40, z 0..12), fed through an ingate 16 (y) x 10 (z) from a sprue of
   diameter 20 (axis x = -15, y = 20) rising to z = 50 under a conical cup (diameter 20 at z = 50,
   36 at z = 62). The cup top at z = 62 is the highest face. The wide sprue (10 spacings at 2 mm)
   is what lets a coarse lattice carry the pour: a 14 mm sprue at 3 mm spacing chokes it.

6. ``feeding_plate.stl`` and ``feeding_plate_riser.stl`` -- the feeding pair (issue 19): a plate
   100 (x) x 40 (y) x 20 (z) (x 0..100, y 0..40, z 0..20), alone, and with a riser 40 (x) x 40 (y)
   x 50 (z) standing on its x = 60..100 end (z 20..70, 1 mm into the plate). The plate alone is
   cast in a closed mould (`opening = "none"`), the riser's top at z = 70 (its highest face) is
   open. Cut at y = 20 they are the 2D sections of moulds/feeding_plate_2d.toml and
   feeding_plate_riser_2d.toml.

7. ``thin_walls.stl`` -- two thin walls from one runner (issue 31): a runner bar 84 (x) x 20 (y) x 8
   (z) (x 8..92, y 0..20, z 0..8) fed at its middle by a sprue, diameter 12 (axis x = 50, y = 10),
   rising to z = 70 under a conical cup (diameter 12 at z = 70, 30 at z = 82). On the runner stand a
   6 mm wall (x 12..18) and a 3 mm wall (x 83.5..86.5), both 20 (y) wide and 50 tall (z 8..58), each
   35 mm from the sprue's axis, so the runner feeds them alike and only their thickness differs.
   Cut at y = 10 it is the 2D section of moulds/thin_walls_2d.toml. The cup top at z = 82 is the
   highest face.

Round features are regular polygons (48 segments for diameters >= 30 mm, 32
for the smaller ones), so volumes are slightly below the ideal circular ones.

Run from the repository root (re-runnable; it overwrites the STL files)::

    python moulds/build_moulds.py                  # all of them
    python moulds/build_moulds.py feeding_plate    # only the bodies named

It re-loads every file with trimesh and prints one line per file (faces,
watertight, winding consistent, volume in mm^3, bounds in mm, the z of the
highest face), and exits non-zero if any check fails.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import manifold3d as mf
import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent

# Overlap given to primitives that only touch in the design, so each union
# fuses a real volume instead of relying on two faces meeting exactly.
OVERLAP = 1.0

SEG_LARGE = 48  # diameters >= 30 mm
SEG_SMALL = 32  # sprues


# --- primitives -------------------------------------------------------------

def box(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float) -> mf.Manifold:
    """Axis-aligned box from its min/max coordinates (easier to read than size+offset)."""
    return mf.Manifold.cube((x1 - x0, y1 - y0, z1 - z0)).translate((x0, y0, z0))


def vertical_cylinder(cx: float, cy: float, z0: float, z1: float, diameter: float,
                      segments: int) -> mf.Manifold:
    """Cylinder with a vertical axis at (cx, cy) from z0 to z1."""
    return mf.Manifold.cylinder(z1 - z0, diameter / 2.0, diameter / 2.0,
                                segments).translate((cx, cy, z0))


def vertical_cone(cx: float, cy: float, z0: float, z1: float, d_bottom: float,
                  d_top: float, segments: int) -> mf.Manifold:
    """Truncated cone (pouring cup) with a vertical axis, widening upwards if d_top > d_bottom."""
    return mf.Manifold.cylinder(z1 - z0, d_bottom / 2.0, d_top / 2.0,
                                segments).translate((cx, cy, z0))


def union_all(parts: list[mf.Manifold]) -> mf.Manifold:
    """Boolean union of all parts in one batch (exact, avoids a chain of pairwise unions)."""
    return mf.Manifold.batch_boolean(parts, mf.OpType.Add)


# --- the four castings --------------------------------------------------------

def plate_casting() -> mf.Manifold:
    """Gravity sand-cast plate with end riser, ingate, runner bar, sprue and pouring cup."""
    plate = box(0, 120, 0, 80, 0, 12)
    # Riser starts 1 mm above the plate bottom so its bottom cap lies inside the plate.
    riser = vertical_cylinder(100, 40, OVERLAP, 60, 30, SEG_LARGE)
    runner_x0, runner_x1 = -36.0, -21.0          # 15 mm wide, beside the plate
    runner = box(runner_x0, runner_x1, 2, 62, 0, 15)   # 60 mm long along y
    # Ingate reaches 1 mm into both the runner and the plate; it sits on the floor.
    ingate = box(runner_x1 - OVERLAP, OVERLAP, 40, 60, 0, 10)
    sprue_x = (runner_x0 + runner_x1) / 2.0
    sprue_y = 2 + 7.5                             # runner's far end from the ingate
    # Sprue from inside the runner (z = 1) to 1 mm into the cup, whose radius there
    # already exceeds the sprue's, so the joint is a clean overlap.
    sprue = vertical_cylinder(sprue_x, sprue_y, OVERLAP, 95 + OVERLAP, 14, SEG_SMALL)
    cup = vertical_cone(sprue_x, sprue_y, 95, 115, 14, 40, SEG_LARGE)
    return union_all([plate, riser, runner, ingate, sprue, cup])


def step_plate() -> mf.Manifold:
    """Three-step plate (5/10/20 mm) fed at the thick end from a sprue and pouring cup."""
    # Overlapping slabs that all run to x = 120 give the staircase without
    # any faces that merely touch.
    thin = box(0, 120, 0, 60, 0, 5)
    medium = box(40, 120, 0, 60, 0, 10)
    thick = box(80, 120, 0, 60, 0, 20)
    sprue_x, sprue_y = 142.0, 30.0                # sprue surface at x = 134, 14 mm from the step
    # The ingate runs 1 mm into the step and on to the sprue axis, so its end is
    # buried in the sprue rather than clipping the round surface.
    ingate = box(120 - OVERLAP, sprue_x, 24, 36, 0, 10)
    sprue = vertical_cylinder(sprue_x, sprue_y, 0, 80 + OVERLAP, 16, SEG_SMALL)
    cup = vertical_cone(sprue_x, sprue_y, 80, 100, 16, 44, SEG_LARGE)
    return union_all([thin, medium, thick, ingate, sprue, cup])


def thin_lid() -> mf.Manifold:
    """Die-cast thin-walled lid with gate, runner, vertical biscuit on top, and three overflows."""
    wall = 2.5
    outer = box(0, 100, 0, 60, 0, 25)
    # Cavity opens through z = 0 (cut extends 1 mm below) so the lid is an open box upside down.
    inner = box(wall, 100 - wall, wall, 60 - wall, -OVERLAP, 25 - wall)
    lid = outer - inner
    # Gate on the parting plane (z = 0), entering the y = 0 wall 1 mm deep.
    gate = box(30, 70, -10, OVERLAP, 0, 2)
    biscuit_x, biscuit_y = 50.0, -45.0
    # Runner overlaps the gate by 1 mm and runs on to the biscuit axis.
    runner = box(biscuit_x - 7.5, biscuit_x + 7.5, biscuit_y, -10 + OVERLAP, 0, 10)
    # Biscuit stands on the runner end (1 mm vertical overlap); its top, z = 29, is
    # above the lid top (z = 25) so the shot end is the highest face.
    biscuit = vertical_cylinder(biscuit_x, biscuit_y, 10 - OVERLAP, 29, 40, SEG_LARGE)
    overflows = []
    for cx in (20.0, 50.0, 80.0):
        # Channel reaches 1 mm into the y = 60 wall and 1 mm into the overflow block.
        channel = box(cx - 3, cx + 3, 60 - OVERLAP, 65 + OVERLAP, 0, 1.5)
        block = box(cx - 6, cx + 6, 65, 77, 0, 6)
        overflows += [channel, block]
    return union_all([lid, gate, runner, biscuit, *overflows])


def gravity_plate() -> mf.Manifold:
    """Small plate for gravity die casting in 3D: a wide sprue and cup beside it, short ingate."""
    plate = box(0, 50, 0, 40, 0, 12)
    # Ingate from the sprue foot into the plate, 1 mm into each.
    ingate = box(-8 - OVERLAP, OVERLAP, 12, 28, 0, 10)
    sprue = vertical_cylinder(-15, 20, 0, 50 + OVERLAP, 20, SEG_SMALL)
    cup = vertical_cone(-15, 20, 50, 62, 20, 36, SEG_LARGE)
    return union_all([plate, ingate, sprue, cup])


def feeding_plate() -> mf.Manifold:
    """The plate of the feeding pair, alone: a 100 x 40 x 20 mm block."""
    return box(0, 100, 0, 40, 0, 20)


def feeding_plate_riser() -> mf.Manifold:
    """The same plate with a 40 x 40 x 50 mm riser on its x = 60..100 end (1 mm into the plate)."""
    return union_all([feeding_plate(), box(60, 100, 0, 40, 20 - OVERLAP, 70)])


def thin_walls() -> mf.Manifold:
    """A 6 mm and a 3 mm wall standing on one runner, fed alike from a sprue between them."""
    runner = box(8, 92, 0, 20, 0, 8)
    thick_wall = box(12, 18, 0, 20, 8 - OVERLAP, 58)
    thin_wall = box(83.5, 86.5, 0, 20, 8 - OVERLAP, 58)
    sprue = vertical_cylinder(50, 10, 8 - OVERLAP, 70 + OVERLAP, 12, SEG_SMALL)
    cup = vertical_cone(50, 10, 70, 82, 12, 30, SEG_LARGE)
    return union_all([runner, thick_wall, thin_wall, sprue, cup])


def crucible_cup() -> mf.Manifold:
    """Cup-shaped casting: outer cylinder minus the bore (bore cut runs 1 mm past the rim)."""
    outer = vertical_cylinder(0, 0, 0, 40, 50, SEG_LARGE)
    bore = vertical_cylinder(0, 0, 5, 40 + OVERLAP, 50 - 2 * 4, SEG_LARGE)
    return outer - bore


@dataclass
class Spec:
    name: str
    build: Callable[[], mf.Manifold]
    top_z: float                      # z of the pouring entrance / highest face
    entrance_xy: tuple[float, float]  # centroid of that face, to prove it is the intended one


SPECS = [
    Spec("plate_casting", plate_casting, 115.0, (-28.5, 9.5)),
    Spec("step_plate", step_plate, 100.0, (142.0, 30.0)),
    Spec("thin_lid", thin_lid, 29.0, (50.0, -45.0)),
    Spec("crucible_cup", crucible_cup, 40.0, (0.0, 0.0)),
    Spec("gravity_plate", gravity_plate, 62.0, (-15.0, 20.0)),
    Spec("feeding_plate", feeding_plate, 20.0, (50.0, 20.0)),
    Spec("feeding_plate_riser", feeding_plate_riser, 70.0, (80.0, 20.0)),
    Spec("thin_walls", thin_walls, 82.0, (50.0, 10.0)),
]


# --- export and checks ---------------------------------------------------------

def to_trimesh(solid: mf.Manifold) -> trimesh.Trimesh:
    mesh = solid.to_mesh()
    return trimesh.Trimesh(vertices=np.asarray(mesh.vert_properties)[:, :3],
                           faces=np.asarray(mesh.tri_verts))


def top_face(mesh: trimesh.Trimesh) -> tuple[float, float, np.ndarray, bool]:
    """Highest z, area and centroid of the triangles lying in it, and whether they all face +z."""
    z_max = float(mesh.bounds[1, 2])
    on_top = np.all(np.abs(mesh.triangles[:, :, 2] - z_max) < 1e-6, axis=1)
    area = mesh.area_faces[on_top]
    centroid = (mesh.triangles_center[on_top] * area[:, None]).sum(0) / area.sum()
    facing_up = bool(np.all(mesh.face_normals[on_top, 2] > 0.999))
    return z_max, float(area.sum()), centroid, facing_up


def check(spec: Spec, path: Path) -> bool:
    mesh = trimesh.load(path, file_type="stl", force="mesh")
    z_max, top_area, centroid, facing_up = top_face(mesh)
    entrance_ok = (abs(z_max - spec.top_z) < 1e-4 and facing_up and top_area > 1.0
                   and np.hypot(*(centroid[:2] - spec.entrance_xy)) < 1e-3)
    ok = (mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
          and mesh.body_count == 1 and entrance_ok)
    lo, hi = mesh.bounds
    print(f"{path.name:18s} faces={len(mesh.faces):5d} watertight={mesh.is_watertight} "
          f"winding={mesh.is_winding_consistent} bodies={mesh.body_count} "
          f"volume={mesh.volume:10.1f} mm^3 "
          f"bounds=[{lo[0]:.1f},{lo[1]:.1f},{lo[2]:.1f}]..[{hi[0]:.1f},{hi[1]:.1f},{hi[2]:.1f}] mm "
          f"top_z={z_max:.1f} top_area={top_area:.1f} mm^2 "
          f"{'OK' if ok else 'FAIL'}")
    return ok


def main(names: list[str]) -> int:
    unknown = sorted(set(names) - {spec.name for spec in SPECS})
    if unknown:
        print(f"unknown: {', '.join(unknown)}; the bodies are "
              f"{', '.join(spec.name for spec in SPECS)}")
        return 2
    all_ok = True
    # names given: only those are written (the others' files stay byte for byte as they are)
    for spec in (s for s in SPECS if not names or s.name in names):
        solid = spec.build()
        if solid.status() != mf.Error.NoError:
            print(f"{spec.name}: manifold3d error {solid.status()}")
            all_ok = False
            continue
        path = HERE / f"{spec.name}.stl"
        to_trimesh(solid).export(path, file_type="stl")  # trimesh writes binary STL
        all_ok &= check(spec, path)
    return 0 if all_ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
