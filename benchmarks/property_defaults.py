"""What the temperature-dependent tables and the free surface's heat loss (issue 19's defaults)
change in the bundled castings: each case run to the end twice through the real CLI, once as
before (`thermal.properties = "constant"`, `thermal.free_surface_loss = false`) and once with the
defaults, `--no-render`, one after the other.

    python benchmarks/property_defaults.py [CASE ...] [--out renders/property_defaults]

Prints a Markdown table (solid after, where last, porosity, the free surface's share of the heat,
enthalpy balance, wall time) and writes it with the figures as JSON beside the runs.
"""
import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CASES = ["solidify_sand_2d", "crucible_cup", "step_plate", "solidify_die_3d",
         "step_plate_pour_2d", "thin_lid_shot_2d"]
BEFORE = ["--set", 'thermal.properties="constant"', "--set", "thermal.free_surface_loss=false"]


def run(case: str, out: Path, extra: list[str]) -> dict:
    cmd = [sys.executable, "-m", "taichi_cast.cli", "run", str(ROOT / "moulds" / f"{case}.toml"),
           "--out", str(out), "--no-render", "--overwrite", *extra]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{case}: {' '.join(cmd)} failed:\n{proc.stderr[-2000:]}")
    summary = json.loads((out / "summary.json").read_text())
    info = json.loads((out / "run.json").read_text())
    sol = info["solidification"]
    enth = sol["enthalpy"]
    given_up = enth["initial_J"] - enth["now_J"]
    feeding = info.get("feeding") or {}
    return {
        "status": summary["status"],
        "solid_after_s": summary["time_to_full_solidification_s"],
        "simulated_s": summary["simulated_s"],
        "last_at_mm": ([round(1000 * v, 1) for v in sol["last_to_freeze"]["centroid_m"]]
                       if "last_to_freeze" in sol else None),
        "porosity_m3": feeding.get("porosity_m3") if feeding.get("analysed") else None,
        "free_surface_share": (-enth["through_free_surface_J"] / given_up
                               if given_up > 0 else 0.0),
        "imbalance_relative": enth["imbalance_relative"],
        "wall_s": wall,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*", default=CASES)
    ap.add_argument("--out", type=Path, default=ROOT / "renders" / "property_defaults")
    args = ap.parse_args(argv)
    rows = {}
    for case in args.cases:
        rows[case] = {"before": run(case, args.out / f"{case}_constant", BEFORE),
                      "defaults": run(case, args.out / f"{case}_tables", [])}
        print(case, json.dumps(rows[case]), flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "property_defaults.json").write_text(json.dumps(rows, indent=1))

    def solid(r):
        return (f"{r['solid_after_s']:.1f} s" if r["solid_after_s"] is not None
                else f"not solid at {r['simulated_s']:.0f} s ({r['status']})")
    print("\n| case | solid after: constant, no loss | tables + free-surface loss | ratio "
          "| last to freeze (mm): constant / tables | free surface's share of the heat "
          "| enthalpy balance | wall time (constant / tables) |")
    print("|---|---|---|---|---|---|---|---|")
    for case, r in rows.items():
        b, d = r["before"], r["defaults"]
        ratio = (f"{d['solid_after_s'] / b['solid_after_s']:.2f}"
                 if b["solid_after_s"] and d["solid_after_s"] else "—")
        print(f"| `{case}` | {solid(b)} | {solid(d)} | {ratio} "
              f"| {b['last_at_mm']} / {d['last_at_mm']} | {100 * d['free_surface_share']:.1f} % "
              f"| {d['imbalance_relative']:.1e} | {b['wall_s']:.0f} / {d['wall_s']:.0f} s |")


if __name__ == "__main__":
    main()
