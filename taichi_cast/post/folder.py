"""The output folder of a run: its layout, in one place (a contract other scripts rely on).

    DIR/frames/frame_00000.npz ...  t, x, v, rho, p, T, H, fs, kind, material, mass, t_frozen,
                                    t_solid, cooling_rate, thermal_gradient, niyama
                                    (see Simulation.snapshot); zlib-compressed (savez_compressed)
    DIR/fill_map.npz                the cavity lattice (origin, dx, cavity mask) and the time each
                                    cavity cell first held melt (arrival, -1 never)
    DIR/case.resolved.toml          the case with every default and derived value filled in
    DIR/run.json                    versions, arch, particle counts, steps, timings, status, the
                                    stages (flow / heat-only), the solidification, fill, outflow
                                    and defect summaries (the manifest)
    DIR/summary.json                the headline numbers: fill time and fraction, solidification
                                    time, defect flags with where, particles, steps, wall time
    DIR/checkpoints/checkpoint_00012.npz   the whole state at a frame, for --resume (the last
                                    two kept; run/checkpoint.py)
    DIR/<mode>.mp4, DIR/png_<mode>/ the [render] videos and their PNGs (post/pictures.py), one per
                                    mode: by default only the key frames (KEY_FRAMES:
                                    end_of_fill.png, mid_solidification.png, last.png), with
                                    [render] png = "all" every frame (frame_00000.png ...)
    DIR/result_maps.png, history.png, result_solidification_3d.png, result_surface_3d.png,
    result_porosity.png             result pictures (post/results.py); the last frame also holds
                                    `porosity` and `pipe` after the feeding analysis
                                    (analysis/feeding.py)
    DIR/casting_surface.vtk         3D runs: the final casting's surface with its solidification
                                    time, fill time, T and fs per vertex (post/surface.py)
    DIR/surface/melt_00000.vtk ...  with --surface-mesh: every frame's melt surface, and
                                    melt.pvd, the series (or .obj / .ply: --surface-format)
    DIR/paraview/                   melt and mould VTU series with .pvd indexes (post/paraview.py)
    DIR/diagnostic.npz, .png        the state where a run went unstable, suspects marked
    DIR/variant.toml, variant.json, run.log   a sweep variant's case, its record (the key of its
                                    case and options, status, error, wall time, host) and the
                                    run's stderr (run/sweeps.py)

Files are written to a temporary name and renamed (os.replace), so a file that exists is
complete. Frames are read with allow_pickle=False: opening a run folder never runs code.
"""
from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FRAMES = "frames"
MANIFEST = "run.json"
SUMMARY = "summary.json"
RESOLVED_CASE = "case.resolved.toml"
FILL_MAP = "fill_map.npz"
CHECKPOINTS = "checkpoints"
PARAVIEW = "paraview"
DIAGNOSTIC = "diagnostic.npz"
DIAGNOSTIC_PICTURE = "diagnostic.png"
RESULT_MAPS = "result_maps.png"
RESULT_POROSITY = "result_porosity.png"
HISTORY = "history.png"
SOLIDIFICATION_3D = "result_solidification_3d.png"
SURFACE_MAPS_3D = "result_surface_3d.png"
CASTING_SURFACE = "casting_surface.vtk"
SURFACE = "surface"
VARIANT_CASE = "variant.toml"
VARIANT = "variant.json"
RUN_LOG = "run.log"
# the frames that get a PNG of their own by default ([render] png = "key"; RunFolder.key_frames)
KEY_FRAMES = ("end_of_fill", "mid_solidification", "last")
# the numbered files: frames/frame_00012.npz, png_<mode>/frame_00012.png ([render] png = "all"),
# checkpoints/checkpoint_00012.npz and format 1's checkpoint_00012.ckpt (never read, refused)
FRAME_PATTERN = "frame_*.npz"
FRAME_PICTURE_PATTERN = "frame_*.png"
CHECKPOINT_PATTERN = "checkpoint_*.npz"
LEGACY_CHECKPOINT_PATTERN = "checkpoint_*.ckpt"
CHECKPOINT_TEMPLATE = "checkpoint_NNNNN.npz"     # a checkpoint's name, for messages
PNG_PATTERN = "png_*"
VIDEO_PATTERN = "*.mp4"

# what a run writes into its folder: cleared by --overwrite (nothing else there is touched,
# except the videos and PNG folders, <mode>.mp4 and png_<mode>/)
RUN_OUTPUTS = (FRAMES, CHECKPOINTS, PARAVIEW, MANIFEST, SUMMARY, FILL_MAP, RESOLVED_CASE,
               DIAGNOSTIC, DIAGNOSTIC_PICTURE, RESULT_MAPS, RESULT_POROSITY, HISTORY, SOLIDIFICATION_3D,
               SURFACE_MAPS_3D, CASTING_SURFACE, SURFACE)


def atomic_write_bytes(path: str | Path, data: bytes):
    """Write `data` to a temporary name beside `path`, then rename it over `path`."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
    os.replace(tmp, path)


def atomic_write_text(path: str | Path, text: str):
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, obj, **kw):
    atomic_write_bytes(path, (json.dumps(obj, indent=2, **kw) + "\n").encode())


def atomic_write_npz(path: str | Path, arrays: dict, compressed: bool = False):
    """An .npz written to NAME.tmp.npz, then renamed."""
    path = Path(path)
    tmp = path.with_name(path.stem + ".tmp.npz")
    (np.savez_compressed if compressed else np.savez)(tmp, **arrays)
    os.replace(tmp, path)


def load_npz(path: str | Path) -> dict:
    """Every array of an .npz, read without pickle."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def frame_stem(k: int) -> str:
    """12 -> frame_00012: the name, less its suffix, of frame 12 and of its picture."""
    return f"frame_{k:05d}"


def checkpoint_name(frame: int) -> str:
    """12 -> checkpoint_00012.npz: the checkpoint taken at frame number 12."""
    return f"checkpoint_{frame:05d}.npz"


def legacy_checkpoint_name(frame: int) -> str:
    """12 -> checkpoint_00012.ckpt: format 1's name for it (a pickle: never read, refused)."""
    return f"checkpoint_{frame:05d}.ckpt"


def frame_index(path: str | Path) -> int:
    """frames/frame_00012.npz -> 12 (and checkpoint_00012.npz, frame_00012.png)."""
    return int(Path(path).stem.split("_")[1])


@dataclass(frozen=True)
class ResolvedNumbers:
    """What the pictures read back from case.resolved.toml, typed: the case's name, its dim,
    the particle spacing dx (m) and sph.smoothing_ratio (h = ratio * dx)."""
    name: str
    dim: int
    spacing: float
    smoothing_ratio: float

    @classmethod
    def of(cls, case: dict) -> "ResolvedNumbers":
        """From the resolved case as a dict (RunFolder.resolved_case)."""
        from ..case.models import SPHSettings
        sph = case["sph"]
        # a resolved case written before smoothing_ratio was filled in: the case's own default
        default_ratio = SPHSettings.model_fields["smoothing_ratio"].default
        return cls(name=str(case.get("name", "")), dim=int(case.get("dim", 3)),
                   spacing=float(sph["spacing"]),
                   smoothing_ratio=float(sph.get("smoothing_ratio", default_ratio)))


class RunFolder:
    """A run's output folder: the names of its files, atomic writers and readers of them."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def __repr__(self):
        return f"RunFolder({str(self.path)!r})"

    def __fspath__(self):
        return str(self.path)

    # ---------------------------------------------------------------- names
    @property
    def frames_dir(self) -> Path:
        return self.path / FRAMES

    @property
    def manifest_path(self) -> Path:
        return self.path / MANIFEST

    @property
    def summary_path(self) -> Path:
        return self.path / SUMMARY

    @property
    def resolved_case_path(self) -> Path:
        return self.path / RESOLVED_CASE

    @property
    def fill_map_path(self) -> Path:
        return self.path / FILL_MAP

    @property
    def checkpoints_dir(self) -> Path:
        return self.path / CHECKPOINTS

    @property
    def surface_dir(self) -> Path:
        return self.path / SURFACE

    @property
    def casting_surface_path(self) -> Path:
        return self.path / CASTING_SURFACE

    @property
    def surface_maps_picture(self) -> Path:
        return self.path / SURFACE_MAPS_3D

    @property
    def paraview_dir(self) -> Path:
        return self.path / PARAVIEW

    @property
    def diagnostic_path(self) -> Path:
        return self.path / DIAGNOSTIC

    @property
    def diagnostic_picture(self) -> Path:
        return self.path / DIAGNOSTIC_PICTURE

    @property
    def result_maps_picture(self) -> Path:
        return self.path / RESULT_MAPS

    @property
    def porosity_picture(self) -> Path:
        return self.path / RESULT_POROSITY

    @property
    def history_picture(self) -> Path:
        return self.path / HISTORY

    @property
    def solidification_picture(self) -> Path:
        return self.path / SOLIDIFICATION_3D

    @property
    def variant_case_path(self) -> Path:
        return self.path / VARIANT_CASE

    @property
    def variant_path(self) -> Path:
        return self.path / VARIANT

    @property
    def run_log_path(self) -> Path:
        return self.path / RUN_LOG

    def frame_path(self, k: int) -> Path:
        return self.frames_dir / f"{frame_stem(k)}.npz"

    def checkpoint_path(self, frame: int) -> Path:
        """checkpoints/checkpoint_00012.npz: the checkpoint taken at frame number `frame`."""
        return self.checkpoints_dir / checkpoint_name(frame)

    def video_path(self, mode: str) -> Path:
        return self.path / f"{mode}.mp4"

    def png_dir(self, mode: str) -> Path:
        return self.path / f"png_{mode}"

    def frame_picture(self, mode: str, k: int) -> Path:
        """png_<mode>/frame_00012.png: frame 12's picture ([render] png = "all")."""
        return self.png_dir(mode) / f"{frame_stem(k)}.png"

    # ---------------------------------------------------------------- what is there
    def is_run(self) -> bool:
        """A run's output folder: frames/ and run.json."""
        return self.frames_dir.is_dir() and self.manifest_path.is_file()

    def held(self) -> list[str]:
        """The names that show a run is already here: frames written, checkpoints kept, and the
        run.json of such a run. A folder whose run wrote no frame (it failed while the case was
        being built) holds nothing to keep: the next run takes it."""
        held = [FRAMES] if self.has_frames() else []
        if self.checkpoints_dir.is_dir() and any(self.checkpoints_dir.iterdir()):
            held.append(CHECKPOINTS)
        return [MANIFEST, *held] if held and self.manifest_path.is_file() else held

    def frames(self) -> list[Path]:
        """The frame files, in order (not a temporary one left by a crash while writing)."""
        return sorted(p for p in self.frames_dir.glob(FRAME_PATTERN) if ".tmp" not in p.name)

    def pictures(self, mode: str) -> list[Path]:
        """png_<mode>/frame_00000.png ...: every frame's picture ([render] png = "all")."""
        return sorted(self.png_dir(mode).glob(FRAME_PICTURE_PATTERN))

    def has_frames(self) -> bool:
        return bool(self.frames()) if self.frames_dir.is_dir() else False

    def frame_count(self) -> int:
        return len(self.frames())

    # ---------------------------------------------------------------- readers
    def frame(self, k: int = -1, keys=None) -> dict:
        """Frame number k of the list of frames (negative from the end), every array or `keys`."""
        return self.read_frame(self.frames()[k], keys)

    @staticmethod
    def read_frame(path: str | Path, keys=None) -> dict:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in (z.files if keys is None else keys)}

    def frame_size(self, k: int = -1) -> int:
        """Particles in frame k (reads only its kind array)."""
        return len(self.frame(k, ("kind",))["kind"])

    def frame_times(self) -> np.ndarray:
        """The simulated time of every frame, in order."""
        return np.asarray([float(self.read_frame(f, ("t",))["t"]) for f in self.frames()])

    def manifest(self) -> dict:
        return json.loads(self.manifest_path.read_text())

    def key_frames(self) -> dict:
        """The frames that get a picture of their own ([render] png = "key"), by name (KEY_FRAMES),
        each {"frame": its index in frames(), "t": s}; a name is absent when its moment never
        came:
            end_of_fill         the first frame at or after the fill time (run.json's
                                fill.fill_time_s); in a run whose cavity never filled, the first
                                frame at or after the end of the flow stage (solidification.
                                heat_only_since_s); neither (or no summaries yet, a run still
                                going): absent
            mid_solidification  the first frame with half of the melt's mass solid (the
                                mass-weighted mean fs of the MELT_KINDS particles >= 0.5)
            last                the last frame
        Reads only t, kind, fs and mass of each frame."""
        from ..kinds import MELT_KINDS
        frames = self.frames()
        if not frames:
            return {}
        try:
            m = self.manifest()
        except (OSError, json.JSONDecodeError):
            m = {}
        t_fill = (m.get("fill") or {}).get("fill_time_s")
        if t_fill is None:
            t_fill = (m.get("solidification") or {}).get("heat_only_since_s")
        out, mid = {}, None
        for k, f in enumerate(frames):
            snap = self.read_frame(f, ("t", "kind", "fs", "mass"))
            t = float(snap["t"])
            if t_fill is not None and "end_of_fill" not in out and t >= t_fill - 1e-9:
                out["end_of_fill"] = {"frame": k, "t": t}
            melt = np.isin(snap["kind"], MELT_KINDS)
            if mid is None and melt.any() and np.average(
                    snap["fs"][melt], weights=snap["mass"][melt].astype(np.float64)) >= 0.5:
                mid = {"frame": k, "t": t}
        if mid is not None:
            out["mid_solidification"] = mid
        out["last"] = {"frame": len(frames) - 1, "t": t}
        return {name: out[name] for name in KEY_FRAMES if name in out}

    def sizes(self) -> dict:
        """Bytes in the folder, in all and by part: frames, videos (*.mp4), pngs (png_*/),
        paraview, surfaces (surface/ and casting_surface.vtk), checkpoints and other (run.json,
        summary, pictures, fill map, ...)."""
        parts = dict.fromkeys(("frames", "videos", "pngs", "paraview", "surfaces", "checkpoints",
                               "other"), 0)
        for p in self.path.rglob("*"):
            if not p.is_file() or p.is_symlink():
                continue
            top = p.relative_to(self.path).parts[0]
            part = ("frames" if top == FRAMES else "paraview" if top == PARAVIEW
                    else "checkpoints" if top == CHECKPOINTS
                    else "surfaces" if top in (SURFACE, CASTING_SURFACE)
                    else "pngs" if top.startswith("png_") and top != p.name
                    else "videos" if top == p.name and p.suffix == ".mp4" else "other")
            parts[part] += p.stat().st_size
        return {"total": sum(parts.values()), **parts}

    def summary(self) -> dict:
        return json.loads(self.summary_path.read_text())

    def resolved_case(self) -> dict:
        """case.resolved.toml as a dict (every default and derived value filled in)."""
        from ..case import tomllib
        return tomllib.loads(self.resolved_case_path.read_text())

    def numbers(self) -> ResolvedNumbers:
        """The resolved case's name, dim, spacing and smoothing ratio, typed (ResolvedNumbers)."""
        return ResolvedNumbers.of(self.resolved_case())

    def fill_map(self) -> dict:
        """origin, dx (a float), cavity, arrival."""
        fm = load_npz(self.fill_map_path)
        fm["dx"] = float(fm["dx"])
        return fm

    def variant(self) -> dict | None:
        """A sweep variant's variant.json, None when missing or unreadable."""
        try:
            return json.loads(self.variant_path.read_text())
        except (OSError, json.JSONDecodeError):
            return None

    # ---------------------------------------------------------------- writers (atomic)
    def write_frame(self, k: int, snap: dict):
        # compressed (zlib): a frame of the 2D demo (1,911 particles) is 4-5x smaller for 2 ms
        # more per write, a 3D one of 42,700 (gravity_plate) 12x for 45 ms; a frame comes every
        # few hundred steps (0.2-1 s of the demo's step loop, 11 s of the 3D one), so that is
        # about 1 % of the demo's run and 0.4 % of the 3D one (docs/outputs.md)
        atomic_write_npz(self.frame_path(k), snap, compressed=True)

    def update_frame(self, path: str | Path, arrays: dict):
        """Add or replace arrays of a written frame (the feeding analysis's porosity), keeping
        every other array; rewritten compressed to a temporary name and renamed, as any frame."""
        snap = load_npz(path)
        snap.update(arrays)
        atomic_write_npz(path, snap, compressed=True)

    def write_manifest(self, manifest: dict):
        atomic_write_json(self.manifest_path, manifest)

    def write_summary(self, summary: dict):
        atomic_write_json(self.summary_path, summary)

    def write_resolved_case(self, text: str):
        atomic_write_text(self.resolved_case_path, text)

    def write_fill_map(self, fill_map: dict):
        atomic_write_npz(self.fill_map_path, fill_map, compressed=True)

    def write_diagnostic(self, snap: dict):
        atomic_write_npz(self.diagnostic_path, snap)

    def write_variant_case(self, text: str):
        atomic_write_text(self.variant_case_path, text)

    def write_variant(self, record: dict):
        atomic_write_json(self.variant_path, record)

    def write_run_log(self, text: str):
        atomic_write_text(self.run_log_path, text)

    # ---------------------------------------------------------------- housekeeping
    def clear_outputs(self):
        """Remove what a run writes here (RUN_OUTPUTS, <mode>.mp4, png_<mode>/); nothing else."""
        for name in RUN_OUTPUTS:
            target = self.path / name
            if target.is_dir():
                shutil.rmtree(target)
            elif target.exists():
                target.unlink()
        for old in list(self.path.glob(PNG_PATTERN)) + list(self.path.glob(VIDEO_PATTERN)):
            shutil.rmtree(old) if old.is_dir() else old.unlink()

    def remove_frames_after(self, k: int | None):
        """Delete the frames after number k (all of them when k is None) and any temporary
        frame file left by a crash."""
        for old in self.frames_dir.glob(FRAME_PATTERN):
            if ".tmp" in old.name or k is None or frame_index(old) > k:
                old.unlink()
