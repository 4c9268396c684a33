"""What if the melt were poured hotter or colder? The demo case run at three pour temperatures,
one after another in this process, and a table of what changes.

    python examples/what_if_pour_temperature.py                  # 680, 700, 740 C, to all solid
    python examples/what_if_pour_temperature.py --quick          # a smoke check in seconds

`taichi-cast sweep CASE --vary melt.temperature=680,700,740` does the same in parallel
processes (or on a Dask cluster) with a montage of the variants; a script is the place for a
study the command line does not cover.
"""
import argparse
from pathlib import Path

import taichi_cast as tc

DEMO = Path(__file__).resolve().parents[1] / "moulds" / "solidify_sand_2d.toml"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", default=str(DEMO))
    ap.add_argument("--temperatures", default="680,700,740", help="pour temperatures, C")
    ap.add_argument("--out", default="renders/what_if_pour_temperature")
    ap.add_argument("--quick", action="store_true", help="twice the spacing, a short end time")
    args = ap.parse_args(argv)

    rows = []
    for T in (float(v) for v in args.temperatures.split(",")):
        # any case key can be changed the way --set does it
        case = tc.load_case(args.case, [f"fluid[0].temperature={T}"])
        if args.quick:
            case = tc.quick_case(case)
        run = tc.run_case(case, Path(args.out) / f"T{T:g}", overwrite=True, quiet=True,
                          render=False)
        sol = run["solidification"]
        rows.append((T, sol.get("time_to_full_solidification_s"),
                     sol["melt_temperature"]["min"], run["status"]))

    print(f"{'pour T (C)':>10} {'all solid at (s)':>17} {'coldest melt (C)':>17}  status")
    for T, t_solid, T_min, status in rows:
        solid = f"{t_solid:.4g}" if t_solid is not None else "not yet"
        print(f"{T:>10g} {solid:>17} {T_min:>17.1f}  {status}")
    return rows


if __name__ == "__main__":
    main()
