"""Read a run folder and plot a result: the melt's temperature and solid fraction over time from
the saved frames, and the temperature along a line through the casting at the last frame.

    python examples/read_a_run.py renders/solidify_sand_2d [picture.png]

A run folder is plain files (docs/outputs.md): frames/frame_NNNNN.npz (numpy arrays per
particle), run.json and summary.json. RunFolder reads them.
"""
import argparse

import matplotlib
import numpy as np

import taichi_cast as tc

matplotlib.use("Agg")               # no display needed
import matplotlib.pyplot as plt     # noqa: E402

MELT_KINDS = (0, 2)                 # liquid and frozen melt (docs/outputs.md, `kind`)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folder", help="a run folder (taichi-cast run ... --out FOLDER)")
    ap.add_argument("picture", nargs="?",
                    help="where to write the plot (default FOLDER/read_a_run.png)")
    args = ap.parse_args(argv)
    run = tc.RunFolder(args.folder)
    manifest = run.manifest()
    print(f"{manifest['case']}: {manifest['status']}, {run.frame_count()} frames")

    t, T_mean, fs_mean = [], [], []
    for path in run.frames():
        f = run.read_frame(path, ("t", "kind", "T", "fs", "mass"))
        melt = np.isin(f["kind"], MELT_KINDS)
        if not melt.any():              # a pour's first frames: nothing poured yet
            continue
        w = f["mass"][melt]
        t.append(float(f["t"]))
        T_mean.append(np.average(f["T"][melt], weights=w))
        fs_mean.append(np.average(f["fs"][melt], weights=w))

    last = run.frame(-1, ("x", "kind", "T"))
    melt = np.isin(last["kind"], MELT_KINDS)
    x, T = last["x"][melt], last["T"][melt]
    # the particles within one spacing of the casting's mid height (and, in 3D, of its mid
    # plane y = centre), left to right
    dx = run.numbers().spacing
    centre = 0.5 * (x.min(axis=0) + x.max(axis=0))
    mid = centre[-1]
    band = np.abs(x[:, -1] - mid) < dx
    if x.shape[1] == 3:
        band &= np.abs(x[:, 1] - centre[1]) < dx
    order = np.argsort(x[band, 0])

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    a.plot(t, T_mean, color="tab:red", label="mean melt T")
    a.set(xlabel="t (s)", ylabel="T (°C)", title="the melt over time")
    a2 = a.twinx()
    a2.plot(t, 100 * np.asarray(fs_mean), color="tab:green", ls="--", label="solid fraction")
    a2.set_ylabel("solid (%)")
    b.plot(1e3 * x[band, 0][order], T[band][order], ".-", color="tab:red")
    b.set(xlabel="x (mm)", ylabel="T (°C)",
          title=f"across the casting at t = {t[-1]:.4g} s, height {1e3 * mid:.0f} mm")
    for ax in (a, a2, b):
        ax.ticklabel_format(axis="y", useOffset=False)
    fig.tight_layout()
    picture = args.picture or str(run.path / "read_a_run.png")
    fig.savefig(picture, dpi=100)
    print(f"wrote {picture}")
    return picture


if __name__ == "__main__":
    main()
