"""Running a case to disk: frames, resolved case and the run manifest.

Layout of an output folder (a contract other scripts rely on):
    DIR/frames/frame_00000.npz ...  t, x, v, rho, p, T, H, fs, kind, material, mass, t_frozen,
                                    t_solid, cooling_rate, thermal_gradient, niyama
                                    (see Simulation.snapshot)
    DIR/fill_map.npz                the cavity lattice (origin, dx, cavity mask) and the time each
                                    cavity cell first held melt (arrival, -1 never)
    DIR/case.resolved.toml          the case with every default and derived value filled in
    DIR/run.json                    versions, arch, particle counts, steps, timings, status, the
                                    stages (flow / heat-only), the solidification, fill, outflow
                                    and defect summaries
    DIR/summary.json                the headline numbers: fill time and fraction, solidification
                                    time, defect flags with where, particles, steps, wall time
    DIR/<mode>.mp4, DIR/png_<mode>/ the [render] videos and frames (renderer.py), one per mode
    DIR/paraview/                   melt and mould VTU series with .pvd indexes (paraview.py)
Files are written to a temporary name and renamed, so a file that exists is complete.
"""
from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from . import __version__
from .case import Case, dump_case
from .errors import InstabilityError, TaichiCastError
from .results import history_row


def _atomic_write_bytes(path: Path, data: bytes):
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
    os.replace(tmp, path)


def write_frame(path: Path, snap: dict):
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez(tmp, **snap)
    os.replace(tmp, path)


def versions() -> dict:
    import taichi as ti
    return {"taichi_cast": __version__, "taichi": ".".join(map(str, ti.__version__)),
            "numpy": np.__version__, "python": platform.python_version(),
            "platform": platform.platform()}


def resolved_case(case: Case, sim) -> Case:
    r = sim.res
    sph = case.sph.model_copy(update={"sound_speed": r.sound_speed,
                                      "max_expected_speed": r.max_expected_speed})
    update = {"sph": sph, "gravity": list(r.gravity)}
    if sim.mould_sample is not None:
        # the domain stays derived from the STL; the layers it was sampled with are recorded
        update["mould"] = case.mould.model_copy(update={"wall_layers": r.wall_layers,
                                                        "thickness": None})
    else:
        update["domain"] = case.domain.model_copy(update={"wall_layers": r.wall_layers})
    return case.model_copy(update=update)


QUICK_SPACING_FACTOR = 2.0
QUICK_FLOW_TIME = 0.05      # s
QUICK_HEAT_TIME = 2.0       # s, for cases that start in the heat-only stage


def quick_case(case: Case) -> Case:
    """The case as a smoke check (`--quick`): twice the spacing (1/4 or 1/8 of the particles, and
    steps twice as long) and a short end time, with at least three frames; everything is still
    written. Meant for tests and for trying a case out, not for results."""
    from_start = case.thermal.enabled and case.thermal.heat_only == "from_start"
    end = min(case.end_time, QUICK_HEAT_TIME if from_start else QUICK_FLOW_TIME)
    sph = case.sph.model_copy(update={"spacing": case.sph.spacing * QUICK_SPACING_FACTOR})
    output = case.output.model_copy(update={
        "fps": max(case.output.fps, 3.0 / end),
        "heat_frame_interval": min(case.output.heat_frame_interval, end / 3.0)})
    return case.model_copy(update={"sph": sph, "end_time": end, "output": output,
                                   "name": case.name})


def summary(manifest: dict) -> dict:
    """The headline numbers of a run, from its manifest (run.json has the detail)."""
    fill = manifest.get("fill", {})
    sol = manifest.get("solidification", {})
    d = manifest.get("defects", {})
    out = manifest.get("outflow", {})
    flags = {k: d[k]["flag"] for k in ("misrun", "cold_shut", "entrapment") if k in d}
    return {
        "case": manifest["case"], "status": manifest["status"],
        "fill_time_s": fill.get("fill_time_s"), "filled_fraction": fill.get("fill_fraction"),
        "filled_by": fill.get("filled_by"),
        "mass_poured_kg": fill.get("mass_poured_kg"),
        "time_to_full_solidification_s": sol.get("time_to_full_solidification_s"),
        "min_melt_temperature_C": (sol.get("melt_temperature") or {}).get("min"),
        "defect_flags": flags,
        "defects": d,
        "outflow_kg": {k: v["mass_kg"] for k, v in out.items()},
        "particles": manifest["particles"], "steps": manifest["steps"],
        "simulated_s": manifest["simulated_time"], "wall_s": manifest["wall_s"],
    }


def render_outputs(case: Case, out: Path, arch: str = "cpu", quiet: bool = False) -> dict:
    """The case's [render]: one video (and PNGs) per colour mode and the ParaView series, from
    the frames just written; timings and file sizes for run.json."""
    from .renderer import render_run
    r = case.render
    done = {"videos": {}, "paraview": None}
    t0 = time.perf_counter()
    camera = r.camera
    if camera == "custom":
        from .renderer import Camera
        camera = Camera(eye=tuple(r.eye), target=tuple(r.target), up=tuple(r.up),
                        fov_deg=r.fov_deg)
    for mode in dict.fromkeys(r.modes):
        info = render_run(out, mode, camera=camera, size=tuple(r.size), fps=r.fps, png=r.png,
                          arch=arch, clip=r.clip)
        info["bytes"] = os.path.getsize(info["video"])
        done["videos"][mode] = info
        if not quiet:
            print(f"taichi-cast: {info['video']}: {info['frames']} frames, "
                  f"{info['ms_per_frame']:.0f} ms per frame", file=sys.stderr)
    from .results import history_plot, result_maps, solidification_view
    done["pictures"] = [result_maps(out), history_plot(out)]
    view = solidification_view(out, size=tuple(r.size), arch=arch)
    if view:
        done["pictures"].append(view)
    if r.paraview:
        from .paraview import export_run
        t1 = time.perf_counter()
        info = export_run(out)
        info["seconds"] = time.perf_counter() - t1
        info["bytes"] = sum(p.stat().st_size for p in Path(info["folder"]).iterdir())
        done["paraview"] = info
    done["seconds"] = time.perf_counter() - t0
    return done


def run_case(case: Case, out: str | Path, arch: str = "cpu", end_time: float | None = None,
             quiet: bool = False, overwrite: bool = True, mould_cache: bool = True,
             render: bool = True) -> dict:
    """Simulate `case` and write frames, case.resolved.toml and run.json into `out`."""
    from .simulation import KIND_NAMES, Simulation  # imports taichi; keep the CLI's --help fast

    out = Path(out)
    frames_dir = out / "frames"
    try:
        frames_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise TaichiCastError(f"cannot create the output folder '{out}': {err.strerror}. "
                              f"Choose another --out.") from None
    for old in frames_dir.glob("frame_*.npz"):
        old.unlink()
    end = case.end_time if end_time is None else end_time
    t_setup = time.perf_counter()
    sim = Simulation(case, arch=arch, mould_cache=mould_cache,
                     log=None if quiet else (lambda msg: print(msg, file=sys.stderr)))
    setup_s = time.perf_counter() - t_setup
    _atomic_write_bytes(out / "case.resolved.toml",
                        dump_case(resolved_case(case, sim)).encode())

    manifest = {
        "case": case.name, "status": "running", "arch": arch, "versions": versions(),
        "particles": sim.counts(), "materials": sim.material_names,
        "kind_codes": {str(k): name for k, name in KIND_NAMES.items()},
        "resolved": {"h0": sim.res.h0, "support_radius": sim.res.support,
                     "sound_speed": sim.res.sound_speed, "wall_layers": sim.res.wall_layers,
                     "thermal_active": sim.thermal_active, "heat_every": sim.heat_every,
                     "diffusion_dt": sim.dt_heat if sim.thermal_active else None,
                     "interface_constant": sim.interface_C},
        "end_time": end, "frames": 0, "steps": 0, "simulated_time": 0.0,
        "setup_s": setup_s, "wall_s": 0.0, "command": sys.argv,
        "warnings": list(sim.res.warnings),
    }
    if sim.mould_sample is not None:
        manifest["mould"] = sim.mould_sample.facts()
        manifest["warnings"] += [f"mould: {w}" for w in sim.mould_sample.report.warnings]
    for w in sim.res.warnings:
        print(f"taichi-cast: warning: {w}", file=sys.stderr)

    def write_manifest():
        _atomic_write_bytes(out / "run.json", (json.dumps(manifest, indent=2) + "\n").encode())

    bar = None
    if not quiet:
        from tqdm import tqdm
        # a log file (not a terminal) gets a line every 10 s instead of a redraw every 0.1 s
        bar = tqdm(total=end, unit="s(sim)", bar_format="{l_bar}{bar}| {n:.4g}/{total:.4g} s "
                   "[{elapsed}<{remaining}]", file=sys.stderr,
                   mininterval=0.1 if sys.stderr.isatty() else 10.0)

    history = []          # per frame: t, fill fraction, melt T mean / min, solid fraction mean

    def on_frame(s, k):
        snap = s.snapshot()
        write_frame(frames_dir / f"frame_{k:05d}.npz", snap)
        manifest["frames"] = k + 1
        history.append(history_row(snap, s.fill_fraction))

    def progress(t):
        if bar is not None:
            bar.n = min(t, end)
            bar.refresh()

    t0 = time.perf_counter()
    try:
        sim.run(end_time=end, on_frame=on_frame, progress=progress)
        manifest["status"] = "completed"
    except InstabilityError as err:
        manifest["status"] = "unstable"
        manifest["error"] = str(err)
        raise
    finally:
        if bar is not None:
            bar.close()
        manifest.update({
            "steps": sim.steps, "simulated_time": sim.t, "wall_s": time.perf_counter() - t0,
            "compile_s": sim.compile_s, "health": sim.health(),
            "fluid_mass_initial": sim.initial_mass, "fluid_mass_final": sim.fluid_mass(),
            "stages": sim.stage_stats(), "solidification": sim.solidification_summary(),
            "fill": sim.fill_summary(), "outflow": sim.outflow_summary(),
            "history": {"columns": ["t_s", "fill_fraction", "melt_T_mean_C", "melt_T_min_C",
                                    "solid_fraction_mean"], "rows": history},
        })
        fm = sim.fill_map()
        tmp = out / "fill_map.tmp.npz"
        np.savez_compressed(tmp, **fm)
        os.replace(tmp, out / "fill_map.npz")
        if sim.finished and manifest["status"] == "completed":
            manifest["status"] = ("completed (cavity full)" if case.process.until == "filled"
                                  else "completed (all melt solid)")
        if sim.steps:
            manifest["particle_steps_per_s"] = sim.n * sim.steps / max(manifest["wall_s"], 1e-9)
        manifest["defects"] = sim.defect_summary()
        write_manifest()
        _atomic_write_bytes(out / "summary.json",
                            (json.dumps(summary(manifest), indent=2) + "\n").encode())
    if render and case.render.enabled:
        manifest["render"] = render_outputs(case, out, arch=arch, quiet=quiet)
        write_manifest()
    return manifest
