"""Chvorinov's rule in sand: the solidification time of instant-filled castings grows as the
square of their modulus M = V/A (Chvorinov 1940), t = B M^2, when the mould's heat flow controls
it (a sand mould, the metal's conduction fast beside it).

    python benchmarks/chvorinov.py [--sides 0.02 0.03 0.045] [--spacing 0.002] [--tables]
                                   [--interface perfect|H]
    python benchmarks/chvorinov.py --figure docs/chvorinov.png   # the three below, and a plot

Each casting is a 2D square of side a of A356 at 700 C (modulus = area / perimeter = a / 4) in
silica sand at 20 C, 30 mm thick (beyond the heat's reach, sqrt(alpha t) = 14 mm at 300 s), the
interface coefficient the preset's 500 W/m^2/K, conduction only from the start; run through the
real CLI to full solidification. Prints t_solid per modulus and the log-log slope of t against
M (a least-squares fit), which the rule puts at 2.
"""
import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

CASE = """schema = 1
name = "chvorinov_{tag}"
dim = 2
end_time = 3600.0
[domain]
lower = [0.0, 0.0]
upper = [{a}, {a}]
walls = "box"
wall_layers = {layers}
[sph]
spacing = {dx}
[[fluid]]
material = "a356"
lower = [0.0, 0.0]
upper = [{a}, {a}]
temperature = 700.0
[mould]
material = "silica_sand"
temperature = 20.0
exterior = "adiabatic"
interface_htc = {htc}
[thermal]
heat_only = "from_start"
properties = "{props}"
[output]
heat_frame_interval = 5.0
[render]
enabled = false
"""


def solidification_time(side: float, dx: float, props: str, out: Path, htc="500.0") -> dict:
    case = out / f"square_{side * 1000:.0f}mm.toml"
    layers = int(round(0.03 / dx))
    case.write_text(CASE.format(tag=f"{side * 1000:.0f}mm", a=side, dx=dx, layers=layers,
                                props=props, htc=htc))
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "taichi_cast.cli", "run", str(case), "--out",
                        str(out / case.stem), "--quiet", "--no-render"],
                       capture_output=True, text=True)
    if r.returncode:
        raise RuntimeError(r.stderr)
    from taichi_cast.post.folder import RunFolder
    m = RunFolder(out / case.stem).manifest()
    sol = m["solidification"]
    return {"side_m": side, "modulus_m": side / 4.0,
            "t_solid_s": sol["time_to_full_solidification_s"], "wall_s": time.perf_counter() - t0,
            "status": m["status"], "imbalance": sol["enthalpy"]["imbalance_relative"]}


def slope(rows) -> float:
    M = np.log([r["modulus_m"] for r in rows])
    t = np.log([r["t_solid_s"] for r in rows])
    return float(np.polyfit(M, t, 1)[0])


def figure(path: Path, out: Path):
    """t_solid against M, log-log: perfect contact with constant and tabulated properties, and
    the Al/sand preset's 500 W/m^2/K, with the slope-2 line of the rule."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    runs = [("constant properties, perfect contact", ["--interface", "perfect"], "o"),
            ("tables (c_p, k, f_s of T), perfect contact", ["--interface", "perfect", "--tables"],
             "s"),
            ("constant, interface 500 W/m²K", ["--interface", "500.0"], "^")]
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for k, (label, extra, marker) in enumerate(runs):
        res = main(["--out", str(out / f"set{k}"), "--json"] + extra)
        M = np.array([r["modulus_m"] for r in res["rows"]]) * 1000
        t = np.array([r["t_solid_s"] for r in res["rows"]])
        ax.loglog(M, t, marker, label=f"{label}: slope {res['slope']:.2f}")
        if k == 0:
            ax.loglog(M, t[0] * (M / M[0]) ** 2, "k--", lw=0.8, label="slope 2 (Chvorinov)")
    ax.set_xlabel("modulus M = area / perimeter (mm)")
    ax.set_ylabel("time to full solidification (s)")
    ax.set_title("A356 squares in silica sand (2D, dx = 2 mm)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sides", type=float, nargs="+", default=[0.02, 0.03, 0.045])
    ap.add_argument("--spacing", type=float, default=0.002)
    ap.add_argument("--tables", action="store_true", help="thermal.properties = 'tables'")
    ap.add_argument("--interface", default="500.0",
                    help='interface_htc: W/m^2/K, or "perfect" (default 500, the Al/sand preset)')
    ap.add_argument("--out", default=None)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--figure", default=None, help="run the three sets and plot them here")
    args = ap.parse_args(argv)
    if args.figure:
        return figure(Path(args.figure), Path(args.out or tempfile.mkdtemp()))
    out = Path(args.out or tempfile.mkdtemp())
    out.mkdir(parents=True, exist_ok=True)
    props = "tables" if args.tables else "constant"
    htc = args.interface if args.interface != "perfect" else '"perfect"'
    rows = [solidification_time(a, args.spacing, props, out, htc) for a in args.sides]
    result = {"properties": props, "spacing_m": args.spacing, "interface": args.interface,
              "rows": rows,
              "slope": slope(rows)}
    if args.json:
        print(json.dumps(result))
    else:
        for r in rows:
            print(f"M = {r['modulus_m'] * 1000:6.2f} mm   t_solid = {r['t_solid_s']:8.1f} s   "
                  f"({r['wall_s']:.0f} s to compute; {r['status']})")
        print(f"log-log slope {result['slope']:.3f} (Chvorinov: 2)")
    return result


if __name__ == "__main__":
    main()
