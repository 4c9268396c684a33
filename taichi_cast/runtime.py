"""The one place that calls `ti.init`.

Taichi can be initialised only once per process with a given arch; the package never does it at
import time. `init()` is idempotent: repeated calls with the same arch are free, a different arch
re-initialises (which invalidates earlier fields, so a Simulation keeps a reference to the
generation it was built in).
"""
from __future__ import annotations

import contextlib
import os
import sys

from .errors import TaichiCastError

ARCHES = ("cpu", "cuda", "vulkan")

_state = {"arch": None, "generation": 0, "profile": False, "profiling": False}


def request_profile(on: bool = True):
    """Ask for Taichi's kernel profiler from the next init (`--profile`): every kernel launch is
    timed, and kernel_profile() sums the times per kernel."""
    _state["profile"] = bool(on)


def init(arch: str = "cpu", debug: bool = False) -> int:
    """Initialise Taichi for `arch` ('cpu', 'cuda', 'vulkan'); returns the init generation."""
    import taichi as ti

    if arch not in ARCHES:
        raise TaichiCastError(
            f"arch '{arch}' is not supported: choose one of {', '.join(ARCHES)} (--arch)."
        )
    if _state["arch"] == arch and _state["profiling"] == _state["profile"]:
        return _state["generation"]
    ti_arch = {"cpu": ti.cpu, "cuda": ti.cuda, "vulkan": ti.vulkan}[arch]
    kwargs = dict(arch=ti_arch, default_fp=ti.f32, default_ip=ti.i32, debug=debug,
                  log_level=ti.WARN, kernel_profiler=_state["profile"])
    threads = os.environ.get("TAICHI_CAST_THREADS")
    if threads and arch == "cpu":
        kwargs["cpu_max_num_threads"] = int(threads)
    # Taichi prints 'Starting on arch=...' to stdout; keep stdout for results (--json)
    with contextlib.redirect_stdout(sys.stderr):
        ti.init(**kwargs)
    actual = str(ti.lang.impl.current_cfg().arch).split(".")[-1]
    if arch != "cpu" and actual != arch:
        # Taichi silently falls back to the CPU when the GPU backend is missing: say so.
        raise TaichiCastError(
            f"--arch {arch} was requested but Taichi could not start it (it fell back to "
            f"'{actual}'). Check the GPU driver, or run with --arch cpu."
        )
    _state["arch"] = arch
    _state["profiling"] = _state["profile"]
    _state["generation"] += 1
    return _state["generation"]


def current_arch() -> str | None:
    return _state["arch"]


def generation() -> int:
    return _state["generation"]


def profiling() -> bool:
    return bool(_state["profiling"])


def kernel_profile(top: int | None = None) -> list[dict]:
    """Kernel times since init (with the profiler on), summed per kernel and sorted by total:
    [{kernel, calls, total_s, mean_ms, share}]. Taichi's names carry a suffix per compiled
    instance (rates_c80_0_kernel_12_range_for): instances of one kernel are summed."""
    import re

    import taichi as ti

    if not _state["profiling"]:
        return []
    ti.sync()
    records = ti.lang.impl.get_runtime().prog.get_kernel_profiler_records()
    totals: dict[str, list] = {}
    for r in records:
        name = re.sub(r"_c\d+_\d+.*$", "", r.name)
        t = totals.setdefault(name, [0, 0.0])
        t[0] += 1
        t[1] += r.kernel_time * 1e-3          # ms -> s
    whole = sum(t[1] for t in totals.values()) or 1.0
    rows = [{"kernel": k, "calls": c, "total_s": s, "mean_ms": 1e3 * s / c, "share": s / whole}
            for k, (c, s) in totals.items()]
    rows.sort(key=lambda r: -r["total_s"])
    return rows[:top] if top else rows
