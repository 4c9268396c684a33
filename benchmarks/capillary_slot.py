"""Capillary depression in two slots (issue 31): melt that does not wet its walls stands lower in
a narrow slot than in a wide one joined to it at the bottom. Prints the table of
docs/validation.md ("Surface tension", walls).

The reference is the force balance on a slot's column (Jurin's law for two parallel plates):
rho g w dh = 2 sigma cos(theta) for the mean height over the width w; the model's walls are not
wetted (theta = 180 degrees), so each slot's melt stands 2 sigma / (rho g w) below the level a
flat surface would take. The apex of a meniscus of radius w / 2 stands (1 - pi / 4) w / 2 above
that mean (circular: the Bond number (w / 2)^2 rho g / sigma is 0.06 for 3 mm), so the wide
slot's apex stands above the narrow one's by
    2 sigma / (rho g) (1 / w_narrow - 1 / w_wide) - (1 - pi / 4) (w_wide - w_narrow) / 2,
12.65 mm for A356 in 3 and 6 mm slots. The case (tests/physics_cases.py capillary_slots): both
slots filled to 35 mm, joined under a 10 mm wall by a 4 mm channel; alpha = 0.05 lets it come to
rest (the levels do not depend on it). Reported: the apexes' difference over the last fifth of
1.2 s, and the width the melt fills in each slot.

    python benchmarks/capillary_slot.py [--spacings 0.00075 0.0005 0.000375] [--without]
"""
import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))
from physics_cases import capillary_apexes, capillary_slots, capillary_slots_mould  # noqa: E402

from taichi_cast.case.materials import PRESETS  # noqa: E402
from taichi_cast.simulation import Simulation  # noqa: E402

A356 = PRESETS["a356"]
G = 9.81
NARROW, WIDE = 0.003, 0.006


def apex_depression(width):
    """Jurin's 2 sigma / (rho g w) for 180 degrees, less the apex's height over the mean."""
    return 2.0 * A356.surface_tension / (A356.density * G * width) - \
        0.5 * width * (1.0 - math.pi / 4.0)


def expected_difference():
    return apex_depression(NARROW) - apex_depression(WIDE)


def measure(dx, end_time=1.2, surface_tension=True, samples=10, report=print):
    with tempfile.TemporaryDirectory() as tmp:
        stl = Path(tmp) / "slots.stl"
        slots = capillary_slots_mould(stl, NARROW, WIDE)
        sim = Simulation(capillary_slots(stl, slots, dx=dx, end_time=end_time,
                                         artificial_viscosity=0.05,
                                         surface_tension=surface_tension), mould_cache=False)
    t0 = time.time()
    diffs, widths = [], []
    for k in range(1, 5 * samples + 1):
        sim.advance_to(end_time * k / (5 * samples))
        (narrow, wide), filled = capillary_apexes(sim, slots)
        if k > 4 * samples:
            diffs.append(wide - narrow)
            widths.append(filled)
        if k % samples == 0:
            report(f"  t {sim.clock.t:.2f} s: apexes {narrow * 1e3:.2f} and {wide * 1e3:.2f} mm, "
                   f"difference {(wide - narrow) * 1e3:.2f} mm ({time.time() - t0:.0f} s)")
    return dict(dx=dx, n=sim.n_fluid, diff=float(np.mean(diffs)),
                spread=float(np.max(diffs) - np.min(diffs)),
                widths=np.nanmedian(np.array(widths), axis=0), wall=time.time() - t0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--spacings", type=float, nargs="+", default=[0.00075, 0.0005, 0.000375])
    ap.add_argument("--without", action="store_true",
                    help="also without the surface tension (no difference expected)")
    args = ap.parse_args()
    rows = []
    for dx in args.spacings:
        for st in ([True, False] if args.without else [True]):
            print(f"dx = {dx * 1e3:g} mm, surface tension {st}:", flush=True)
            rows.append(dict(measure(dx, surface_tension=st), st=st))
    want = expected_difference()
    print("\n| spacings across the 3 mm slot | surface tension | particles | difference (mm) | "
          "expected (mm) | ratio | its spread (mm) | widths filled (mm) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        expected = want if r["st"] else 0.0
        ratio = f"{r['diff'] / want:.3f}" if r["st"] else ""
        print(f"| {NARROW / r['dx']:.0f} | {'on' if r['st'] else 'off'} | {r['n']:,} "
              f"| {r['diff'] * 1e3:.2f} | {expected * 1e3:.2f} | {ratio} "
              f"| {r['spread'] * 1e3:.2f} | {r['widths'][0] * 1e3:.2f}, "
              f"{r['widths'][1] * 1e3:.2f} |")


if __name__ == "__main__":
    main()
