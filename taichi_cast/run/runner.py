"""Running a case to disk: `run_case` composes a Simulation and a RunRecorder.

The RunRecorder is everything a run leaves in its output folder (the layout is RunFolder's,
post/folder.py): it prepares the folder (refusing to clobber a run, finding the checkpoint to
resume from), writes case.resolved.toml and the manifest run.json, a frame at every output time
with a checkpoint when one is due, stops at a frame on SIGINT / SIGTERM, and at the end writes
fill_map.npz, run.json and summary.json with the summaries, whatever way the run ended.
"""
from __future__ import annotations

import errno
import hashlib
import platform
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from ..version import __version__
from ..case import Case, dump_case
from ..case.models import INTERFACE_TABLES
from ..errors import InstabilityError, RunInterrupted, TaichiCastError
from ..kinds import KIND_NAMES, MELT_KINDS
from ..post.folder import RunFolder
from ..post.results import history_row
from . import checkpoint as ckpt
from .progress import Progress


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
    if case.mould is not None and case.mould.material is not None:
        # the interface coefficient used (a default by material is written out)
        # (a temperature-dependent table stays named: its value at the liquidus is in run.json)
        mould = update.get("mould", case.mould)
        given = case.mould.interface_htc
        update["mould"] = mould.model_copy(update={
            "interface_htc": given if given in INTERFACE_TABLES else (
                r.interface_htc if r.interface_htc > 0 else "perfect")})
    # whether the free surfaces lost heat (unset: on wherever heat was computed)
    update["thermal"] = case.thermal.model_copy(update={"free_surface_loss": bool(r.surface_loss)})
    return case.model_copy(update=update)


def summary(manifest: dict) -> dict:
    """The headline numbers of a run, from its manifest (run.json has the detail)."""
    fill = manifest.get("fill", {})
    if not fill.get("applies", True):
        fill = {}                      # no pour or shot: there is no fill to report
    sol = manifest.get("solidification", {})
    d = manifest.get("defects", {})
    out = manifest.get("outflow", {})
    flags = {k: d[k]["flag"] for k in ("misrun", "cold_shut", "entrapment") if k in d}
    return {
        "case": manifest["case"], "status": manifest["status"],
        "fill_time_s": fill.get("fill_time_s"), "filled_fraction": fill.get("fill_fraction"),
        "filled_by": fill.get("filled_by"), "fill_ended_by": fill.get("ended_by"),
        "mass_poured_kg": fill.get("mass_poured_kg"),
        "time_to_full_solidification_s": sol.get("time_to_full_solidification_s"),
        "min_melt_temperature_C": (sol.get("melt_temperature") or {}).get("min"),
        "defect_flags": flags,
        "defects": d,
        "outflow_kg": {k: v["mass_kg"] for k, v in out.items()},
        "feeding": _feeding_headline(manifest),
        "particles": manifest["particles"], "steps": manifest["steps"],
        "simulated_s": manifest["simulated_time"], "wall_s": manifest["wall_s"],
    }


def _feeding_headline(manifest: dict) -> dict | None:
    """summary.json's `feeding` (analysis/feeding.py headline), or why it was not analysed."""
    report = manifest.get("feeding")
    if not report:
        return None
    if not report.get("analysed"):
        return {"analysed": False, "why": report.get("why")}
    from ..analysis.feeding import headline
    return {"analysed": True, **headline(report)}


def _sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def case_hash(case: Case) -> str:
    return hashlib.sha256(dump_case(case).encode()).hexdigest()


class _Signals:
    """SIGINT / SIGTERM ask the run to stop at the next frame; a second one stops at once."""

    def __init__(self):
        self.received: int | None = None
        self._old = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.received is not None:           # asked twice: no more waiting
            signal.signal(signum, signal.SIG_DFL)
            raise KeyboardInterrupt
        self.received = signum
        print(f"\ntaichi-cast: {signal.Signals(signum).name} received: finishing the current "
              f"frame, then a checkpoint (send it again to stop at once)", file=sys.stderr)

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


def _disk_error(err: OSError, out: Path) -> TaichiCastError:
    if err.errno == errno.ENOSPC:
        return TaichiCastError(
            f"the disk holding '{out}' is full ({err.filename or 'while writing'}): the run "
            f"stopped; every file already written is complete (written under a temporary name, "
            f"then renamed). Free space, then continue with --resume, or choose another --out.")
    return TaichiCastError(f"cannot write into '{out}': {err.strerror} "
                           f"({err.filename or ''}). Choose another --out.")


class _Stop(Exception):
    def __init__(self, frame: int):
        self.frame = frame


# a cup full within this much of the fill threshold is a full mould with the air its melt sealed
# in (reported as entrapment); further below, the pour could not get in (a choked sprue)
FILL_TOLERANCE = 0.10
HISTORY_COLUMNS = ["t_s", "fill_fraction", "melt_T_mean_C", "melt_T_min_C", "solid_fraction_mean"]


class RunRecorder:
    """Everything a run writes into its output folder, in the order a run needs it:

        rec = RunRecorder(case, out)
        rec.prepare(overwrite, resume)      # the folder; refusals; the checkpoint to resume from
        sim = Simulation(case)
        rec.start(sim, setup_s)             # restore the checkpoint; case.resolved.toml, run.json
        with rec.signals:
            sim.run(end_time=rec.end, fps=rec.fps, on_frame=rec.on_frame,
                    progress=rec.progress, resume_frame=rec.resume_frame)   # frames, checkpoints
        rec.finish()                        # (also after an error) fill map, run.json, summary

    `manifest` is the run.json being written; `status` goes running -> completed / interrupted /
    unstable / failed (disk)."""

    def __init__(self, case: Case, out: str | Path, arch: str = "cpu",
                 end_time: float | None = None, quiet: bool = False):
        self.case = case
        self.folder = RunFolder(out)
        self.out = self.folder.path
        self.arch = arch
        self.quiet = quiet
        self.end = case.end_time if end_time is None else end_time
        # a short run still gets frames enough to watch (a generated 3D case's 10 fps gave a
        # 0.3 s run four frames)
        self.fps = max(case.output.fps, (case.output.min_frames - 1) / self.end)
        self.digest = case_hash(case)
        self.signals = _Signals()
        self.sim = None
        self.manifest: dict = {}
        self.history: list = []  # per frame: t, fill fraction, melt T mean / min, f_s mean
        self.resumed: dict | None = None
        self.stop: _Stop | None = None
        self._payload = None
        self._wall_before = 0.0
        self._t0 = None
        self._last_ckpt = {"t": 0.0, "wall": 0.0}
        self._bar = None

    @property
    def resume_frame(self) -> int | None:
        return None if self.resumed is None else self.resumed["frame"]

    # ---------------------------------------------------------------- before the Simulation
    def prepare(self, overwrite: bool = False, resume: bool = False):
        """Create the folder; refuse to replace a run unless overwrite or resume; with resume,
        find the newest valid checkpoint of this very case; drop the frames after it."""
        folder, out = self.folder, self.out
        try:
            out.mkdir(parents=True, exist_ok=True)
            held = folder.held()
            if held and not (overwrite or resume):
                raise TaichiCastError(
                    f"'{out}' already holds a run ({', '.join(held)}): add --overwrite to replace "
                    f"it, --resume to continue it from its last checkpoint, or choose another "
                    f"--out.")
            if (overwrite or not held) and not resume:
                folder.clear_outputs()          # also what a run that wrote no frame left
            folder.frames_dir.mkdir(exist_ok=True)
        except OSError as err:
            raise TaichiCastError(f"cannot create the output folder '{out}': {err.strerror}. "
                                  f"Choose another --out.") from None
        if resume:
            ckpt_dir = folder.checkpoints_dir
            found = ckpt.latest(ckpt_dir)
            if found is None and ckpt.legacy_refusal(ckpt_dir):
                raise TaichiCastError(ckpt.legacy_refusal(ckpt_dir))
            if found is None:
                raise TaichiCastError(
                    f"--resume: '{ckpt_dir}' holds no valid checkpoint"
                    + (" (the files there are damaged or cut short)" if ckpt.checkpoints(ckpt_dir)
                       else "") + ". Run without --resume, adding --overwrite to start again.")
            path, payload, skipped = found
            if payload["case_sha256"] != self.digest:
                raise TaichiCastError(
                    f"--resume: the case differs from the one checkpointed in '{out}' (another "
                    f"case file, --set, --quick or --end-time?). Give the same case and options, "
                    f"or --overwrite to start again.")
            self._payload = payload
            self.resumed = {"checkpoint": str(path), "frame": payload["runner"]["frame"],
                            "t": payload["runner"]["t"],
                            "skipped_damaged": [str(p) for p in skipped]}
            for p in skipped:
                print(f"taichi-cast: {p.name} is damaged or cut short: skipped", file=sys.stderr)
        # a resume keeps the frames up to its checkpoint; later ones are written again
        folder.remove_frames_after(self.resume_frame)

    # ---------------------------------------------------------------- with the Simulation
    def start(self, sim, setup_s: float):
        """Put the checkpointed state back (on a resume), write case.resolved.toml and the
        initial manifest, open the progress bar and start the clocks."""
        self.sim = sim
        case, res = self.case, sim.res
        if self.resumed is not None:
            try:
                ckpt.restore(sim, self._payload["state"])
            except ckpt.CheckpointMismatch as err:
                raise TaichiCastError(
                    f"--resume: {Path(self.resumed['checkpoint']).name} does not fit the "
                    f"simulation of this version of taichi_cast ({err}); it was written by "
                    f"another version. Run again with --overwrite to start anew.") from None
            self.history = self._payload["runner"]["history"]
            self._wall_before = self._payload["runner"]["wall_s"]
            self._payload = None
            print(f"taichi-cast: resuming from {Path(self.resumed['checkpoint']).name} (frame "
                  f"{self.resumed['frame']}, t = {self.resumed['t']:.6g} s)", file=sys.stderr)
        self.folder.write_resolved_case(dump_case(resolved_case(case, sim)))
        stls = {}
        if case.mould is not None and case.mould.stl:
            stls[case.mould.stl] = _sha256(case.mould.stl)
        m = self.manifest = {
            "case": case.name, "status": "running", "arch": self.arch, "versions": versions(),
            "case_sha256": self.digest, "stl_sha256": stls,
            # nothing in a run is random: the same case on the same arch gives the same frames
            "seed": None, "random_numbers": "none drawn",
            "particles": sim.reports.counts(), "materials": sim.res.materials.names,
            "kind_codes": {str(k): name for k, name in KIND_NAMES.items()},
            "resolved": {"h0": res.h0, "support_radius": res.support,
                         "sound_speed": res.sound_speed, "wall_layers": res.wall_layers,
                         "thermal_active": sim.res.thermal_active, "heat_every": sim.res.heat_every,
                         # conduction passes per pass of the mould's pairs among themselves
                         "mould_passes": res.mould_passes,
                         "diffusion_dt": sim.res.dt_heat if sim.res.thermal_active else None,
                         "interface_constant": sim.res.interface_C,
                         "interface_htc": res.interface_htc or "perfect",
                         "interface_htc_source": res.interface_htc_source,
                         "free_surface_loss": res.surface_loss,
                         "property_tables": res.law_nodes},
            "end_time": self.end, "frame_rate": self.fps, "frames": 0, "steps": 0,
            "simulated_time": 0.0,
            "setup_s": setup_s, "wall_s": 0.0, "command": sys.argv,
            "warnings": list(res.warnings), "checkpoints": [], "resumed": self.resumed,
        }
        if sim.mould_sample is not None:
            m["mould"] = sim.mould_sample.facts()
            m["warnings"] += [f"mould: {w}" for w in sim.mould_sample.report.warnings]
        for w in res.warnings:
            print(f"taichi-cast: warning: {w}", file=sys.stderr)
        if not self.quiet:
            self._bar = Progress(solidifies=sim.ends_when_solid and sim.res.thermal_active,
                                 pour=sim.pour is not None)
        self._t0 = time.perf_counter()
        self._last_ckpt = {"t": sim.t, "wall": self._t0}

    def wall_s(self) -> float:
        """Wall seconds of the run so far, those before a resume included."""
        return self._wall_before + time.perf_counter() - self._t0

    def on_frame(self, sim, k: int):
        """Simulation.run's frame callback: the frame, its history row, a checkpoint when due
        (or asked for by a signal, which then stops the run here)."""
        snap = sim.snapshot()
        self.folder.write_frame(k, snap)
        self.manifest["frames"] = k + 1
        self.history.append(history_row(snap, sim.reports.fill_fraction))
        if self._bar is not None:
            self._bar.frame(sim.t, sim.stage, sim.reports.fill_fraction, self.history[-1][4],
                            self.wall_s())
        if k == 0:
            return
        out = self.case.output
        due = (out.checkpoint_interval is not None
               and sim.t - self._last_ckpt["t"] >= out.checkpoint_interval * (1 - 1e-9)) or \
            time.perf_counter() - self._last_ckpt["wall"] >= out.checkpoint_wall_interval
        if due or self.signals.received is not None:
            self.write_checkpoint(k)
        if self.signals.received is not None:
            raise _Stop(k)

    def progress(self, t: float):
        if self._bar is not None:
            self._bar.step(min(t, self.end))

    def write_checkpoint(self, k: int):
        sim, ckpt_dir = self.sim, self.folder.checkpoints_dir
        ckpt.write(ckpt.path_for(ckpt_dir, k),
                   {"format": ckpt.FORMAT, "case_sha256": self.digest, "state": ckpt.capture(sim),
                    "runner": {"frame": k, "t": sim.t, "history": self.history,
                               "wall_s": self.wall_s()}})
        ckpt.prune(ckpt_dir)
        self.manifest["checkpoints"] = [p.name for p in ckpt.checkpoints(ckpt_dir)]
        self._last_ckpt.update(t=sim.t, wall=time.perf_counter())

    def write_manifest(self):
        self.folder.write_manifest(self.manifest)

    # ---------------------------------------------------------------- how it ended
    def interrupted(self, stop: "_Stop"):
        self.stop = stop
        self.manifest["status"] = "interrupted"

    def unstable(self, err: Exception):
        self.manifest["status"] = "unstable"
        self.manifest["error"] = str(err)
        _diagnostic(self.sim, self.folder)

    def disk_failed(self, err: OSError) -> TaichiCastError:
        self.manifest["status"] = "failed (disk)"
        return _disk_error(err, self.out)

    def finish(self):
        """The final manifest, whatever way the run ended: counters, timings, health, stages
        and the solidification, fill, outflow and defect summaries; fill_map.npz, run.json and
        summary.json."""
        sim, m, case = self.sim, self.manifest, self.case
        if self._bar is not None:
            self._bar.close()
        m["frames"] = self.folder.frame_count()
        m.update({
            "steps": sim.steps, "simulated_time": sim.t, "wall_s": self.wall_s(),
            "compile_s": sim.compile_s, "health": sim.reports.health(),
            "fluid_mass_initial": sim.initial_mass, "fluid_mass_final": sim.reports.fluid_mass(),
            "stages": sim.reports.stage_stats(), "numerics": sim.reports.numerics_summary(),
            "solidification": sim.reports.solidification_summary(),
            "fill": sim.reports.fill_summary(), "outflow": sim.reports.outflow_summary(),
            "history": {"columns": list(HISTORY_COLUMNS), "rows": self.history},
        })
        compaction = m["numerics"].get("compaction") or {}
        if "warning" in compaction:
            m["warnings"].append(f"numerics: {compaction['warning']}")
            print(f"taichi-cast: warning: {compaction['warning']}", file=sys.stderr)
        from .. import runtime
        if runtime.profiling():
            # --profile: Taichi's kernel profiler, summed per kernel (docs/benchmarks.md)
            m["profile"] = runtime.kernel_profile()
        try:
            self.folder.write_fill_map(sim.reports.fill_map())
            if sim.finished and m["status"] == "completed":
                m["status"] = ("completed (cavity full)" if case.process.until == "filled"
                               else "completed (all melt solid)")
            fill = m["fill"]
            short = (not fill["filled"] or
                     fill["fill_fraction"] < case.process.fill_threshold - FILL_TOLERANCE)
            if m["status"].startswith("completed") and fill.get("ended_by") is not None \
                    and short:
                # a pour that ended short of the fill threshold is not plainly completed, also
                # when it ended as "cup full" (a sprue that could not take the pour backs the
                # melt up into the cup with the casting far from full)
                pct = f"{100 * fill['fill_fraction']:.1f} %"
                m["status"] = ("completed (all melt solid; filled " + pct + " of the cavity)"
                               if m["status"] == "completed (all melt solid)"
                               else f"completed (filled {pct} of the cavity)")
                warning = (f"the pour ended ({fill['ended_by']}) with {pct} of the cavity "
                           f"filled (process.fill_threshold "
                           f"{100 * case.process.fill_threshold:.3g} %)")
                m["warnings"].append(warning)
                print(f"taichi-cast: warning: {warning}", file=sys.stderr)
            if sim.steps:
                m["particle_steps_per_s"] = sim.n * sim.steps / max(m["wall_s"], 1e-9)
            m["defects"] = sim.reports.defect_summary()
            m["feeding"] = self.feeding()
            self.write_manifest()
            self.folder.write_summary(summary(m))
        except OSError as err:
            raise _disk_error(err, self.out) from None

    def feeding(self) -> dict:
        """The feeding and shrinkage-porosity analysis (analysis/feeding.py) over the frames
        just written, for run.json's `feeding`; the per-particle porosity and pipe go into the
        last frame. Only for a run that completed with some solidification of a melt whose
        material shrinks; otherwise {"analysed": False, "why": ...}. A failure of the analysis
        is reported there and as a warning: it never changes how the run ended."""
        from ..analysis import feeding
        m, sim = self.manifest, self.sim
        sol = m.get("solidification") or {}
        mats = {name: self.case.material(name, missing_ok=True) for name in sim.res.materials.names}
        shrinks = [n for n, mat in mats.items() if mat is not None and mat.is_melt
                   and mat.solidification_shrinkage > 0]
        why = (None if m["status"].startswith("completed") else f"the run is {m['status']}")
        if why is None and not shrinks:
            why = ("no melt material with a solidification_shrinkage > 0 (set it in "
                   "[materials.NAME] to analyse feeding)")
        if why is None and not sol.get("solid_fraction_mean"):
            why = "no melt solidified in this run (run it longer: end_time)"
        if why is not None:
            return {"analysed": False, "why": why}
        t0 = time.perf_counter()
        try:
            result = feeding.analyse_run(self.folder, material_names=list(sim.res.materials.names))
            feeding.write_porosity(self.folder, result)
        except Exception as err:         # post-processing: its failure must not fail the run
            warning = f"feeding analysis skipped: {type(err).__name__}: {err}"
            m["warnings"].append(warning)
            print(f"taichi-cast: warning: {warning}", file=sys.stderr)
            return {"analysed": False, "why": str(err)}
        report = result.report
        report["seconds"] = time.perf_counter() - t0
        return report

    def render(self):
        """The case's [render] outputs, recorded in run.json."""
        from ..post.outputs import render_outputs    # the renderer: imported when it draws
        self.manifest["render"] = render_outputs(self.out, self.case.render, arch=self.arch,
                                                 quiet=self.quiet)
        self.write_manifest()

    def record_size(self):
        """The folder's size, in all and by part (RunFolder.sizes), into run.json: the last
        thing a run writes, so the videos count (run.json itself as it was a moment before)."""
        try:
            self.manifest["size_bytes"] = self.folder.sizes()
            self.write_manifest()
        except OSError as err:
            raise _disk_error(err, self.out) from None

    def interrupted_error(self, resume_hint: str | None = None,
                          rendered: bool = False) -> RunInterrupted:
        """The RunInterrupted to raise after a signal stopped the run: what was written and the
        command that resumes it."""
        name = signal.Signals(self.signals.received).name
        hint = resume_hint or f"taichi-cast run CASE --out {self.out} --resume"
        done = self.manifest["checkpoints"]
        return RunInterrupted(
            f"interrupted by {name} at t = {self.sim.t:.6g} s (frame {self.stop.frame}); "
            f"checkpoint {done[-1] if done else '(none)'} written, frames, run.json and "
            f"summary.json marked interrupted" + (", videos closed" if rendered else "")
            + f". Resume with: {hint}", self.signals.received)


def run_case(case: Case, out: str | Path, arch: str = "cpu", end_time: float | None = None,
             quiet: bool = False, overwrite: bool = False, mould_cache: bool = True,
             render: bool = True, resume: bool = False, resume_hint: str | None = None) -> dict:
    """Simulate `case` and write frames, checkpoints, case.resolved.toml and run.json into `out`.

    An existing run in `out` is refused unless overwrite (start again) or resume (continue from
    the newest valid checkpoint: on the CPU the frames are those of an uninterrupted run).
    SIGINT / SIGTERM finish the current frame, checkpoint, close every output and raise
    RunInterrupted, whose message says how to resume. Returns the manifest (run.json)."""
    from ..simulation import Simulation  # imports taichi; keep the CLI's --help fast

    rec = RunRecorder(case, out, arch=arch, end_time=end_time, quiet=quiet)
    rec.prepare(overwrite=overwrite, resume=resume)
    t_setup = time.perf_counter()
    sim = Simulation(case, arch=arch, mould_cache=mould_cache,
                     log=None if quiet else (lambda msg: print(msg, file=sys.stderr)))
    rec.start(sim, setup_s=time.perf_counter() - t_setup)
    try:
        with rec.signals:
            sim.run(end_time=rec.end, fps=rec.fps, on_frame=rec.on_frame,
                    progress=rec.progress, resume_frame=rec.resume_frame)
        rec.manifest["status"] = "completed"
    except _Stop as stop:
        rec.interrupted(stop)
    except InstabilityError as err:
        rec.unstable(err)
        raise
    except OSError as err:
        raise rec.disk_failed(err) from None
    finally:
        rec.finish()
    rendered = render and case.render.enabled
    if rendered:
        rec.render()
    rec.record_size()
    if rec.stop is not None:
        raise rec.interrupted_error(resume_hint, rendered)
    return rec.manifest


def _diagnostic(sim, folder: RunFolder):
    """diagnostic.npz (the state where it went wrong, with a `suspect` mask: NaN, far from rho0,
    or faster than half the sound speed) and diagnostic.png (the suspects in red)."""
    try:
        snap = sim.snapshot()
        kind = snap["kind"]
        melt = np.isin(kind, MELT_KINDS)
        with np.errstate(invalid="ignore"):
            bad = ~np.isfinite(snap["x"]).all(axis=1) | ~np.isfinite(snap["v"]).all(axis=1)
            rho0 = np.where(snap["rho"] > 0, snap["rho"], np.nan)
            dev = np.abs(snap["rho"] / np.nanmedian(rho0[melt]) - 1) if melt.any() else 0 * rho0
            fast = np.linalg.norm(snap["v"], axis=1) > 0.5 * sim.res.sound_speed
        suspect = melt & (bad | (dev > 0.1) | fast)
        snap["suspect"] = suspect
        folder.write_diagnostic(snap)
        from ..post.render import Renderer, camera_preset, lift
        ok = np.isfinite(snap["x"]).all(axis=1)
        pts = lift(snap["x"][ok])
        cols = np.where(suspect[ok][:, None], [0.95, 0.1, 0.1],
                        np.where(melt[ok][:, None], [0.35, 0.55, 0.85], [0.5, 0.5, 0.5]))
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        cam = camera_preset("iso" if sim.case.dim == 3 else "front", lo, hi, 16 / 9, sim.case.dim)
        from .. import runtime
        img = Renderer(960, 540, max(len(pts), 1), arch=runtime.current_arch() or "cpu").render(
            pts, cols, 0.5 * sim.res.dx, cam)
        import imageio.v2 as iio
        iio.imwrite(folder.diagnostic_picture, img)
    except Exception as err:                        # the diagnosis itself must not mask the error
        print(f"taichi-cast: could not write the diagnostic frame: {err}", file=sys.stderr)
