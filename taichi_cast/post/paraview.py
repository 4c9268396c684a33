"""ParaView export of a run's saved frames: binary VTU point clouds, zlib-compressed, and .pvd time
series (pyevtk's VtkGroup); no VTK install needed.

The VTU files are written here (write_points), in VTK's own layout for compressed appended data,
because neither library at hand writes it: pyevtk 1.7 writes its data uncompressed only
(encoding="raw", no compressor: 109 MB for the 2D demo), meshio 5.3 compresses but base64-encodes
the blocks inline (26.6 MB for the demo; 20.7 MB here, the demo folder's target being 50 MB).

    OUTDIR/paraview/melt_00000.vtu ...   the melt (liquid, frozen, inlet buffer) with every field
    OUTDIR/paraview/mould_00000.vtu ...  the mould particles with their temperature over time
    OUTDIR/paraview/melt.pvd, mould.pvd  the two time series (open them in ParaView)
    OUTDIR/paraview/results.vtu          the result maps on the melt: fill time, temperature at
                                         the end of fill, local solidification time, Niyama,
                                         and after the feeding analysis porosity and pipe

Particles that left the simulation (vented, spilled) are not written. 2D runs get y = 0 (the 2D axes
become x and z, as in the renderer).
"""
import sys
import zlib
from xml.sax.saxutils import quoteattr

import numpy as np

from ..kinds import MELT_KINDS, WALL
from .folder import FRAME_PATTERN, RunFolder, atomic_write_bytes

SKIP = {"t", "x"}
VTK_TYPES = {np.dtype(np.float32): "Float32", np.dtype(np.float64): "Float64",
             np.dtype(np.int32): "Int32", np.dtype(np.uint8): "UInt8"}
VTK_VERTEX = 1
# uncompressed bytes per zlib block: vtkXMLWriter's own default, so a reader holds one block at a
# time; zlib's default level 6: on the demo's arrays level 9 is no smaller at twice the time, and
# lzma (vtkLZMADataCompressor) 12 % smaller at 20 times the time
BLOCK = 1 << 15
ZLIB_LEVEL = 6


def _fields(snap: dict, sel: np.ndarray) -> dict:
    """Every per-particle array of a snapshot as VTK point data (vectors as N x 3)."""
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
            out[key] = np.column_stack(comps)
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


def _zlib_blocks(a: np.ndarray) -> bytes:
    """An array as VTK's compressed data: a UInt64 header (blocks, block size, the size of a
    partial last block or 0, each block's compressed size), then the zlib blocks."""
    raw = memoryview(np.ascontiguousarray(a)).cast("B")
    blocks = [zlib.compress(raw[i:i + BLOCK], ZLIB_LEVEL) for i in range(0, len(raw), BLOCK)]
    header = np.array([len(blocks), BLOCK, len(raw) % BLOCK, *map(len, blocks)], np.uint64)
    return header.tobytes() + b"".join(blocks)


def write_points(path, x: np.ndarray, data: dict) -> str:
    """A VTU point cloud at `path`: the points (vertex cells) and `data`, one array per point (N
    or N x 3; float32, float64, int32), as zlib-compressed raw appended data. Written to a
    temporary name and renamed, as every output of a run."""
    pts = np.column_stack(_coords(x))
    n = len(pts)
    arrays = [("PointData", name, np.asarray(a)) for name, a in data.items()]
    arrays += [("Points", "Points", pts),
               ("Cells", "connectivity", np.arange(n, dtype=np.int32)),
               ("Cells", "offsets", np.arange(1, n + 1, dtype=np.int32)),
               ("Cells", "types", np.full(n, VTK_VERTEX, np.uint8))]
    xml = {"PointData": [], "Points": [], "Cells": []}
    blob, offset = [], 0
    for section, name, a in arrays:
        if len(a) != n or a.dtype not in VTK_TYPES:
            raise ValueError(f"VTU point data {name!r}: {a.dtype} {a.shape} for {n} points")
        # a scalar has no NumberOfComponents (VTK's default, 1): readers give it as N, not N x 1
        comps = f' NumberOfComponents="{a.shape[1]}"' if a.ndim == 2 else ""
        xml[section].append(f'<DataArray type="{VTK_TYPES[a.dtype]}" Name={quoteattr(name)}'
                            f'{comps} format="appended" offset="{offset}"/>')
        blob.append(_zlib_blocks(a))
        offset += len(blob[-1])
    order = "LittleEndian" if sys.byteorder == "little" else "BigEndian"
    head = "\n".join([
        '<?xml version="1.0"?>',
        f'<VTKFile type="UnstructuredGrid" version="1.0" byte_order="{order}" '
        f'header_type="UInt64" compressor="vtkZLibDataCompressor">',
        "<UnstructuredGrid>", f'<Piece NumberOfPoints="{n}" NumberOfCells="{n}">',
        *(line for section in ("PointData", "Points", "Cells")
          for line in (f"<{section}>", *xml[section], f"</{section}>")),
        "</Piece>", "</UnstructuredGrid>", '<AppendedData encoding="raw">', "_"])
    tail = "\n</AppendedData>\n</VTKFile>\n"
    atomic_write_bytes(path, head.encode() + b"".join(blob) + tail.encode())
    return str(path)


def export_run(run_dir) -> dict:
    """Write the ParaView series of a run folder; returns the paths and counts."""
    from pyevtk.vtk import VtkGroup

    run = RunFolder(run_dir)
    frames = run.frames()
    if not frames:
        raise FileNotFoundError(f"{run.frames_dir} holds no {FRAME_PATTERN}: run the case first")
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
            path = write_points(out / f"{name}_{k:05d}.vtu", snap["x"][sel], _fields(snap, sel))
            series[name].addFile(filepath=path, sim_time=t)   # stored relative to the .pvd
            written[name] += 1
    # the result maps (post/results.py) on the melt's final positions, as their own dataset
    if run.summary_path.exists():
        from .results import particle_maps
        maps = particle_maps(run.path)
        data = {k: np.ascontiguousarray(maps[k], dtype=np.float32)
                for k in ("fill_time", "T_end_of_fill", "t_solid", "niyama", "porosity", "pipe")
                if k in maps}
        if len(maps["x"]):
            paths_results = write_points(out / "results.vtu", maps["x"], data)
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
