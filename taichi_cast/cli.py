"""`taichi-cast` command line: run, sweep, view, render, mould, case, bench.

Every error a user can fix is printed as one paragraph and exits with code 2, never a traceback.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from .errors import RunInterrupted, TaichiCastError
from .runtime import ARCHES


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a whole number") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {v}")
    return v


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {v}")
    return v


def _command(sub, name: str, help: str, *shared) -> argparse.ArgumentParser:
    """The sub-parser of command `name`, first with the options it shares with other commands
    (the _*_arg functions below, in the order given)."""
    p = sub.add_parser(name, help=help)
    for add in shared:
        add(p)
    return p


def _case_arg(p):
    p.add_argument("case", help="case file (.toml)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a case key, e.g. --set sph.spacing=0.02 (repeatable; in a "
                        "sweep, for every variant)")


def _arch_arg(p):
    p.add_argument("--arch", choices=ARCHES, default="cpu",
                   help="where the kernels run: cpu (every core; the default), cuda (an NVIDIA "
                        "GPU), vulkan (any GPU with a Vulkan driver, or Mesa's software one)")


def _quick_arg(p):
    p.add_argument("--quick", action="store_true",
                   help="smoke check: twice the spacing and a short end time (0.05 s, or 2 s for "
                        "instant-fill cases), all outputs written; in a sweep, every variant")


def _out_arg(p):
    p.add_argument("--out", default=None,
                   help="folder to write into (default renders/<case name>; for view "
                        "renders/<case>_view, for sweep renders/<case>_sweep)")


def _quiet_arg(p):
    p.add_argument("--quiet", action="store_true", help="no progress bar or progress lines")


def _no_render_arg(p):
    p.add_argument("--no-render", action="store_true",
                   help="skip the [render] videos, PNGs and ParaView series at the end of a run "
                        "(a sweep's montage is still made)")


def _no_cache_arg(p):
    p.add_argument("--no-cache", action="store_true",
                   help="sample an STL mould again even if a cached sample exists")


def _json_arg(p):
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _size_arg(p):
    p.add_argument("--size", default="1280x720",
                   help="WIDTHxHEIGHT in pixels, even numbers (video frames or the window)")


def _add_run(sub, name):
    p = _command(sub, name, "simulate a case file and write frames + run.json",
                 _case_arg, _out_arg, _arch_arg, _quick_arg, _quiet_arg, _no_render_arg,
                 _no_cache_arg)
    p.add_argument("--end-time", type=_positive_float, default=None, help="simulated seconds")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the run already in --out (it is refused otherwise)")
    p.add_argument("--profile", action="store_true",
                   help="time every kernel (Taichi's kernel profiler; slows the run a little): "
                        "the table goes into run.json 'profile' and the top kernels are printed")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its newest valid checkpoint (same case "
                        "and options)")


def cmd_run(args) -> int:
    from .case import load_case
    from .post.folder import RunFolder
    from .run.runner import run_case

    case = load_case(args.case, args.set)
    if args.quick:
        from .case import quick_case
        case = quick_case(case)
    out = Path(args.out) if args.out else Path("renders") / case.name
    if args.resume and args.overwrite:
        raise TaichiCastError("--resume continues the run in --out and --overwrite replaces it: "
                              "give one of them")
    import shlex
    if args.profile:
        from . import runtime
        runtime.request_profile()
    again = ["taichi-cast", "run", args.case, "--out", str(out), "--resume"]
    for item in args.set:
        again += ["--set", item]
    if args.quick:
        again.append("--quick")
    if args.end_time is not None:
        again += ["--end-time", repr(args.end_time)]
    if args.arch != "cpu":
        again += ["--arch", args.arch]
    m = run_case(case, out, arch=args.arch, end_time=args.end_time, quiet=args.quiet,
                 mould_cache=not args.no_cache, render=not args.no_render,
                 overwrite=args.overwrite, resume=args.resume,
                 resume_hint=" ".join(shlex.quote(a) for a in again))
    if not args.quiet:
        print(f"{case.name}: {m['steps']} steps to t = {m['simulated_time']:.4g} s, "
              f"{m['particles']['total']} particles, {m['wall_s']:.1f} s; "
              f"{m['frames']} frames in {RunFolder(out).frames_dir}")
        sol = m["solidification"]
        if sol.get("heat_only_since_s") is not None:
            print(f"  heat-only stage from t = {sol['heat_only_since_s']:.4g} s "
                  f"({sol['heat_only_reason']})")
        if sol.get("time_to_full_solidification_s") is not None:
            c = ", ".join(f"{v:.4g}" for v in sol["last_to_freeze"]["centroid_m"])
            print(f"  all melt solid at t = {sol['time_to_full_solidification_s']:.4g} s; "
                  f"last to freeze around ({c}) m")
        feeding = m.get("feeding") or {}
        if feeding.get("analysed"):
            from .analysis.feeding import summary_line
            print(f"  {summary_line(feeding)}")
        for row in m.get("profile", [])[:8]:
            print(f"  {row['kernel']:32s} {row['share']:6.1%} {row['calls']:8d} calls "
                  f"{row['mean_ms']:8.3f} ms")
        size = m["size_bytes"]                  # run.json's, measured after the rendering
        print(f"  {size['total'] / 1e6:.1f} MB in {out} (" + ", ".join(
            f"{label} {size[key] / 1e6:.1f}" for key, label in (
                ("frames", "frames"), ("videos", "videos"), ("pngs", "PNGs"),
                ("paraview", "ParaView"), ("surfaces", "surfaces"),
                ("checkpoints", "checkpoints"), ("other", "other")) if size.get(key, 0))
            + " MB)")
    return 0


def _add_mould(sub, name):
    p = _command(sub, name, "check an STL mould and sample it into particles",
                 _no_cache_arg, _json_arg)
    p.add_argument("stl", help="STL file (ASCII or binary)")
    p.add_argument("--units", choices=("m", "mm", "in"), default="m")
    p.add_argument("--spacing", type=_positive_float, default=None,
                   help="particle spacing dx in m (default: about 50,000 cavity particles)")
    p.add_argument("--role", choices=("cavity", "mould"), default="cavity",
                   help="the STL is the casting (cavity) or the mould body")
    p.add_argument("--wall-layers", type=_positive_int, default=3)
    p.add_argument("--seed", default=None, help="role mould: x,y,z of a point in the cavity (m)")
    p.add_argument("--section", default=None,
                   help="2D: the cutting plane as AXIS=OFFSET, e.g. y=0.0 (m)")
    p.add_argument("--repair", action="store_true", help="fill holes with trimesh")
    p.add_argument("--preview", default=None, metavar="PNG", help="write a picture of the sample")


def cmd_mould(args) -> int:
    import time

    from .case import Mould, Section
    from .setup.mould import MouldError, load_mesh, preview, sample

    t0 = time.perf_counter()
    section = None
    if args.section:
        axis, _, off = args.section.partition("=")
        try:
            section = Section(normal=axis.strip(), offset=float(off))
        except Exception:
            raise TaichiCastError(f"--section '{args.section}' is not AXIS=OFFSET with AXIS x, y "
                                  f"or z (for example --section y=0.0)") from None
    seed = None
    if args.seed:
        try:
            seed = [float(v) for v in args.seed.split(",")]
            assert len(seed) == 3
        except (ValueError, AssertionError):
            raise TaichiCastError(f"--seed '{args.seed}' is not x,y,z in metres") from None
    if args.role == "mould" and seed is None:
        raise MouldError("--role mould needs --seed x,y,z, a point inside the cavity (m)")
    spacing = args.spacing
    if spacing is None:
        mesh, _ = load_mesh(args.stl, args.units, repair=args.repair)
        spacing = float((abs(mesh.volume) / 50_000) ** (1.0 / 3.0))
    spec = Mould(stl=str(Path(args.stl).resolve()), units=args.units, role=args.role,
                 seed=seed, section=section, repair=args.repair)
    dim = 2 if section is not None else 3
    s = sample(spec, Path.cwd(), dim, spacing, args.wall_layers, use_cache=not args.no_cache,
               log=None if args.json else (lambda msg: print(msg, file=sys.stderr)))
    facts = s.facts()
    from .memory import BYTES_PER_PARTICLE
    n = facts["cavity_particles"] + facts["wall_particles"]
    facts["memory_estimate_bytes"] = int(n * BYTES_PER_PARTICLE)
    facts["seconds"] = time.perf_counter() - t0
    facts["sampling_seconds"] = s.seconds
    if args.preview:
        preview(s, args.preview, title=Path(args.stl).name)
        facts["preview"] = str(args.preview)
    if args.json:
        print(json.dumps(facts))
        return 0
    lo, hi = facts["bbox_m"]
    print(f"{Path(args.stl).name}: {facts['faces']:,} faces, watertight {facts['watertight']}")
    print(f"  bounding box   {[round(v, 5) for v in lo]} .. {[round(v, 5) for v in hi]} m")
    print(f"  mesh volume    {facts['volume_m3']:.6g} m3; sampled cavity "
          f"{facts['cavity_volume_m3']:.6g} m3 "
          f"({facts['cavity_volume_m3'] / abs(facts['volume_m3']) - 1:+.2%})"
          if args.role == "cavity" else
          f"  mesh volume    {facts['volume_m3']:.6g} m3 (the mould body); sampled cavity "
          f"{facts['cavity_volume_m3']:.6g} m3")
    print(f"  spacing {spacing:.4g} m: {facts['cavity_particles']:,} cavity and "
          f"{facts['wall_particles']:,} wall particles ({args.wall_layers} layers), about "
          f"{facts['memory_estimate_bytes'] / 2**20:.0f} MiB")
    if facts["opening_bbox_m"]:
        a, b = facts["opening_bbox_m"]
        print(f"  opening (inlet region) {[round(v, 5) for v in a]} .. "
              f"{[round(v, 5) for v in b]} m")
    for w in facts["warnings"]:
        print(f"  warning: {w}")
    print(f"  {facts['seconds']:.2f} s" + (" (sample from the cache)" if s.cached else ""))
    if args.preview:
        print(f"  preview: {args.preview}")
    return 0


def _add_case(sub, name):
    p = _command(sub, name, "write a ready case file for a part's STL: spacing, gating "
                            "(generated where the part has none), pour and mould",
                 _json_arg)
    p.add_argument("stl", help="the part (the casting) as an STL file; it is never changed")
    p.add_argument("--out", required=True, metavar="CASE.toml", help="case file to write")
    p.add_argument("--units", choices=("m", "mm", "in"), default="mm",
                   help="units of the STL (default mm, as CAD exports)")
    p.add_argument("--process", choices=("gravity", "die"), default="gravity",
                   help="gravity pour (basin + sprue) or pressure die casting (biscuit + gate)")
    p.add_argument("--melt", default="a356", help="melt preset (a356, wcb_steel, grey_iron)")
    p.add_argument("--pour-temperature", type=float, default=None, metavar="C",
                   help="deg C (default: liquidus + 100 gravity, + 65 die)")
    p.add_argument("--mould", choices=("silica_sand", "h13_steel"), default=None,
                   help="mould material (default silica_sand for gravity, h13_steel for die)")
    p.add_argument("--mould-temperature", type=float, default=None, metavar="C",
                   help="deg C (default 25 sand, 300 gravity die, 200 pressure die)")
    size_group = p.add_mutually_exclusive_group()
    size_group.add_argument("--particles", type=_positive_int, default=None, metavar="N",
                            help="particles in the part: sets the spacing (default 8,000)")
    size_group.add_argument("--spacing", type=_positive_float, default=None, metavar="M",
                            help="particle spacing dx, m")
    p.add_argument("--gate", default=None, metavar="X,Y,Z",
                   help="where the generated gating lands on the part (m; its column x, y)")
    p.add_argument("--gating", choices=("auto", "generated", "part"), default="auto",
                   help="auto: the part's own top opening if the stream fits it, else "
                        "generated; generated: always add a basin and sprue (biscuit and gate); "
                        "part: pour into the part's top opening")
    p.add_argument("--fill-time", type=_positive_float, default=None, metavar="S",
                   help="seconds to fill (default: t = 1.8 sqrt(mass) gravity, NADCA for die)")


def cmd_case(args) -> int:
    import shlex

    from .setup.part_case import PartOptions, make_case

    gate = None
    if args.gate:
        try:
            gate = tuple(float(v) for v in args.gate.split(","))
            assert len(gate) == 3
        except (ValueError, AssertionError):
            raise TaichiCastError(f"--gate '{args.gate}' is not X,Y,Z in metres") from None
    opts = PartOptions(stl=args.stl, out=args.out, units=args.units, process=args.process,
                       melt=args.melt, pour_temperature=args.pour_temperature, mould=args.mould,
                       mould_temperature=args.mould_temperature, particles=args.particles,
                       spacing=args.spacing, gate=gate, fill_time=args.fill_time,
                       gating=args.gating,
                       command=" ".join(["taichi-cast"] + [shlex.quote(a) for a in args.argv]))
    made = make_case(opts)
    f = made.facts
    if args.json:
        print(json.dumps(f))
        return 0
    print(f"{f['case']}: {Path(f['part_stl']).name}, {f['mass_kg']:.3g} kg of "
          f"{args.melt} ({f['poured_mass_kg']:.3g} kg with its gating)")
    print(f"  spacing       {f['spacing_m'] * 1e3:.3g} mm ({f['spacing_rule']}): "
          f"{f['cavity_particles']:,} cavity + {f['mould_particles']:,} mould particles")
    g = f["gating_detail"]
    if f["gating"] == "generated":
        if "sprue_diameter_m" in g:
            print(f"  gating        generated: basin {g['basin_diameter_m'] * 1e3:.3g} mm wide, "
                  f"sprue {g['sprue_diameter_m'] * 1e3:.3g} mm x {g['sprue_height_m'] * 1e3:.3g} "
                  f"mm (the flow needs {g['sprue_diameter_for_the_flow_m'] * 1e3:.3g} mm), "
                  f"landing at ({g['landing_xy_m'][0] * 1e3:.4g}, "
                  f"{g['landing_xy_m'][1] * 1e3:.4g}) mm; "
                  f"fused into {f['stl']}")
        else:
            print(f"  gating        generated: biscuit {g['plunger_diameter_m'] * 1e3:.3g} mm, "
                  f"gate {g['gate_diameter_m'] * 1e3:.3g} mm ({g['gate_speed']:.3g} m/s); "
                  f"fused into {f['stl']}")
    else:
        print(f"  gating        the part's own top opening ({g['opening_width_m'] * 1e3:.3g} mm "
              f"wide)")
    print(f"  pour          {f['pour_temperature_c']:g} C, fill in {f['expected_fill_time_s']:.3g} s "
          f"({f['fill_time_rule']})" + (f", {f['mass_flow_rate_kg_s']:.3g} kg/s"
                                          if f["mass_flow_rate_kg_s"] else ""))
    if args.process == "gravity":
        print(f"  ingate speed  {f['ingate_speed_m_s']:.2g} m/s "
              + ("into the part's opening " if f["gating"] != "generated" else "")
              + "(Campbell's critical speed 0.5 m/s)")
    print(f"  mould         {f['mould']} at {f['mould_temperature_c']:g} C, "
          f"{f['mould_thickness_m'] * 1e3:.3g} mm thick ({f['mould_layers']} layers; freezing "
          f"in about {f['freezing_time_estimate_s']:.3g} s: {f['freezing_rule']})")
    print(f"  estimate      {f['fill_steps']:,} steps for the fill, about "
          f"{f['fill_wall_s_estimate'] / 60:.0f} min here")
    for w in f["warnings"]:
        print(f"  warning: {w}")
    print(f"  run it:       taichi-cast run {f['case']}")
    return 0


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise TaichiCastError(f"--size '{text}' is not WIDTHxHEIGHT, e.g. 1280x720") from None
    if w < 16 or h < 16 or w % 2 or h % 2:
        raise TaichiCastError(f"--size {w}x{h}: give even sizes of at least 16 (H.264 needs "
                              f"even sizes), e.g. 1280x720")
    return w, h


def _add_view(sub, name):
    p = _command(sub, name, "run a case live in a window (Taichi GGUI): play, orbit, "
                            "colour modes, clip plane, what-if sliders",
                 _case_arg, _out_arg, _arch_arg, _quick_arg, _size_arg)
    p.add_argument("--offscreen", action="store_true",
                   help="no window: render --frames redraws off-screen (needs Vulkan, no display)")
    p.add_argument("--frames", type=_positive_int, default=None,
                   help="stop after this many redraws (with --offscreen: default 3)")
    p.add_argument("--play", action="store_true", help="start playing at once")
    p.add_argument("--screenshot", default=None, metavar="PNG",
                   help="save the last window picture (panel included) to this file")


def cmd_view(args) -> int:
    from .viewer import ViewerController, run_window, viewer_unavailable

    size = _size(args.size)
    why = viewer_unavailable(args.offscreen)
    if why:                      # before building the case: say it at once
        raise TaichiCastError(f"the viewer cannot open: {why}")
    ctl = ViewerController(args.case, args.set, arch=args.arch, size=size, out=args.out,
                           quick=args.quick)
    ctl.playing = args.play
    frames = args.frames if args.frames is not None else (3 if args.offscreen else None)
    info = run_window(ctl, offscreen=args.offscreen, frames=frames, screenshot=args.screenshot)
    print(f"{ctl.case.name}: {info['frames']} redraws, t = {ctl.sim.t:.4g} s, "
          f"{ctl.sim.steps} steps" + (f"; {info['screenshot']}" if info["screenshot"] else ""))
    return 0


def _add_render(sub, name):
    p = _command(sub, name, "render the saved frames of a run to MP4 and PNGs",
                 _arch_arg, _size_arg)
    p.add_argument("outdir", help="a run's output folder (with frames/, run.json)")
    p.add_argument("--color-by", choices=("temperature", "fill", "solid_fraction", "speed"),
                   default=None, action="append", dest="modes",
                   help="colour mode (repeatable: one video each)")
    p.add_argument("--camera", choices=("iso", "front", "side", "top"), default="iso",
                   help="camera preset from the run's bounding box (2D runs: front)")
    p.add_argument("--fps", type=_positive_float, default=30.0, help="video frames per second")
    pngs = p.add_mutually_exclusive_group()
    pngs.add_argument("--png", choices=("key", "all", "none"), default="key",
                      help="PNGs in OUTDIR/png_<mode>/: key (default) the end of the fill, "
                           "mid-solidification and the last frame (end_of_fill.png, ...); all "
                           "every frame; none")
    pngs.add_argument("--no-png", action="store_true", help="only the MP4 (--png none)")
    p.add_argument("--style", choices=("auto", "particles", "surface"), default=None,
                   help="the melt as particles or as its reconstructed surface (default: the "
                        "run's [render] style, 'auto': the surface in 3D where it costs at most "
                        "0.5 s per frame)")
    p.add_argument("--paraview", action="store_true",
                   help="also write the ParaView series (OUTDIR/paraview/melt.pvd, mould.pvd)")
    p.add_argument("--surface-mesh", action="store_true",
                   help="also every frame's melt surface as a mesh (3D runs): "
                        "OUTDIR/surface/melt_NNNNN.vtk and melt.pvd for ParaView")
    p.add_argument("--surface-format", choices=("vtk", "obj", "ply"), default="vtk",
                   help="format of --surface-mesh: vtk (ParaView, with T, fs, fill time, "
                        "t_solid), ply (Blender, with the values), obj (geometry)")
    p.add_argument("--no-video", action="store_true",
                   help="no MP4/PNG (with --paraview or --surface-mesh)")


def cmd_render(args) -> int:
    from .post.folder import RunFolder
    from .post.pictures import render_run

    w, h = _size(args.size)
    out = Path(args.outdir)
    if not RunFolder(out).is_run():
        raise TaichiCastError(f"'{out}' is not a run's output folder (no frames/ or run.json): "
                              f"give the --out folder of a taichi-cast run")
    modes = [] if args.no_video else (args.modes or ["temperature"])
    if args.paraview:
        from .post.paraview import export_run
        info = export_run(out)
        print(f"{info['folder']}: " + ", ".join(f"{k}.pvd ({info['frames'][k]} frames)"
                                                 for k in info["series"]))
    if args.surface_mesh:
        from .post.surface import export_surfaces
        try:
            info = export_surfaces(out, args.surface_format)
        except ValueError as err:
            raise TaichiCastError(f"--surface-mesh: {err}") from None
        print(f"{info['folder']}: {info['meshes']} {args.surface_format.upper()} meshes"
              + (f" and {Path(info['series']).name}" if info["series"] else "")
              + f", {info['bytes'] / 1e6:.1f} MB, {info['seconds']:.1f} s")
    style = args.style or RunFolder(out).resolved_case().get("render", {}).get("style", "auto")
    for mode in dict.fromkeys(modes):
        info = render_run(out, mode, camera=args.camera, size=(w, h), fps=args.fps,
                          png="none" if args.no_png else args.png, arch=args.arch, style=style)
        print(f"{info['video']}: {info['frames']} frames, {info['ms_per_frame']:.0f} ms per frame"
              + (f"; {info['pngs']} PNGs" if info["pngs"] else "")
              + f"; the melt as {info['style']} ({info['style_reason']})")
    return 0


def _add_sweep(sub, name):
    p = _command(sub, name, "what-if: run a case with several parameter values and "
                            "compare (table + montage)",
                 _case_arg, _out_arg, _arch_arg, _quick_arg, _quiet_arg, _no_render_arg)
    p.add_argument("--vary", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="a case key or what-if name (melt.temperature, pour.velocity, "
                        "pour.mass_flow_rate, pour.head, shot.speed) and its values; KEY=A:B:N "
                        "gives N values from A to B; repeat for a grid of every combination")
    p.add_argument("--zip", action="store_true",
                   help="pair the --vary lists value by value instead of every combination")
    p.add_argument("--variants", default=None, metavar="CSV",
                   help="a list of variants instead: a CSV with a header of keys, a row each")
    p.add_argument("--jobs", type=_positive_int, default=None,
                   help="variants at once on this machine (default: one per core)")
    p.add_argument("--threads", type=_positive_int, default=None,
                   help="CPU threads per variant (default cores / jobs; on Dask all the "
                        "worker's)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run the variants on this Dask cluster instead of locally (workers need "
                        "taichi_cast installed and the same paths for the case's STL and --out)")
    p.add_argument("--variant-timeout", type=_positive_float, default=None, metavar="S",
                   help="mark a variant failed after this many seconds")
    p.add_argument("--rerun", action="store_true",
                   help="run every variant again, even those already completed in --out")
    p.add_argument("--no-montage", action="store_true", help="no montage picture and video")


def cmd_sweep(args) -> int:
    from .run.sweeps import grid, parse_vary, read_variants, sweep

    if args.variants and args.vary:
        raise TaichiCastError("give either --vary (a grid) or --variants CSV (a list), not both")
    if args.variants:
        variants = read_variants(args.variants)
    elif args.vary:
        vary = {}
        for item in args.vary:
            key, values = parse_vary(item)
            if key in vary:
                raise TaichiCastError(f"--vary {key} is given twice: list all its values once, "
                                      f"e.g. --vary {key}=A,B,C")
            vary[key] = values
        variants = grid(vary, paired=args.zip)
    else:
        raise TaichiCastError("a sweep needs --vary KEY=V1,V2,... (for example --vary "
                              "melt.temperature=680,700,720) or --variants CSV")
    res = sweep(args.case, variants=variants, out=args.out, sets=args.set, quick=args.quick,
                arch=args.arch, jobs=args.jobs, threads=args.threads, scheduler=args.scheduler,
                render=not args.no_render, montage=not args.no_montage, rerun=args.rerun,
                timeout=args.variant_timeout,
                log=None if args.quiet else (lambda msg: print(msg, file=sys.stderr)))
    failed = [r for r in res.rows if not str(r.get("status") or "").startswith("completed")]
    print(f"{res.csv}: {len(res.rows)} variants, {len(res.rows) - len(failed)} completed, "
          f"{len(failed)} failed or invalid; {res.wall_s:.1f} s")
    return 0


def _add_bench(sub, name):
    p = _command(sub, name, "particle-steps per second on a standard 3D dam break",
                 _arch_arg, _json_arg)
    p.add_argument("--particles", type=_positive_int, default=None,
                   help="fluid particles (default 100,000; 200,000 with --render)")
    p.add_argument("--steps", type=_positive_int, default=100, help="timed steps")
    p.add_argument("--warmup", type=int, default=20, help="untimed steps after the first")
    p.add_argument("--support-ratio", type=_positive_float, default=None,
                   help="support radius in units of dx (default 2 x smoothing_ratio = 2.6)")
    p.add_argument("--thermal", action="store_true",
                   help="A356 in an H13 die: time the conduction pass and the heat-only stage too")
    p.add_argument("--render", action="store_true",
                   help="time the renderer instead: ms per 1280x720 frame at --particles "
                        "(default 200,000 for this)")
    p.add_argument("--style", choices=("particles", "surface"), default="particles",
                   help="with --render: draw spheres, or reconstruct the surface each frame "
                        "and draw it (reconstruction and drawing timed apart)")


def cmd_bench(args) -> int:
    from .bench import run_bench

    if args.support_ratio is not None and not 1.8 <= args.support_ratio <= 5.0:
        raise TaichiCastError(f"--support-ratio {args.support_ratio} is outside 1.8..5.0 "
                              f"(support radius in units of dx; 2 is the common choice).")
    if args.render:
        from .bench import run_render_bench
        res = run_render_bench(particles=args.particles or 200_000, arch=args.arch,
                               style=args.style, frames=10 if args.style == "particles" else 3)
    else:
        res = run_bench(particles=args.particles or 100_000, steps=args.steps, warmup=args.warmup,
                        support_ratio=args.support_ratio, arch=args.arch, thermal=args.thermal)
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:28s} {v:.4g}" if isinstance(v, float) else f"{k:28s} {v}")
    return 0


# the commands in --help order: (name, adds its sub-parser, runs it)
COMMANDS = (("run", _add_run, cmd_run), ("mould", _add_mould, cmd_mould),
            ("case", _add_case, cmd_case), ("render", _add_render, cmd_render),
            ("view", _add_view, cmd_view), ("sweep", _add_sweep, cmd_sweep),
            ("bench", _add_bench, cmd_bench))


def build_parser() -> argparse.ArgumentParser:
    from .version import __version__

    p = argparse.ArgumentParser(prog="taichi-cast",
                                description="SPH simulation of casting: mould filling on Taichi.")
    p.add_argument("--version", action="version", version=f"taichi-cast {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for name, add, _ in COMMANDS:
        add(sub, name)
    return p


def main(argv=None) -> int:
    # stdout carries results (--json); Taichi's import banner would land there
    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")
    args = build_parser().parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return {name: run for name, _, run in COMMANDS}[args.command](args)
    except RunInterrupted as err:
        print(f"taichi-cast: {err}", file=sys.stderr)
        return err.exit_code
    except TaichiCastError as err:
        print(f"taichi-cast: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print("taichi-cast: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
