"""The thin-wall pour (issue 31): which wall fills first and how far, with and without surface
tension. Reads run folders of moulds/thin_walls_2d.toml and prints the table of
docs/validation.md ("Surface tension", a thin-wall pour).

    taichi-cast run moulds/thin_walls_2d.toml --no-render --out renders/thin_walls_off
    taichi-cast run moulds/thin_walls_2d.toml --no-render --out renders/thin_walls_on \\
        --set sph.surface_tension=true
    python benchmarks/thin_walls.py renders/thin_walls_off renders/thin_walls_on \\
        [--figure docs/thin_walls.png]

For each wall (the 6 mm one at x = 12..18 mm, the 3 mm one at x = 83.5..86.5 mm, both z = 8..58
mm above the runner) and each frame: the melt in it as a share of the wall's own volume, and its
highest particle. Reported: when the melt first enters, when it first holds 50 % and 95 % of the
wall, the share at the end of the flow stage, and the run's fill and defect verdicts.
"""
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from taichi_cast.kinds import FLUID, FROZEN, WALL  # noqa: E402
from taichi_cast.post.folder import RunFolder  # noqa: E402

RUNNER_TOP = 0.008
WALL_TOP = 0.058
WALLS = {"6 mm": (0.012, 0.018), "3 mm": (0.0835, 0.0865)}


def wall_histories(run_dir):
    """Per wall: times, the melt's share of the wall's volume, its highest particle (m)."""
    run = RunFolder(run_dir)
    dx = run.resolved_case()["sph"]["spacing"]
    times, share, top = [], {k: [] for k in WALLS}, {k: [] for k in WALLS}
    for path in run.frames():
        f = run.read_frame(path, ("t", "x", "kind"))
        t, x, kind = float(f["t"]), f["x"], f["kind"]
        melt = (kind == FLUID) | (kind == FROZEN)
        times.append(t)
        for name, (lo, hi) in WALLS.items():
            inside = melt & (x[:, 0] > lo) & (x[:, 0] < hi) & (x[:, 1] > RUNNER_TOP)
            share[name].append(inside.sum() * dx * dx / ((hi - lo) * (WALL_TOP - RUNNER_TOP)))
            top[name].append(float(x[inside, 1].max()) if inside.any() else RUNNER_TOP)
    return np.array(times), {k: np.array(v) for k, v in share.items()}, \
        {k: np.array(v) for k, v in top.items()}


def surface_tension(run):
    return "on" if run.resolved_case()["sph"]["surface_tension"] else "off"


def first_time(times, values, level):
    hit = np.nonzero(values >= level)[0]
    return f"{times[hit[0]]:.2f}" if len(hit) else "never"


def report(run_dir):
    """The table's rows for one run folder and a line of its verdicts (a run killed before its
    end may have no run.json: its rows come from the frames it wrote, and the line says so)."""
    run = RunFolder(run_dir)
    manifest = run.manifest() if run.manifest_path.is_file() else None
    times, share, _ = wall_histories(run_dir)
    flow_end = times[-1]
    if manifest:
        flow_end = manifest["solidification"].get("heat_only_since_s") or times[-1]
    at_end = np.searchsorted(times, flow_end, side="right") - 1
    st = surface_tension(run)
    rows = []
    for name in WALLS:
        rows.append(f"| {st} | {name} | {first_time(times, share[name], 1e-9)} "
                    f"| {first_time(times, share[name], 0.5)} "
                    f"| {first_time(times, share[name], 0.95)} "
                    f"| {share[name][at_end]:.3f} (t = {times[at_end]:.2f} s) "
                    f"| {share[name].max():.3f} |")
    if manifest is None:
        return rows, f"{st}: {run_dir} stopped at t = {times[-1]:.2f} s (no run.json)"
    defects = manifest.get("defects", {})
    verdict = {k: defects.get(k, {}).get("flag") for k in ("misrun", "cold_shut", "entrapment")}
    fill = manifest["fill"]
    return rows, (f"{st}: {manifest['status']}; filled {fill['fill_fraction']:.3f} at "
                  f"{fill['fill_time_s']} s, flow to {flow_end:.2f} s; {verdict}")


def figure(dirs, picture, times=(0.2, 0.3, 0.45, 0.6)):
    """The runs' melt at a few times, one row each (melt blue, frozen grey, mould light grey)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(dirs), len(times), figsize=(3.2 * len(times), 3.4 * len(dirs)),
                             squeeze=False)
    for row, d in zip(axes, dirs):
        run = RunFolder(d)
        st = surface_tension(run)
        frame_times = run.frame_times()
        for ax, t in zip(row, times):
            k = int(np.argmin(np.abs(frame_times - t)))
            f = run.frame(k, ("x", "kind"))
            for kind, colour in ((FLUID, "tab:blue"), (FROZEN, "0.5"), (WALL, "0.85")):
                pick = f["kind"] == kind
                ax.scatter(f["x"][pick, 0] * 1e3, f["x"][pick, 1] * 1e3, s=0.3, c=colour,
                           linewidths=0)
            ax.set_title(f"surface tension {st}, t = {frame_times[k]:.2f} s", fontsize=9)
            ax.set_aspect("equal")
            ax.set_xlim(0, 100)
            ax.set_ylim(-8, 92)
            ax.tick_params(labelsize=7)
    fig.tight_layout()
    fig.savefig(picture, dpi=130)
    print(f"wrote {picture}")


def main(args):
    picture = None
    if "--figure" in args:
        at = args.index("--figure")
        picture = args[at + 1]
        args = args[:at] + args[at + 2:]
    dirs = args
    if not dirs:
        print(__doc__)
        return 2
    print("| surface tension | wall | melt enters (s) | 50 % (s) | 95 % (s) | share at the flow's "
          "end | most |")
    print("|---|---|---|---|---|---|---|")
    notes = []
    for d in dirs:
        rows, note = report(d)
        print("\n".join(rows))
        notes.append(note)
    print()
    print("\n".join(notes))
    if picture:
        figure(dirs, picture)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
