"""Pour a part from its STL: write the case `taichi-cast case` would (spacing, gating, pour,
mould), run it, and print what the run reports.

    python examples/pour_a_part.py                          # the bundled bearing block
    python examples/pour_a_part.py my_part.stl --particles 4000 --out renders/my_part

The run goes on until the casting is solid (tens of minutes for a real part on 2 cores);
--end-time stops it earlier, --no-render skips the videos. Every step has a command of its own:
`taichi-cast case`, `taichi-cast run`.
"""
import argparse
from pathlib import Path

import taichi_cast as tc

BUNDLED = Path(__file__).resolve().parents[1] / "moulds" / "bearing_block.stl"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("stl", nargs="?", default=str(BUNDLED), help="the part, as CAD exports it")
    ap.add_argument("--units", default="mm", help="the STL's length unit (CAD: mm)")
    ap.add_argument("--particles", type=int, default=8000, help="particles in the part")
    ap.add_argument("--out", default="renders/my_part", help="the run folder")
    ap.add_argument("--end-time", type=float, default=None, help="stop at this time (s)")
    ap.add_argument("--no-render", action="store_true", help="no videos or pictures")
    args = ap.parse_args(argv)

    # 1. the case, written beside the run folder: a plain, commented TOML file to edit
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    facts = tc.case_for_part(args.stl, out.with_suffix(".toml"), units=args.units,
                             particles=args.particles)
    print(f"{facts['case']}: {facts['mass_kg']:.3g} kg at {facts['spacing_m'] * 1e3:.3g} mm "
          f"spacing, poured in about {facts['expected_fill_time_s']:.3g} s")
    for warning in facts["warnings"]:
        print("  warning:", warning)

    # 2. the run: frames, videos, result maps and run.json in the folder
    case = tc.load_case(facts["case"])
    run = tc.run_case(case, out, end_time=args.end_time, overwrite=True,
                      render=not args.no_render)

    # 3. what it reports (run.json holds everything; docs/outputs.md lists it)
    fill = run["fill"]
    print(f"{run['status']}: {100 * fill['fill_fraction_by_mass']:.1f} % of the cavity filled "
          f"by mass, {fill.get('mass_poured_kg', 0.0):.3g} kg poured, "
          f"{run['simulated_time']:.3g} s simulated in {run['wall_s']:.0f} s")
    solid = run["solidification"].get("time_to_full_solidification_s")
    if solid is not None:
        print(f"all solid at {solid:.4g} s; the maps: {tc.RunFolder(out).result_maps_picture}")
    return run


if __name__ == "__main__":
    main()
