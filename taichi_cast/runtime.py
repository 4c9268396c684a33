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
import time
from pathlib import Path

from .errors import TaichiCastError

ARCHES = ("cpu", "cuda", "vulkan")

_state = {"arch": None, "generation": 0, "profile": False, "profiling": False}

# Taichi takes `ticache.lock` (and `metadata.lock` per backend) for the few milliseconds it reads
# or writes its offline cache's index; a process killed in that window leaves the file behind, and
# every later process then warns three times and compiles everything again without a cache. A lock
# older than this is no live process's.
STALE_LOCK_AGE_S = 120.0


def offline_cache_folder() -> Path:
    """Where Taichi keeps its compiled kernels: TI_OFFLINE_CACHE_FILE_PATH, else its default."""
    env = os.environ.get("TI_OFFLINE_CACHE_FILE_PATH")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "taichi" / "ticache"


def clear_stale_cache_locks(folder: Path | None = None, now: float | None = None) -> list[Path]:
    """Remove lock files that a killed process left in Taichi's offline cache; returns them."""
    folder = offline_cache_folder() if folder is None else folder
    now = time.time() if now is None else now
    removed = []
    if not folder.is_dir():
        return removed
    for lock in [*folder.glob("*.lock"), *folder.glob("*/*.lock")]:
        try:
            if now - lock.stat().st_mtime > STALE_LOCK_AGE_S:
                lock.unlink()
                removed.append(lock)
        except OSError:      # taken away by another process meanwhile, or not ours to remove
            continue
    return removed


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
    for lock in clear_stale_cache_locks():
        print(f"taichi_cast: removed a stale lock from Taichi's kernel cache ({lock}), left by a "
              "process that was killed while writing it", file=sys.stderr)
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
