"""The README's feeding pair: the plate without and with its riser, side by side.

    python benchmarks/plot_feeding.py renders/feeding_plate_2d renders/feeding_plate_riser_2d \\
        --out docs/feeding_pair.png

Each row is one run folder after its feeding analysis (taichi-cast run writes it): the shrinkage
porosity with the pipe, and the Niyama map with Niyama < 1 (K s)^0.5/mm marked, titled with the
numbers of run.json's `feeding`; the porosity in the casting (below `--plate-top`, the plate's
top, m) is measured from the last frame's per-particle porosity.
"""
import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from taichi_cast.kinds import MELT_KINDS  # noqa: E402
from taichi_cast.post.folder import RunFolder  # noqa: E402
from taichi_cast.post.results import porosity_panels  # noqa: E402


def in_casting(run: RunFolder, plate_top: float) -> float:
    """Porosity volume (m3 per m of depth in 2D) of the melt below plate_top."""
    last = run.frame(-1)
    from taichi_cast.analysis.feeding import materials_of_run
    mats = materials_of_run(run)
    melt = np.isin(last["kind"], MELT_KINDS) & (last["x"][:, -1] < plate_top)
    v = last["mass"] / mats.density[last["material"]]
    return float(np.sum(last["porosity"][melt] * v[melt]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="run folders, one row each")
    ap.add_argument("--out", default="docs/feeding_pair.png")
    ap.add_argument("--plate-top", type=float, default=0.020)
    args = ap.parse_args(argv)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(args.runs), 2, figsize=(13, 3.6 * len(args.runs)),
                             squeeze=False)
    for row, path in zip(axes, args.runs):
        run = RunFolder(path)
        m = run.manifest()
        r = m["feeding"]
        porosity_panels(run, row[0], row[1], fig, size=6.0)
        cast = in_casting(run, args.plate_top)
        depth = f", pipe {r['pipe_m3'] * 1e4:.3g} cm², {r['pipe_depth_m'] * 1e3:.3g} mm deep" \
            if r["pipe_depth_m"] else ", no pipe"
        row[0].set_title(f"{m['case']}: porosity {r['porosity_m3'] * 1e4:.3g} cm² "
                         f"({cast * 1e4:.3g} in the plate){depth}", fontsize=9)
        print(f"{m['case']}: shrinkage {r['shrinkage_m3'] * 1e4:.4g} cm2, porosity "
              f"{r['porosity_m3'] * 1e4:.4g} (macro {r['macro_porosity_m3'] * 1e4:.4g}, in the "
              f"plate {cast * 1e4:.4g}), pipe {r['pipe_m3'] * 1e4:.4g} cm2 "
              f"depth {r['pipe_depth_m'] and r['pipe_depth_m'] * 1e3} mm, balance "
              f"{r['balance']['relative_error']:.2g}, solid at "
              f"{m['solidification'].get('time_to_full_solidification_s')} s, wall "
              f"{m['wall_s']:.0f} s")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
