"""What the temperature-dependent tables and the free surface's heat loss (issue 19's defaults)
change in the bundled castings: each case run to the end twice through the real CLI, once as
before (`thermal.properties = "constant"`, `thermal.free_surface_loss = false`) and once with the
defaults, `--no-render`, one after the other.

    python benchmarks/property_defaults.py [CASE ...] [--out renders/property_defaults]

Prints a Markdown table (solid after, where last, the share of the melt's heat that left through
its free surface, enthalpy balance, wall time) and writes the figures as JSON beside the runs;
`--tabulate` reads runs already made.
"""
import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
CASES = ["solidify_sand_2d", "crucible_cup", "step_plate", "solidify_die_3d",
         "step_plate_pour_2d", "thin_lid_shot_2d"]
BEFORE = ["--set", 'thermal.properties="constant"', "--set", "thermal.free_surface_loss=false"]


def run(case: str, out: Path, extra: list[str]) -> float:
    """The case through the CLI into `out`; the wall time of the whole command, s."""
    cmd = [sys.executable, "-m", "taichi_cast.cli", "run", str(ROOT / "moulds" / f"{case}.toml"),
           "--out", str(out), "--no-render", "--overwrite", *extra]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{case}: {' '.join(cmd)} failed:\n{proc.stderr[-2000:]}")
    (out / "command_wall_s.txt").write_text(f"{wall:.2f}\n")
    return wall


def melt_heat(out: Path) -> float:
    """What the melt gave up from the first frame to the last, J (per m of depth in 2D):
    sum of m (H(T_first) - H(T_last)) with the run's own H(T) laws, the poured particles from
    the inlet's temperature."""
    from taichi_cast.case import load_case
    from taichi_cast.case.materials import enthalpy, material_law
    from taichi_cast.kinds import WALL
    from taichi_cast.post.folder import RunFolder
    case = load_case(RunFolder(out).resolved_case_path)
    tables = case.thermal.properties == "tables"
    # the melts' laws in the solver's material order (setup/resolve.resolve_materials)
    laws = [material_law(m, tables) for m in case.fluid_materials()]
    folder = RunFolder(out)
    last = folder.frame(-1, keys=("kind", "T", "mass", "material"))
    first = folder.frame(0, keys=("kind", "T"))
    melt = last["kind"] != WALL
    n0 = len(first["T"])
    T0 = np.full(len(last["T"]), np.nan)
    T0[:n0] = first["T"]
    if case.inlet is not None:
        T0[n0:] = case.inlet.temperature
    T0[:n0][first["kind"] == WALL] = np.nan
    heat = 0.0
    for k, law in enumerate(laws):
        sel = melt & (last["material"] == k) & np.isfinite(T0)
        heat += float(np.sum(last["mass"][sel].astype(np.float64) * (
            enthalpy(law, T0[sel]) - enthalpy(law, last["T"][sel].astype(np.float64)))))
    return heat


def measure(out: Path) -> dict:
    from taichi_cast.post.folder import RunFolder
    summary, info = RunFolder(out).summary(), RunFolder(out).manifest()
    sol = info["solidification"]
    enth = sol["enthalpy"]
    feeding = info.get("feeding") or {}
    heat = melt_heat(out)
    wall_file = out / "command_wall_s.txt"
    return {
        "status": summary["status"],
        "solid_after_s": summary["time_to_full_solidification_s"],
        "simulated_s": summary["simulated_s"],
        "last_at_mm": ([round(1000 * v, 1) for v in sol["last_to_freeze"]["centroid_m"]]
                       if "last_to_freeze" in sol else None),
        "porosity_m3": feeding.get("porosity_m3") if feeding.get("analysed") else None,
        "melt_heat_J": heat,
        "free_surface_J": -enth["through_free_surface_J"],
        "free_surface_share": -enth["through_free_surface_J"] / heat if heat > 0 else 0.0,
        "imbalance_relative": enth["imbalance_relative"],
        "imbalance_of_melt_heat": enth["imbalance_J"] / heat if heat > 0 else None,
        "wall_s": float(wall_file.read_text()) if wall_file.exists() else info["wall_s"],
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*", default=CASES)
    ap.add_argument("--out", type=Path, default=ROOT / "renders" / "property_defaults")
    ap.add_argument("--tabulate", action="store_true",
                    help="only read the runs already in --out and print the table")
    args = ap.parse_args(argv)
    rows = {}
    for case in args.cases:
        pair = {"before": (args.out / f"{case}_constant", BEFORE),
                "defaults": (args.out / f"{case}_tables", [])}
        if not args.tabulate:
            for out, extra in pair.values():
                run(case, out, extra)
        rows[case] = {k: measure(out) for k, (out, _) in pair.items()}
        print(case, json.dumps(rows[case]), flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "property_defaults.json").write_text(json.dumps(rows, indent=1))

    def solid(r):
        return (f"{r['solid_after_s']:.1f} s" if r["solid_after_s"] is not None
                else f"not solid at {r['simulated_s']:.0f} s ({r['status']})")
    print("\n| case | solid after: constant, no loss | tables + free-surface loss | ratio "
          "| last to freeze (mm): constant / tables | through the free surface, of the melt's heat "
          "| enthalpy imbalance, of the total / of the melt's heat | wall time (constant / tables) |")
    print("|---|---|---|---|---|---|---|---|")
    for case, r in rows.items():
        b, d = r["before"], r["defaults"]
        ratio = (f"{d['solid_after_s'] / b['solid_after_s']:.2f}"
                 if b["solid_after_s"] and d["solid_after_s"] else "—")
        print(f"| `{case}` | {solid(b)} | {solid(d)} | {ratio} "
              f"| {b['last_at_mm']} / {d['last_at_mm']} | {100 * d['free_surface_share']:.1f} % "
              f"| {d['imbalance_relative']:.1e} / {d['imbalance_of_melt_heat']:.1e} "
              f"| {b['wall_s']:.0f} / {d['wall_s']:.0f} s |")


if __name__ == "__main__":
    main()
