"""How much more viscous the numerics make the melt, per shipped case (issue 15, item 1).

Runs every shipped case that has a flow stage at its own (full) resolution through the real CLI
for its first `--end-time` simulated seconds (or its end time if shorter), once at the defaults
(the melt's own viscosity plus the Smagorinsky eddy viscosity) and once with the numerics of
before (Monaghan alpha = 0.02 added as an equivalent viscosity, no turbulence model), and prints
run.json's `numerics.viscosity_ratio` (mean, p95, max of (numerical + turbulent viscosity) /
physical viscosity over every liquid particle at every frame of the flow stage) side by side.
The old ratio depends on the flow only through solidification (Krieger-Dougherty raises the
physical part), so its runs are short (`--old-end-time`).

Cases that are filled instantly and cool without flow (thermal.heat_only = 'from_start') have no
flow stage: they are listed with the equivalent ratio mu_art / mu the old alpha would have given.

    python benchmarks/viscosity_ratios.py                       (every case, about 20 minutes)
    python benchmarks/viscosity_ratios.py --cases dambreak_2d gravity_plate --end-time 0.1
"""
import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from taichi_cast.case import load_case  # noqa: E402
from taichi_cast.post.folder import RunFolder  # noqa: E402
from taichi_cast.setup.resolve import prepare, resolve  # noqa: E402

OLD = ["sph.artificial_viscosity=0.02", "sph.turbulence=none"]


def run(case_path: Path, out: Path, end_time: float, sets: list[str]) -> tuple[dict, str, float]:
    cmd = [sys.executable, "-m", "taichi_cast.cli", "run", str(case_path), "--no-render",
           "--quiet", "--overwrite", "--out", str(out), "--end-time", str(end_time)]
    for s in sets:
        cmd += ["--set", s]
    start = time.perf_counter()
    subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - start
    info = RunFolder(out).manifest()
    return info["numerics"]["viscosity_ratio"], info["status"], wall


def fmt(r: dict) -> str:
    if not r or r.get("mean") is None:
        return "           -"
    return f"{r['mean']:7.3g} {r['p95']:7.3g} {r['max']:7.3g}"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="*", help="case names (default: every moulds/*.toml)")
    ap.add_argument("--end-time", type=float, default=0.2, help="simulated s at the defaults")
    ap.add_argument("--old-end-time", type=float, default=0.01, help="simulated s, old numerics")
    ap.add_argument("--json", type=Path, help="write the table as JSON here")
    args = ap.parse_args()
    paths = sorted((ROOT / "moulds").glob("*.toml"))
    if args.cases:
        paths = [p for p in paths if p.stem in args.cases]
    rows = {}
    print(f"{'case':20s} {'old: mean     p95     max':>26s}   {'now: mean     p95     max':>26s}"
          f"  t_end   status (wall s)")
    with tempfile.TemporaryDirectory() as tmp:
        for path in paths:
            case = load_case(path)
            if case.thermal.enabled and case.thermal.heat_only == "from_start":
                # the equivalent viscosity the old alpha gives, as resolve computes it
                mt = resolve(prepare(load_case(path, OLD))[0]).materials
                ratio = float(mt.mu_art[0] / mt.mu[0])
                rows[path.stem] = {"old": {"mean": ratio, "p95": ratio, "max": ratio},
                                   "now": None, "status": "no flow stage (heat only from the start)"}
                print(f"{path.stem:20s} {fmt(rows[path.stem]['old'])}   {fmt(None):>26s}"
                      f"      -   no flow stage")
                continue
            end = min(args.end_time, case.end_time)
            old, _, _ = run(path, Path(tmp) / "old", min(args.old_end_time, end), OLD)
            now, status, wall = run(path, Path(tmp) / "now", end, [])
            rows[path.stem] = {"old": old, "now": now, "end_time": end, "status": status,
                               "wall_s": wall}
            print(f"{path.stem:20s} {fmt(old)}   {fmt(now)}  {end:5.3g}   {status[:30]} "
                  f"({wall:.0f})", flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
