"""A drop on a flat mould plate settles to its contact angle (issue 31): the contact line force
(solver/capillary.py) against the Young-Laplace shape of a 2D sessile drop. Prints the table of
docs/validation.md ("Surface tension", wetting).

The reference: a resting drop's surface satisfies the Young-Laplace equation, its curvature
growing with the depth below its apex by rho g / sigma, and meets the plate at the contact
angle. For the drop's area each angle gives one base width and one height
(tests/physics_cases.py sessile_shape, checked here against its limits: a circular cap
without gravity, a puddle 2 l_c sin(theta / 2) high; with --dim 3 the axisymmetric drop, its
cap checked). The measured base half-width and height
give an angle each (the sessile drop method of the wetting literature). The drop: a square of 16
spacings of A356 set on the plate (a Bond number of 0.5), alpha = 0.1, measured as the mean over
the last third of 0.3 s.

    python benchmarks/sessile_drop.py [--angles none 60 90 120 135 150] [--side 16]
        [--spacing 0.0005] [--end-time 0.3] [--dim 2]
"""
import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))
from physics_cases import sessile_settle, sessile_shape  # noqa: E402

from taichi_cast.case import materials  # noqa: E402


def check_reference():
    """The Young-Laplace solver in its two limits."""
    theta = math.radians(150.0)
    area = 1e-6
    radius = math.sqrt(area / (theta - math.sin(theta) * math.cos(theta)))
    _, cap = sessile_shape(area, theta, 1.0)                 # no gravity to speak of
    _, puddle = sessile_shape(2e-5, math.radians(120.0), 1e-3)
    print(f"reference: cap height {cap * 1e3:.5f} mm against R (1 - cos theta) "
          f"{radius * (1 - math.cos(theta)) * 1e3:.5f}; puddle {puddle * 1e3:.4f} mm against "
          f"2 l_c sin(theta / 2) {2e-3 * math.sin(math.radians(60.0)) * 1e3:.4f}")
    # 3D: a spherical cap of this volume, V = pi R^3 (2 - 3 cos + cos^3) / 3
    volume = 1e-9
    radius = (3.0 * volume / (math.pi * (2.0 - 3.0 * math.cos(theta) + math.cos(theta) ** 3))
              ) ** (1.0 / 3.0)
    _, cap = sessile_shape(volume, theta, 1.0, dim=3)
    print(f"reference 3D: cap height {cap * 1e3:.5f} mm against "
          f"{radius * (1 - math.cos(theta)) * 1e3:.5f}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--angles", nargs="+", default=["none", "60", "90", "120", "135", "150"],
                    help="contact angles, degrees; none: sand as it is (not wetted)")
    ap.add_argument("--side", type=int, default=16, help="the square's side, spacings")
    ap.add_argument("--spacing", type=float, default=5e-4)
    ap.add_argument("--end-time", type=float, default=0.3)
    ap.add_argument("--dim", type=int, choices=(2, 3), default=2)
    args = ap.parse_args()
    # the angles above the largest a case may ask for too: the table shows why it is the largest
    materials.CONTACT_ANGLE_MAX = 180.0
    check_reference()

    def fmt(a):
        return "beyond 179.5" if a is None else f"{a:.1f}"
    print("| asked (deg) | spacings across | from the base (deg) | from the height (deg) | "
          "base half-width, height (dx) | their spread (dx) | wall time (s) |")
    print("|---|---|---|---|---|---|---|")
    for asked in args.angles:
        angle = None if asked == "none" else float(asked)
        t0 = time.perf_counter()
        by_base, by_height, half_base, height, spread, _ = sessile_settle(
            angle, args.end_time, 30, side_in_dx=args.side, spacing=args.spacing, dim=args.dim)
        dx = args.spacing
        print(f"| {asked} | {args.side} | {fmt(by_base)} | {fmt(by_height)} | "
              f"{half_base / dx:.2f}, {height / dx:.2f} | {spread[0] / dx:.2f}, "
              f"{spread[1] / dx:.2f} | {time.perf_counter() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main()
