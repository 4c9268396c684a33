"""ms per 1280 x 720 surface frame at each bundled 3D case's own size: the melt reconstructed
(post/surface.py) and drawn with its mould cut open, as `taichi-cast run` draws it.

    python benchmarks/surface_frames.py [--cases gravity_plate bearing_block ...] [--out DIR]

Each case is set up through the real CLI (`taichi-cast run CASE --end-time 1e-4 --no-render`,
the mould from its cache), then its melt is the case's at the start, or, for a pour, the whole
cavity full (the cavity lattice's cells in fill_map.npz at the pour temperature): the most melt
its frames will hold. One frame compiles, three are timed; the particle style beside it.
Prints one table row per case (markdown), and the 'auto' choice it leads to.
"""
import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
CASES = ("dambreak_3d", "crucible_cup", "solidify_die_3d", "plate_casting", "step_plate",
         "thin_lid", "gravity_plate", "bearing_block")


def frame_of(case_name: str, out: Path) -> tuple[dict, dict]:
    from taichi_cast.kinds import FLUID, WALL
    from taichi_cast.post.folder import RunFolder
    r = subprocess.run([sys.executable, "-m", "taichi_cast.cli", "run",
                        str(ROOT / "moulds" / f"{case_name}.toml"), "--out", str(out),
                        "--end-time", "1e-4", "--no-render", "--quiet"],
                       capture_output=True, text=True)
    if r.returncode:
        raise RuntimeError(r.stderr)
    run = RunFolder(out)
    case = run.resolved_case()
    snap = run.frame(0)
    if case.get("inlet"):
        fm = run.fill_map()
        cells = np.argwhere(fm["cavity"])
        melt = fm["origin"] + (cells + 0.5) * fm["dx"]
        wall = snap["kind"] == WALL
        T_pour = float(case["inlet"]["temperature"])
        snap = {"x": np.concatenate([snap["x"][wall], melt]),
                "kind": np.concatenate([snap["kind"][wall],
                                        np.full(len(melt), FLUID, snap["kind"].dtype)]),
                "T": np.concatenate([snap["T"][wall], np.full(len(melt), T_pour)]),
                "fs": np.zeros(wall.sum() + len(melt)), "v": np.zeros((wall.sum() + len(melt), 3))}
    return case, snap


def measure(case: dict, snap: dict, size=(1280, 720), frames: int = 3) -> dict:
    from taichi_cast.kinds import MELT_KINDS
    from taichi_cast.post.colours import CMAPS, colour_map
    from taichi_cast.post.folder import ResolvedNumbers
    from taichi_cast.post.pictures import render_snapshot
    from taichi_cast.post.render import Renderer, camera_preset, lift
    pts = lift(snap["x"])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    cam = camera_preset("iso", lo, hi, size[0] / size[1])
    lut = colour_map(CMAPS["temperature"])
    scale = (float(np.min(snap["T"])), float(np.max(snap["T"])) + 1.0)
    ren = Renderer(size[0], size[1], len(pts))
    dx = ResolvedNumbers.of(case).spacing
    out = {"melt": int(np.isin(snap["kind"], MELT_KINDS).sum()), "all": len(pts)}
    for style in ("particles", "surface"):
        args = (ren, snap, "temperature", scale, lut, cam, 0.5 * dx)
        kw = dict(centre=0.5 * (lo + hi), style=style,
                  smoothing_ratio=float(case["sph"]["smoothing_ratio"]))
        render_snapshot(*args, **kw)                      # compiles
        timings = {}
        t0 = time.perf_counter()
        for _ in range(frames):
            render_snapshot(*args, timings=timings, **kw)
        out[style] = {"ms": 1000 * (time.perf_counter() - t0) / frames,
                      "reconstruct_ms": 1000 * timings["reconstruct_s"] / frames,
                      "draw_ms": 1000 * timings["draw_s"] / frames}
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", nargs="+", default=list(CASES))
    ap.add_argument("--out", default=None, help="keep the set-up runs here")
    args = ap.parse_args()
    from taichi_cast.post.pictures import SURFACE_BUDGET_S
    base = Path(args.out) if args.out else Path(tempfile.mkdtemp())
    print("| case | melt particles | all particles | particles style ms | surface: "
          "reconstruction ms | drawing ms | in all ms | auto |")
    print("|---|---|---|---|---|---|---|---|")
    for name in args.cases:
        case, snap = frame_of(name, base / name)
        m = measure(case, snap)
        s = m["surface"]
        auto = "surface" if s["ms"] / 1000 <= SURFACE_BUDGET_S else "particles"
        print(f"| {name} | {m['melt']:,} | {m['all']:,} | {m['particles']['ms']:.0f} | "
              f"{s['reconstruct_ms']:.0f} | {s['draw_ms']:.0f} | {s['ms']:.0f} | {auto} |",
              flush=True)


if __name__ == "__main__":
    main()
