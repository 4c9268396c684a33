"""Surface tension (issue 31) against known answers: the Laplace pressure of droplets at rest,
and the period of a droplet's n = 2 oscillation against Rayleigh's. Prints the tables of
docs/validation.md ("Surface tension").

- Laplace: a square (cube) of A356 with the area (volume) of a disc (sphere) of R spacings pulls
  itself round under sph.surface_tension, with no gravity and no walls (the artificial viscosity
  alpha = 0.1 lets it come to rest; a static pressure does not depend on it). The mean pressure
  within R/2 of the centre over the second half of the run, against sigma / R (2D) and
  2 sigma / R (3D); the spurious currents are the speeds at the end.
- Oscillation (2D): an ellipse of the same area, semi-axes R (1 + e) and R / (1 + e), e = 0.1,
  released at rest; the period from the zero crossings of <x^2> - <y^2> against Rayleigh's
  (1879) 2 pi / sqrt(n (n^2 - 1) sigma / (rho R^3)), n = 2, for a liquid cylinder.
- --rest: the 2D droplet of R = 8 spacings brought to rest at alpha = 0.1, then run on at
  alpha = 0 (the melt's own viscosity and the turbulence model) for 0.25 s: its largest speed
  and its centre's speed by time, until it breaks up.

    python benchmarks/surface_tension.py [--3d-large] [--oscillation] [--rest]
"""
import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))
from physics_cases import droplet, droplet_laplace, droplet_radius  # noqa: E402

from taichi_cast.case import case_from_dict  # noqa: E402
from taichi_cast.case.materials import PRESETS  # noqa: E402
from taichi_cast.errors import InstabilityError  # noqa: E402
from taichi_cast.kinds import FLUID  # noqa: E402
from taichi_cast.simulation import Simulation  # noqa: E402

SIGMA = PRESETS["a356"].surface_tension
RHO = PRESETS["a356"].density


def laplace(radius, dim, end_time=0.05):
    t0 = time.time()
    sim = Simulation(droplet(radius, dim=dim, end_time=end_time))
    ratio, spread, speeds = droplet_laplace(sim, end_time)
    return dict(dim=dim, R=droplet_radius(sim) / sim.res.dx, n=sim.n_fluid, ratio=ratio,
                spread=spread, vmax=float(speeds.max()), p99=float(np.percentile(speeds, 99)),
                wall=time.time() - t0)


def ellipse_case(radius_in_dx, eps, end_time, spacing=5e-4, alpha=0.02):
    R0 = radius_in_dx * spacing
    a, b = R0 * (1 + eps), R0 / (1 + eps)
    rows = []
    for k in range(-int(math.ceil(b / spacing)), int(math.ceil(b / spacing))):
        y0, y1 = k * spacing, (k + 1) * spacing
        yc = 0.5 * (y0 + y1)
        if abs(yc) < b:
            half = a * math.sqrt(1 - (yc / b) ** 2)
            rows.append({"material": "a356", "lower": [-half, y0], "upper": [half, y1],
                         "temperature": 700.0})
    room = 3 * a
    return case_from_dict({
        "schema": 1, "name": "ellipse", "dim": 2, "end_time": end_time, "gravity": [0.0, 0.0],
        "domain": {"lower": [-room, -room], "upper": [room, room], "walls": "none"},
        "sph": {"spacing": spacing, "surface_tension": True, "artificial_viscosity": alpha,
                "sound_speed": 20.0},
        "fluid": rows, "thermal": {"enabled": False}})


def oscillation(radius_in_dx, alpha, periods=3.0, eps=0.1):
    R_guess = radius_in_dx * 5e-4
    T = 2 * math.pi / math.sqrt(6 * SIGMA / (RHO * R_guess ** 3))
    sim = Simulation(ellipse_case(radius_in_dx, eps, periods * T, alpha=alpha))
    R = droplet_radius(sim)
    T = 2 * math.pi / math.sqrt(6 * SIGMA / (RHO * R ** 3))
    ts, aniso = [], []
    for k in range(1, 301):
        sim.advance_to(periods * T * k / 300)
        s = sim.snapshot()
        x = s["x"][s["kind"] == FLUID]
        x = x - x.mean(axis=0)
        ts.append(sim.clock.t)
        aniso.append((x[:, 0] ** 2).mean() - (x[:, 1] ** 2).mean())
    crossings = [ts[i] - aniso[i] * (ts[i + 1] - ts[i]) / (aniso[i + 1] - aniso[i])
                 for i in range(len(ts) - 1) if aniso[i] * aniso[i + 1] < 0]
    period = 2 * (crossings[-1] - crossings[0]) / (len(crossings) - 1)
    return dict(R=R / sim.res.dx, alpha=alpha, period_ms=period * 1e3, rayleigh_ms=T * 1e3,
                ratio=period / T, amplitude_end=abs(aniso[-1]) / abs(aniso[0]))


def rest(radius_in_dx=8.0, settle=0.04, run=0.25):
    """Time after the switch to alpha = 0, largest speed, the centre's speed; ends early, saying
    so, where the droplet breaks up (its particles leave the open box)."""
    sim = Simulation(droplet(radius_in_dx, dim=2, end_time=settle + run))
    sim.advance_to(settle)
    sim.fields.mat.mu_art.from_numpy(np.zeros(len(sim.res.materials.names), np.float32))
    out = []
    for k in range(1, 26):
        try:
            sim.advance_to(settle + run * k / 25)
        except InstabilityError as err:
            out.append((sim.clock.t - settle, f"broke up: {err}".split(" (")[0], ""))
            break
        snap = sim.snapshot()
        v = snap["v"][snap["kind"] == FLUID]
        out.append((sim.clock.t - settle, f"{np.linalg.norm(v, axis=1).max():.4f}",
                    f"{np.linalg.norm(v.mean(axis=0)):.5f}"))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--3d-large", dest="large", action="store_true",
                    help="also the 3D droplet of 12 spacings (7,000 particles, some 3 minutes)")
    ap.add_argument("--oscillation", action="store_true")
    ap.add_argument("--rest", action="store_true")
    ap.add_argument("--no-laplace", dest="laplace", action="store_false")
    args = ap.parse_args()
    print("Laplace pressure (sigma = %.2f N/m, dx = 0.5 mm, alpha = 0.1 while it rounds)" % SIGMA)
    print("dim  R/dx  particles  p_inside / jump (+- spread)  v_max m/s  p99 m/s  wall s")
    cases = [(8, 2), (12, 2), (16, 2), (8, 3)] + ([(12, 3)] if args.large else [])
    cases = cases if args.laplace else []
    for radius, dim in cases:
        r = laplace(radius, dim)
        print(f"{r['dim']:3d}  {r['R']:5.2f}  {r['n']:9d}  {r['ratio']:6.3f} (+- {r['spread']:.3f})"
              f"              {r['vmax']:.4f}     {r['p99']:.4f}   {r['wall']:.0f}", flush=True)
    if args.oscillation:
        print("\nn = 2 oscillation, 2D ellipse e = 0.1, dx = 0.5 mm")
        print("R/dx  alpha  period ms  Rayleigh ms  ratio  amplitude at the end / start")
        for radius, alpha in ((8, 0.02), (8, 0.05), (16, 0.02)):
            r = oscillation(radius, alpha)
            print(f"{r['R']:5.2f}  {r['alpha']:.2f}   {r['period_ms']:7.2f}   "
                  f"{r['rayleigh_ms']:7.2f}     {r['ratio']:.3f}  {r['amplitude_end']:.2f}",
                  flush=True)
    if args.rest:
        print("\nthe R = 8 droplet at rest, then alpha = 0: time s, largest speed m/s, "
              "the centre's speed m/s")
        for t, v, centre in rest():
            print(f"  {t:.3f}  {v}  {centre}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
