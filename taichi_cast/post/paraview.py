"""ParaView export of a run's saved frames: binary VTU point clouds and .pvd time series, written
with pyevtk (a maintained VTK writer; no VTK install needed).

    OUTDIR/paraview/melt_00000.vtu ...   the melt (liquid, frozen, inlet buffer) with every field
    OUTDIR/paraview/mould_00000.vtu ...  the mould particles with their temperature over time
    OUTDIR/paraview/melt.pvd, mould.pvd  the two time series (open them in ParaView)
    OUTDIR/paraview/results.vtu          the result maps on the melt: fill time, temperature at
                                         the end of fill, local solidification time, Niyama

Particles that left the simulation (vented, spilled) are not written. 2D runs get y = 0 (the 2D axes
become x and z, as in the renderer).
"""
import numpy as np

from ..kinds import MELT_KINDS, WALL
from .folder import RunFolder

SKIP = {"t", "x"}


def _fields(snap: dict, sel: np.ndarray) -> dict:
    """Every per-particle array of a snapshot as VTK point data (vectors as 3-tuples)."""
    n = len(snap["kind"])
    out = {}
    for key, arr in snap.items():
        if key in SKIP or np.ndim(arr) == 0 or len(arr) != n:
            continue
        a = np.asarray(arr)[sel]
        if a.ndim == 2:
            comps = [np.ascontiguousarray(a[:, k], dtype=np.float32) for k in range(a.shape[1])]
            if len(comps) == 2:                      # 2D (x, z) -> (x, 0, z)
                comps = [comps[0], np.zeros_like(comps[0]), comps[1]]
            out[key] = tuple(comps)
        elif a.dtype == bool:
            out[key] = np.ascontiguousarray(a, dtype=np.int32)
        elif np.issubdtype(a.dtype, np.integer):
            out[key] = np.ascontiguousarray(a, dtype=np.int32)
        else:
            out[key] = np.ascontiguousarray(a, dtype=np.float32)   # as simulated; half the size
    return out


def _coords(x: np.ndarray):
    x = np.asarray(x, np.float64)                    # positions are f64 as simulated
    if x.shape[1] == 2:
        return (np.ascontiguousarray(x[:, 0]), np.zeros(len(x), np.float64),
                np.ascontiguousarray(x[:, 1]))
    return tuple(np.ascontiguousarray(x[:, k]) for k in range(3))


def export_run(run_dir) -> dict:
    """Write the ParaView series of a run folder; returns the paths and counts."""
    from pyevtk.hl import pointsToVTK
    from pyevtk.vtk import VtkGroup

    run = RunFolder(run_dir)
    frames = run.frames()
    if not frames:
        raise FileNotFoundError(f"{run.frames_dir} holds no frame_*.npz: run the case first")
    out = run.paraview_dir
    out.mkdir(exist_ok=True)
    series = {name: VtkGroup(str(out / name)) for name in ("melt", "mould")}
    written = {"melt": 0, "mould": 0}
    for k, f in enumerate(frames):
        snap = run.read_frame(f)
        t = float(snap["t"])
        for name, sel in (("melt", np.isin(snap["kind"], MELT_KINDS)),
                          ("mould", snap["kind"] == WALL)):
            if not sel.any():
                continue
            base = out / f"{name}_{k:05d}"
            path = pointsToVTK(str(base), *_coords(snap["x"][sel]), data=_fields(snap, sel))
            series[name].addFile(filepath=path, sim_time=t)   # stored relative to the .pvd
            written[name] += 1
    # the result maps (post/results.py) on the melt's final positions, as their own dataset
    if run.summary_path.exists():
        from .results import particle_maps
        maps = particle_maps(run.path)
        data = {k: np.ascontiguousarray(maps[k], dtype=np.float32)
                for k in ("fill_time", "T_end_of_fill", "t_solid", "niyama")}
        if len(maps["x"]):
            pointsToVTK(str(out / "results"), *_coords(maps["x"]), data=data)
            paths_results = str(out / "results.vtu")
        else:
            paths_results = None
    else:
        paths_results = None
    paths = {}
    for name, group in series.items():
        if written[name]:
            group.save()
            paths[name] = str(out / f"{name}.pvd")
    return {"folder": str(out), "series": paths, "frames": written, "results": paths_results}
