"""A finished run's [render] outputs: which videos, pictures and exports the case's [render]
table asks for, drawn from the frames in the run folder, with the timings and sizes that go into
run.json's `render`. The runner calls `render_outputs` when a run ends (RunRecorder.render).

Nothing heavy is imported here: the renderer (Taichi), matplotlib and splashsurf are imported by
the functions that draw, when they draw.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..case.models import Render


def render_outputs(run_dir: str | Path, render: "Render", arch: str = "cpu",
                   quiet: bool = False) -> dict:
    """The case's [render] (`render`, case.render) for the run in `run_dir`: one video (and
    PNGs) per colour mode, the result pictures, the casting's surface (3D), the surface meshes
    and the ParaView series where asked for; timings and file sizes, for run.json's `render`.
    Without `quiet` a line per video goes to stderr."""
    t0 = time.perf_counter()
    done = {"videos": render_videos(run_dir, render, arch=arch, quiet=quiet), "paraview": None}
    done["pictures"] = result_pictures(run_dir, size=tuple(render.size), arch=arch)
    from .surface import casting_surface, export_surfaces
    done["casting_surface"] = casting_surface(run_dir)          # 3D runs; None in 2D
    if render.surface_mesh and done["casting_surface"]:
        done["surfaces"] = export_surfaces(run_dir, render.surface_format)
    if render.paraview:
        done["paraview"] = paraview_series(run_dir)
    done["seconds"] = time.perf_counter() - t0
    return done


def camera(render: "Render"):
    """The [render] camera: a preset's name, or the Camera of camera = 'custom'."""
    if render.camera != "custom":
        return render.camera
    from .render import Camera
    return Camera(eye=tuple(render.eye), target=tuple(render.target), up=tuple(render.up),
                  fov_deg=render.fov_deg)


def render_videos(run_dir: str | Path, render: "Render", arch: str = "cpu",
                  quiet: bool = False) -> dict:
    """One video (with its PNGs, [render] png) per colour mode of [render] modes, a mode given
    twice drawn once: {mode: render_run's facts with the video's size in bytes}."""
    from .pictures import render_run
    cam = camera(render)
    videos = {}
    for mode in dict.fromkeys(render.modes):
        info = render_run(run_dir, mode, camera=cam, size=tuple(render.size), fps=render.fps,
                          png=render.png, arch=arch, clip=render.clip, style=render.style)
        info["bytes"] = os.path.getsize(info["video"])
        videos[mode] = info
        if not quiet:
            print(f"taichi-cast: {info['video']}: {info['frames']} frames, "
                  f"{info['ms_per_frame']:.0f} ms per frame, the melt as {info['style']} "
                  f"({info['style_reason']})", file=sys.stderr)
    return videos


def result_pictures(run_dir: str | Path, size=(1280, 720), arch: str = "cpu") -> list:
    """The result pictures (post/results.py), those that apply to the run: the result maps and
    the history plot always; the porosity maps where the feeding was analysed (so after it);
    the solidification view and the surface maps of 3D runs with melt. Their paths, in order."""
    from .results import (history_plot, porosity_maps, result_maps, solidification_view,
                          surface_maps)
    pictures = [result_maps(run_dir), history_plot(run_dir)]
    porosity = porosity_maps(run_dir)                   # after the feeding analysis; else None
    if porosity:
        pictures.append(porosity)
    for view in (solidification_view(run_dir, size=size, arch=arch),
                 surface_maps(run_dir, size=size, arch=arch)):
        if view:
            pictures.append(view)
    return pictures


def paraview_series(run_dir: str | Path) -> dict:
    """The ParaView series (post/paraview.py export_run), with its seconds and bytes."""
    from .paraview import export_run
    t1 = time.perf_counter()
    info = export_run(run_dir)
    info["seconds"] = time.perf_counter() - t1
    info["bytes"] = sum(p.stat().st_size for p in Path(info["folder"]).iterdir())
    return info
