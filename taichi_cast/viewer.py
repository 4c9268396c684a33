"""`taichi-cast view CASE.toml`: the case running live in a window, with what-if sliders.

Two layers. `ViewerController` holds everything the window shows and does (the Simulation, play
/ pause / step / restart, colour mode, camera orbit / pan / zoom, clip plane, what-if values,
screenshots and recording) and is driven by plain calls (`key`, `drag`, `set_value`, `tick`),
so it is tested without a screen. It draws with the same renderer as the headless videos.
`run_window` is the thin Taichi GGUI front end that turns window events into those calls and shows
the controller's image with a control panel. GGUI needs Vulkan and, unless off-screen, a display:
`viewer_unavailable()` says which is missing and how to render headless instead.

Keys: space play/pause, n one time step, f one frame, r restart (with the sliders' values),
c next colour mode (1-4 pick one), x clip plane off / x / y / z, [ ] move it, arrows orbit,
+ - zoom, p screenshot, v start/stop recording an MP4, Escape quit. Mouse: left drag orbits,
right drag pans.
"""
from __future__ import annotations

import ctypes.util
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from .case import apply_overrides, case_from_file_data, read_case_data
from .errors import TaichiCastError
from .case.whatif import changed, current_value

MODES = ("temperature", "fill", "solid_fraction", "speed")
CLIP_AXES = (None, "x", "y", "z")
PANEL_WIDTH = 0.32          # fraction of the window the control panel covers (drags ignored there)


def what_if_sliders(case, data: dict) -> list[dict]:
    """The sliders a case offers: melt temperature, the pour (shot speed, inlet speed, mass flow
    or head, whichever the case sets) and the mould's initial temperature, each with a range
    around its value."""
    out = []
    melt_T = current_value(data, "melt.temperature")
    if melt_T is not None:
        mat = case.inlet.material if case.inlet is not None else case.fluid[0].material
        liquidus = case.material(mat).liquidus
        lo = max(float(melt_T) - 100.0, (liquidus + 5.0) if liquidus is not None else -1e9)
        out.append({"key": "melt.temperature", "label": "melt T (C)", "value": float(melt_T),
                    "lo": lo, "hi": float(melt_T) + 100.0})
    if case.inlet is not None:
        inlet = case.inlet
        if inlet.shot is not None:
            v = current_value(data, "shot.speed")
            out.append({"key": "shot.speed", "label": "shot speed (m/s)", "value": v,
                        "lo": 0.2 * v, "hi": 3.0 * v})
        else:
            for name, label in (("velocity", "pour speed (m/s)"),
                                ("mass_flow_rate", "pour rate (kg/s)"), ("head", "pour head (m)")):
                v = getattr(inlet, name)
                if v is not None:
                    out.append({"key": f"pour.{name}", "label": label, "value": float(v),
                                "lo": 0.2 * float(v), "hi": 3.0 * float(v)})
                    break
    if case.mould is not None:
        v = float(case.mould.temperature)
        out.append({"key": "mould.temperature", "label": "mould T (C)", "value": v,
                    "lo": min(20.0, v), "hi": max(v + 300.0, 500.0)})
    return out


class ViewerController:
    """The viewer's state and actions, independent of any window."""

    def __init__(self, case_path, sets=(), arch: str = "cpu", size=(1280, 720),
                 out: str | Path | None = None, quick: bool = False):
        self.case_path = Path(case_path)
        self.arch, self.size, self.quick = arch, tuple(size), quick
        self.base = read_case_data(case_path)
        apply_overrides(self.base, list(sets))
        case = case_from_file_data(self.base, case_path)
        self.out = Path(out) if out is not None else Path("renders") / f"{case.name}_view"
        self.sliders = what_if_sliders(case, self.base)
        self.values = {s["key"]: s["value"] for s in self.sliders}
        self.mode = "temperature"
        self.playing = False
        self.clip_axis: str | None = None
        self.clip_offset = 0.5              # fraction of the box along the clip axis
        self.recording = None               # a VideoWriter while recording
        self.recorded: list[str] = []
        self.screenshots: list[str] = []
        self.quit = False
        self.message = ""
        self.steps_per_s = 0.0
        self.frame_budget_s: float | None = 0.1   # wall time per redraw while playing
        self._renderer = None
        self._image = None
        self.sim = None
        self.restart()

    # ------------------------------------------------------------ the simulation
    def restart(self):
        """Build the case again with the sliders' current values and start from t = 0."""
        from .post.render import camera_preset, lift
        from .simulation import Simulation

        case = case_from_file_data(changed(self.base, self.values), self.case_path)
        if self.quick:
            from .case import quick_case
            case = quick_case(case)
        self.case = case
        self.sim = Simulation(case, arch=self.arch)
        self.sim.begin()
        snap = self.sim.snapshot()
        self.dim = case.dim
        pts = lift(snap["x"])
        self.lo, self.hi = pts.min(axis=0), pts.max(axis=0)
        self.home = camera_preset("iso" if self.dim == 3 else "front", self.lo, self.hi,
                                  self.size[0] / self.size[1], self.dim)
        self.reset_camera()
        if self._renderer is None or self._renderer.capacity < self.sim.n:
            from .post.render import Renderer
            self._renderer = Renderer(self.size[0], self.size[1], self.sim.n, arch=self.arch)
        self.applied = dict(self.values)
        self.playing = False
        self.message = "restarted" + ("" if not self.values else ": " + ", ".join(
            f"{k} = {v:.4g}" for k, v in self.values.items()))
        self._image = None

    def reset_camera(self):
        eye, target = np.asarray(self.home.eye, float), np.asarray(self.home.target, float)
        d = eye - target
        self.target = target
        self.distance = float(np.linalg.norm(d))
        self.yaw = math.atan2(d[1], d[0])
        self.pitch = math.asin(d[2] / max(self.distance, 1e-12))
        self.ortho_height = self.home.ortho_height

    @property
    def camera(self):
        from .post.render import Camera
        if self.dim == 2:
            return Camera(eye=tuple(self.target - np.array([0.0, 1.0, 0.0])),
                          target=tuple(self.target), ortho_height=self.ortho_height)
        d = np.array([math.cos(self.pitch) * math.cos(self.yaw),
                      math.cos(self.pitch) * math.sin(self.yaw), math.sin(self.pitch)])
        return Camera(eye=tuple(self.target + self.distance * d), target=tuple(self.target),
                      fov_deg=self.home.fov_deg)

    def tick(self):
        """One redraw: while playing, advance to the next output frame; then draw."""
        if self.playing and not self.sim.done():
            # a redraw at least every frame_budget_s: a big case takes several to reach a frame
            self._advance(lambda: self.sim.next_frame(wall_budget=self.frame_budget_s))
            if self.sim.done():
                self.playing = False
                self.message = "the run has ended (r restarts)"
        img = self.image()
        if self.recording is not None:
            self.recording.add(img)
        return img

    def _advance(self, how):
        from .errors import InstabilityError
        steps, t0 = self.sim.steps, time.perf_counter()
        try:
            how()
        except InstabilityError as err:
            self.playing = False
            self.message = f"unstable: {err}"
        dt = time.perf_counter() - t0
        if self.sim.steps > steps and dt > 0:
            self.steps_per_s = (self.sim.steps - steps) / dt
        self._image = None

    def step(self):
        """One time step (paused)."""
        if not self.sim.done():
            self._advance(self._one_step)

    def _one_step(self):
        sim = self.sim
        sim.step()
        sim.check()              # watchdog, fill, and the heat-only stage may start

    def frame(self):
        if not self.sim.done():
            self._advance(lambda: self.sim.next_frame())

    # ------------------------------------------------------------ input
    def key(self, name: str):
        """A key press, by GGUI's names (' ', 'Escape', 'Left', letters)."""
        k = name if len(name) > 1 else name.lower()
        if k == " ":
            self.playing = not self.playing and not self.sim.done()
        elif k == "n":
            self.playing = False
            self.step()
        elif k == "f":
            self.playing = False
            self.frame()
        elif k == "r":
            self.restart()
        elif k == "c":
            self.set_mode(MODES[(MODES.index(self.mode) + 1) % len(MODES)])
        elif k in "1234" and len(k) == 1:
            self.set_mode(MODES[int(k) - 1])
        elif k == "x":
            self.clip_axis = CLIP_AXES[(CLIP_AXES.index(self.clip_axis) + 1) % len(CLIP_AXES)]
            self._image = None
        elif k in ("[", "]"):
            self.clip_offset = min(1.0, max(0.0, self.clip_offset + (0.05 if k == "]" else -0.05)))
            self._image = None
        elif k in ("Left", "Right", "Up", "Down"):
            step = math.radians(10)
            dx = {"Left": -step, "Right": step}.get(k, 0.0)
            dy = {"Up": step, "Down": -step}.get(k, 0.0)
            self.orbit(dx, dy)
        elif k in ("+", "="):
            self.zoom(1 / 1.15)
        elif k == "-":
            self.zoom(1.15)
        elif k == "p":
            self.screenshot()
        elif k == "v":
            self.toggle_recording()
        elif k == "Escape":
            self.quit = True

    def set_mode(self, mode: str):
        if mode not in MODES:
            raise ValueError(f"colour mode '{mode}': choose one of {', '.join(MODES)}")
        self.mode = mode
        self._image = None

    def orbit(self, d_yaw: float, d_pitch: float):
        if self.dim == 2:
            return
        self.yaw += d_yaw
        self.pitch = min(math.radians(89), max(math.radians(-89), self.pitch + d_pitch))
        self._image = None

    def pan(self, dx: float, dy: float):
        """Move the view by fractions of its width / height."""
        cam = self.camera
        _, r, u, _ = cam.basis()
        span = self.ortho_height if self.dim == 2 else \
            2 * self.distance * math.tan(math.radians(cam.fov_deg) / 2)
        aspect = self.size[0] / self.size[1]
        self.target = self.target - dx * span * aspect * r + dy * span * u
        self._image = None

    def zoom(self, factor: float):
        if self.dim == 2:
            self.ortho_height *= factor
        else:
            self.distance *= factor
        self._image = None

    def drag(self, dx: float, dy: float, button: str = "LMB"):
        """A mouse drag by (dx, dy) in window fractions: left orbits, right pans."""
        if button == "LMB":
            self.orbit(-dx * 2 * math.pi, -dy * math.pi)
            if self.dim == 2:
                self.pan(dx, dy)
        else:
            self.pan(dx, dy)

    def set_value(self, key: str, value: float):
        """A what-if slider moved: takes effect at the next restart."""
        if key not in self.values:
            raise KeyError(f"no what-if slider '{key}': this case has {', '.join(self.values)}")
        self.values[key] = float(value)

    @property
    def pending(self) -> bool:
        """The sliders differ from the values the running case was built with."""
        return self.values != self.applied

    # ------------------------------------------------------------ pictures
    def clip(self):
        if self.clip_axis is None:
            return None
        axis = "xyz".index(self.clip_axis)
        point = self.lo + (self.hi - self.lo) * self.clip_offset
        normal = np.zeros(3)
        normal[axis] = 1.0
        return point, normal

    def status_lines(self) -> list[str]:
        sim = self.sim
        t = sim.t
        lines = [self.case.name,
                 (f"t = {t * 1000:.2f} ms" if t < 1 else f"t = {t:.3f} s")
                 + ("" if self.playing else "  (paused)") + ("  REC" if self.recording else ""),
                 f"fill {sim.reports.fill_fraction * 100:.0f} %   {sim.n_active:,} particles",
                 f"{sim.steps} steps, {self.steps_per_s:.0f} steps/s"]
        return lines

    def image(self) -> np.ndarray:
        """The current picture (height, width, 3) uint8: particles by the colour mode, with the
        status and colour bar overlaid."""
        if self._image is not None:
            return self._image
        from .post.colours import CMAPS, LABELS, colour_map, overlay, scale_for
        from .post.pictures import render_snapshot
        snap = self.sim.snapshot()
        case = self.case.to_dict()
        if self.mode == "fill":
            fm = self.sim.reports.fill_map()
            fm["dx"] = float(fm["dx"])
            arr = fm["arrival"]
            scale = (0.0, max(float(arr.max()) if (arr >= 0).any() else 0.0, 1e-6))
        else:
            fm = None
            scale = scale_for(self.mode, None, snap if self.mode == "temperature" else None, case)
            if self.mode == "temperature":
                scale = (min(scale[0], float(self.values.get("mould.temperature", scale[0]))),
                         scale[1])
        lut = colour_map(CMAPS[self.mode])
        img = render_snapshot(self._renderer, snap, self.mode, scale, lut, self.camera,
                              0.5 * self.sim.res.dx, fm, self.clip(), centre=self.target)
        self._image = overlay(img, self.status_lines(), scale, lut, LABELS[self.mode])
        return self._image

    def screenshot(self, path: str | Path | None = None) -> str:
        self.out.mkdir(parents=True, exist_ok=True)
        if path is None:
            path = self.out / f"screenshot_{len(self.screenshots):03d}.png"
        import imageio.v2 as iio
        iio.imwrite(path, self.image())
        self.screenshots.append(str(path))
        self.message = f"saved {path}"
        return str(path)

    def toggle_recording(self, path: str | Path | None = None):
        from .post.pictures import VideoWriter
        if self.recording is not None:
            self.recording.close()
            self.message = f"saved {self.recording.path} ({self.recording.frames} frames)"
            self.recorded.append(str(self.recording.path))
            self.recording = None
            return
        self.out.mkdir(parents=True, exist_ok=True)
        path = path or self.out / f"recording_{len(self.recorded):03d}.mp4"
        self.recording = VideoWriter(path, fps=30.0)
        self.message = f"recording to {path} (v stops)"

    def close(self):
        if self.recording is not None:
            self.toggle_recording()


# ---------------------------------------------------------------- availability and the window
HEADLESS_HINT = ("Render headless instead: 'taichi-cast run CASE' writes the fill and temperature "
                 "videos (renders/<case>/*.mp4), and 'taichi-cast render OUTDIR --color-by MODE' "
                 "re-renders a finished run.")


def viewer_unavailable(offscreen: bool = False) -> str | None:
    """Why the GGUI window cannot open here (None when it can)."""
    if sys.platform.startswith("linux") and not offscreen and \
            not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return ("there is no display (neither DISPLAY nor WAYLAND_DISPLAY is set), so no "
                "window can open. " + HEADLESS_HINT)
    if sys.platform.startswith("linux") and ctypes.util.find_library("vulkan") is None:
        return ("the viewer's window (Taichi GGUI) needs Vulkan and no Vulkan loader "
                "(libvulkan.so.1) is installed: install your GPU's Vulkan driver (on Debian or "
                "Ubuntu without a GPU: apt install mesa-vulkan-drivers libvulkan1). " + HEADLESS_HINT)
    return None


def run_window(ctl: ViewerController, offscreen: bool = False, frames: int | None = None,
               screenshot: str | None = None) -> dict:
    """The GGUI window over the controller until closed (or `frames` redraws, off-screen)."""
    import taichi as ti

    why = viewer_unavailable(offscreen)
    if why:
        raise TaichiCastError(f"the viewer cannot open: {why}")
    w, h = ctl.size
    try:
        window = ti.ui.Window(f"taichi-cast: {ctl.case.name}", (w, h), vsync=True,
                              show_window=not offscreen)
    except RuntimeError as err:
        raise TaichiCastError(f"the viewer's window could not open ({err}): Taichi "
                              f"GGUI needs a working Vulkan driver. " + HEADLESS_HINT) from None
    canvas, gui = window.get_canvas(), window.get_gui()
    last_cursor, drawn, t_start = None, 0, time.perf_counter()
    while window.running and not ctl.quit:
        if not offscreen:            # a hidden window has no events or cursor
            for e in window.get_events(ti.ui.PRESS):
                if e.key in (ti.ui.LMB, ti.ui.RMB, ti.ui.MMB):
                    continue
                ctl.key(e.key)
            cx, cy = window.get_cursor_pos()
            held = "LMB" if window.is_pressed(ti.ui.LMB) else \
                "RMB" if window.is_pressed(ti.ui.RMB) else None
            if held and last_cursor is not None and cx > PANEL_WIDTH:
                ctl.drag(cx - last_cursor[0], cy - last_cursor[1], held)
            last_cursor = (cx, cy) if held else None
        img = ctl.tick()
        # GGUI images are (width, height) with the origin at the bottom left
        canvas.set_image(np.ascontiguousarray(img[::-1].transpose(1, 0, 2)).astype(np.float32)
                         / 255.0)
        _panel(gui, ctl)
        drawn += 1
        if frames is not None and drawn >= frames:
            break
        if not offscreen:        # show() on a hidden window crashes GGUI; save_image draws it
            window.show()
    saved = None
    if screenshot:
        window.save_image(str(screenshot))
        saved = str(screenshot)
    ctl.close()
    if not offscreen:
        window.destroy()
    return {"frames": drawn, "seconds": time.perf_counter() - t_start, "screenshot": saved}


def _panel(gui, ctl: ViewerController):
    with gui.sub_window("taichi-cast", 0.005, 0.2, PANEL_WIDTH, 0.75) as p:
        if p.button("pause (space)" if ctl.playing else "play (space)"):
            ctl.key(" ")
        if p.button("one step (n)"):
            ctl.key("n")
        if p.button("restart (r)"):
            ctl.restart()
        p.text("colour by (c, 1-4):")
        for m in MODES:
            if p.button(("> " if m == ctl.mode else "  ") + m):
                ctl.set_mode(m)
        axis = ctl.clip_axis or "off"
        if p.button(f"clip plane: {axis} (x)"):
            ctl.key("x")
        if ctl.clip_axis is not None:
            off = p.slider_float("clip at", ctl.clip_offset, 0.0, 1.0)
            if abs(off - ctl.clip_offset) > 1e-6:
                ctl.clip_offset = off
                ctl._image = None
        p.text("what if (applied on restart):")
        for s in ctl.sliders:
            v = p.slider_float(s["label"], ctl.values[s["key"]], s["lo"], s["hi"])
            # the widget hands back float32: only a real move changes the value
            if abs(v - ctl.values[s["key"]]) > 1e-6 * (s["hi"] - s["lo"]):
                ctl.set_value(s["key"], v)
        if ctl.pending and p.button("apply and restart"):
            ctl.restart()
        if p.button("screenshot (p)"):
            ctl.screenshot()
        if p.button("stop recording (v)" if ctl.recording else "record MP4 (v)"):
            ctl.toggle_recording()
        if ctl.message:
            p.text(ctl.message[:90])
