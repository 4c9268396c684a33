"""SPlisHSPlasH's WCSPH and `taichi-cast bench` timed on the same 3D dam break, in one session.

What is compared
----------------
The scene of `taichi-cast bench --particles N --support-ratio 2` (taichi_cast/bench.py): a water
column a x a x 2a (a = 0.2 m) in the corner of a closed tank 4a x a x 2.5a, gravity -9.81 m/s^2
along z, spacing dx = 0.2 (2 / N)^(1/3), cubic spline kernel with support radius 2 dx, weakly
compressible SPH (WCSPH). Both codes are timed on the stepping only (set-up, Taichi's compilation
and `--warmup` steps are excluded) and report fluid particles, seconds per step, fluid
particle-steps per second and the mean neighbour count of a fluid particle. The script alternates
the two codes (`--repeats 2`: SPlisHSPlasH, taichi-cast, SPlisHSPlasH, taichi-cast), so that the
ratio comes from one session on one machine, and prints the per-run numbers, the medians and the
ratio taichi-cast / SPlisHSPlasH of fluid particle-steps per second (above 1: taichi-cast faster).

How SPlisHSPlasH is run
-----------------------
SPlisHSPlasH comes from the PyPI wheel `pysplishsplash` (2.19.0), installed in its own virtual
environment so that taichi_cast never depends on it; `--splishsplash-python` names that
interpreter. This script writes a scene JSON (plus a box mesh and, by default, the wall particles)
into a temporary folder and runs itself under that interpreter (`--child`), which drives the
simulator headless through its Python API:

    base = pysplishsplash.Exec.SimulatorBase()
    base.init(sceneFile=..., useCache=False, outputDir=..., initialPause=False,
              useGui=False, stopAt=1e6)
    base.setTimeStepCB(callback)     # called once after every time step
    base.initSimulation(); base.runSimulation(); base.cleanup()

runSimulation() does SPlisHSPlasH's deferred initialisation (boundary volumes, first z-sort) and
then calls timeStepNoGUI() until the time passes stopAt. The callback stamps perf_counter() after
every step; the timed window runs from the end of warm-up step `--warmup` to the end of step
`--warmup + --steps`, so it holds exactly `--steps` whole steps (neighbour search, densities,
viscosity, pressure forces, integration, the boundary update and the exporter check). After the
last timed step the callback counts the neighbours (from SPlisHSPlasH's own neighbour lists) and
sets stopAt to a tiny positive time, which ends the run at the next step.

Why the settings match
----------------------
- Particles: `particleRadius` = dx / 2, so SPlisHSPlasH's support radius 4 r is 2 dx, as
  `--support-ratio 2` gives taichi-cast (h = dx, support 2 h). The fluid block is placed so that
  SPlisHSPlasH's regular block sampling (`denseMode` 0: points start + 2 r + k 2 r) lands on
  taichi-cast's cell-centred lattice (k + 1/2) dx with the same number of points per axis, so the
  fluid particles are the same points (checked: the counts are compared at run time).
- Walls (`--pss-boundary`): Akinci et al. (2012) boundary particles (`boundaryHandlingMethod`
  0), the particle walls closest to taichi-cast's. By default (`lattice`) they are exactly
  taichi-cast's box-wall particles: the fluid lattice continued 2 layers (the support, in dx)
  outside the tank, handed to SPlisHSPlasH as a particle file, so both codes have the same wall
  particles. `surface` lets SPlisHSPlasH sample the tank surface itself (one Poisson-disk layer,
  the surface placed through taichi-cast's first wall layer, one dx from the fluid). The tank is
  the lattice box taichi-cast fills (the whole cells of dx inside 4a x a x 2.5a). SPlisHSPlasH's
  default walls, the volume maps of Bender et al. (2019), are not offered: with the fluid on
  taichi-cast's lattice (half a spacing from the walls) those runs blew up in the first step
  in our tests (map cells of 1 and 1/3 support).
- Method: `simulationMethod` 0 (WCSPH); Tait equation p = B ((rho / rho0)^7 - 1) with
  `stiffness` B = rho0 c^2 / 7 and `exponent` 7, c = 10 sqrt(2 g H) (H = 2a, the column height),
  the sound speed taichi-cast derives for this case (eq. 22, c >= 10 v); rho0 = 998.2 kg/m^3.
- Time step: fixed (`cflMethod` 0, `timeStepSize` = 0.25 h / c, taichi-cast's CFL step at rest,
  Courant number 0.25). taichi-cast adapts its step (CFL with c + |v|max); in the timed window the
  column has barely started to move, so its steps stay within about 1 % of this value (the
  script reports taichi-cast's mean step). For an explicit WCSPH step the cost does not depend on
  the step size anyway.
- Kernel: cubic spline; SPlisHSPlasH's default tabulated form (`kernel` / `gradKernel` 4,
  "precomputed cubic spline") unless `--pss-kernel cubic` asks for the analytic one (0).
- Viscosity: water's kinematic viscosity 1.004e-6 m^2/s with SPlisHSPlasH's standard
  viscosity (`viscosityMethod` 1); taichi-cast uses eq. (17)'s Cleary term plus the SPS eddy
  viscosity. No surface tension, vorticity, drag or elasticity on either side.
- No output: every exporter is off (partio, VTK, rigid-body and state export), no GUI, no
  boundary cache; the log goes to the temporary folder.
- Threads: OMP_NUM_THREADS = `--threads` for both processes, and TAICHI_CAST_THREADS (Taichi's
  cpu_max_num_threads) for taichi-cast.

Caveats (read before quoting a ratio): the two codes do not do identical work per step.
SPlisHSPlasH makes one neighbour search per step (CompactNSearch, neighbour lists stored) and
then separate neighbour passes for density, viscosity and pressure forces, with the boundary
particles as a second point set; taichi-cast sorts into a cell grid (reordering the particle
data every 8 steps) and evaluates its rates in one fused pass without stored lists, with its
defaults: continuity density with delta-SPH diffusion (0.1), the SPS eddy viscosity, and wall
pressures extrapolated from the liquid (Adami et al. 2012), which is a pass over the wall
particles as well. SPlisHSPlasH's WCSPH sums the density and clamps it at rho0 (free surface)
and integrates with symplectic Euler. The mean neighbour counts are each code's own (both count
fluid and wall particles closer than 2 dx, self excluded); pair_interactions_per_s multiplies
them in. The pysplishsplash wheel is built in single precision, like taichi-cast's f32 fields
(taichi-cast keeps positions in f64). Both are CPU codes here; on a machine where other work
takes a core, SPlisHSPlasH's OpenMP barriers slow it far more than taichi-cast (a 2-core smoke
run went from 0.024 to 0.11 s/step for SPlisHSPlasH while taichi-cast stayed near 0.02), so the
script records the load average before every run, measures how many cores SPlisHSPlasH's
threads kept busy in the timed steps (CPU time / wall time; 1.5 of 2 on an idle 2-core machine,
about 1 with another process on a core), and warns when that is under 0.6 x --threads or when
the repeats disagree.

Known trouble: importing pysplishsplash 2.19.0 can segfault in the wheel's bundled
libGLdispatch when the system's libGLX is picked up; if the import crashes, the script retries
with the system libGLdispatch.so.0 preloaded (LD_PRELOAD) and says so in the results.

Usage (the pysplishsplash venv: python3 -m venv V && V/bin/pip install pysplishsplash==2.19.0):

    python benchmarks/splishsplash_side_by_side.py --splishsplash-python V/bin/python \
        --particles 100000 --steps 100 --threads 2 --repeats 2 --json out.json
"""
from __future__ import annotations

import argparse
import json
import math
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

COLUMN = 0.2                 # a, m
TANK = (4.0, 1.0, 2.5)       # tank size in units of a
BLOCK = (1.0, 1.0, 2.0)      # water column in units of a
GRAVITY = 9.81
RHO0 = 998.2                 # taichi-cast's water preset, kg/m^3
MU = 1.002e-3                # Pa s
CFL = 0.25                   # taichi-cast's default sph.cfl
GAMMA = 7.0
SUPPORT_RATIO = 2.0          # support radius / dx on both sides
WALL_LAYERS = 2              # taichi-cast: ceil(support / dx)
_EPS = 1e-6                  # taichi-cast's lattice tolerance

BOUNDARIES = {"lattice": 0, "surface": 0}    # -> boundaryHandlingMethod (0: Akinci 2012)
KERNELS = {"precomputed": 4, "cubic": 0}


# --------------------------------------------------------------------------- the scene
def scene_numbers(particles: int) -> dict:
    """Spacing, lattice counts, sound speed, stiffness and time step of the bench case."""
    dx = COLUMN * (2.0 / particles) ** (1.0 / 3.0)
    tank = [COLUMN * t for t in TANK]
    block = [COLUMN * b for b in BLOCK]
    n_dom = [int(math.floor(L / dx + _EPS)) for L in tank]
    # lattice points (k + 1/2) dx with 0 <= k, inside the block and the domain
    n_fluid = [min(int(math.ceil(b / dx - 0.5 - _EPS)), n) for b, n in zip(block, n_dom)]
    h = SUPPORT_RATIO / 2.0 * dx
    height = block[2]                       # deepest liquid: from the column top to the floor
    c = 10.0 * math.sqrt(2.0 * GRAVITY * height)
    n_wall = 1
    for n in n_dom:
        n_wall *= n + 2 * WALL_LAYERS
    n_wall -= n_dom[0] * n_dom[1] * n_dom[2]
    return {
        "dx": dx, "h": h, "n_dom": n_dom, "n_fluid_axes": n_fluid,
        "n_fluid": n_fluid[0] * n_fluid[1] * n_fluid[2], "n_wall_lattice": n_wall,
        "sound_speed": c, "stiffness": RHO0 * c * c / GAMMA, "dt": CFL * h / c,
        "lattice_box": [n * dx for n in n_dom],
    }


def _box_obj(path: Path, lo, hi):
    """A closed box as 12 triangles, outward normals (counter-clockwise seen from outside)."""
    v = [(x, y, z) for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])]
    # vertex index = 1 + ix + 2 iy + 4 iz
    quads = [(1, 3, 4, 2), (5, 6, 8, 7),      # z-, z+
             (1, 2, 6, 5), (3, 7, 8, 4),      # y-, y+
             (1, 5, 7, 3), (2, 4, 8, 6)]      # x-, x+
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in v]
    for a, b, c, d in quads:
        lines += [f"f {a} {b} {c}", f"f {a} {c} {d}"]
    path.write_text("\n".join(lines) + "\n")


def _wall_pda(path: Path, num: dict) -> int:
    """taichi-cast's box walls: the fluid lattice continued WALL_LAYERS points outside the tank,
    as a Maya PDA particle file (ASCII; partio reads it)."""
    import numpy as np

    dx, n, L = num["dx"], num["n_dom"], WALL_LAYERS
    axes = [np.arange(-L, k + L) for k in n]
    idx = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    outside = np.any((idx < 0) | (idx >= np.asarray(n)), axis=1)
    pts = (idx[outside] + 0.5) * dx
    with open(path, "w") as fh:
        fh.write("ATTRIBUTES\nposition\nTYPES\nV\n")
        fh.write(f"NUMBER_OF_PARTICLES: {len(pts)}\nBEGIN DATA\n")
        np.savetxt(fh, pts, fmt="%.8g")
    return len(pts)


def write_scene(folder: Path, num: dict, boundary: str, kernel: str, viscosity: bool) -> Path:
    dx, r = num["dx"], 0.5 * num["dx"]
    if boundary == "surface":
        # the surface through taichi-cast's first wall layer: one spacing dx from the fluid
        lo, hi = [-0.5 * dx] * 3, [L + 0.5 * dx for L in num["lattice_box"]]
    else:
        lo, hi = [0.0, 0.0, 0.0], num["lattice_box"]
    _box_obj(folder / "tank.obj", lo, hi)
    body = {"geometryFile": "tank.obj", "translation": [0, 0, 0], "scale": [1, 1, 1],
            "rotationAxis": [1, 0, 0], "rotationAngle": 0, "isDynamic": False, "isWall": True,
            "color": [0.1, 0.4, 0.6, 1.0]}
    if boundary == "lattice":
        _wall_pda(folder / "walls.pda", num)
        body["particleFile"] = "walls.pda"
    else:
        body["samplingMode"] = 0                     # Poisson disk
    n = num["n_fluid_axes"]
    # denseMode 0 puts points at start + 2r (k + 1); start = -dx/2 gives (k + 1/2) dx, and
    # end - start = (n + 1) dx gives n points per axis
    block = {"id": "Fluid", "denseMode": 0, "start": [-0.5 * dx] * 3,
             "end": [(k + 0.5) * dx for k in n], "translation": [0, 0, 0], "scale": [1, 1, 1]}
    # a method's own parameters sit in an object named after it (as in SPlisHSPlasH's scenes)
    material = {"id": "Fluid", "density0": RHO0,
                "viscosityMethod": 1 if viscosity else 0,
                "Standard viscosity": {"viscosity": MU / RHO0, "viscosityBoundary": 0.0},
                "surfaceTensionMethod": 0, "vorticityMethod": 0, "dragMethod": 0,
                "elasticityMethod": 0}
    config = {
        "particleRadius": r, "sim2D": False, "gravitation": [0, 0, -GRAVITY],
        "simulationMethod": 0, "WCSPH": {"stiffness": num["stiffness"], "exponent": GAMMA},
        "timeStepSize": num["dt"], "cflMethod": 0,
        "kernel": KERNELS[kernel], "gradKernel": KERNELS[kernel],
        "boundaryHandlingMethod": BOUNDARIES[boundary], "enableZSort": True,
        "enablePartioExport": False, "enableVTKExport": False, "enableRigidBodyExport": False,
        "enableRigidBodyOBJExport": False, "enableRigidBodyPLYExport": False,
        "enableRigidBodyVTKExport": False, "enableStateExport": False,
        "enableAsyncExport": False, "numberOfStepsPerRenderUpdate": 1,
    }
    scene = {"Configuration": config, "Materials": [material], "RigidBodies": [body],
             "FluidBlocks": [block]}
    path = folder / "dambreak.json"
    path.write_text(json.dumps(scene, indent=1))
    return path


# --------------------------------------------------------------------------- the child
def child_main(spec_path: str) -> int:
    """Runs under the interpreter that has pysplishsplash: one timed SPlisHSPlasH run."""
    spec = json.loads(Path(spec_path).read_text())
    import pysplishsplash as sph

    steps, warmup = int(spec["steps"]), int(spec["warmup"])
    stamps: list[float] = []
    cpu: list[float] = []            # CPU time of the whole process (all threads)
    out: dict = {}
    base = sph.Exec.SimulatorBase()
    _BASE.append(base)

    def after_step():
        stamps.append(time.perf_counter())
        cpu.append(time.process_time())
        if len(stamps) == warmup + steps + 1:
            out.update(_pss_measure(sph, base))
            base.setValueFloat(base.STOP_AT, 1e-30)   # ends the run at the next step

    t0 = time.perf_counter()
    base.init(sceneFile=spec["scene"], programName="pySPlisHSPlasH", useCache=False,
              stateFile="", outputDir=spec["output_dir"], initialPause=False, useGui=False,
              stopAt=1.0e6, param="")
    base.setTimeStepCB(after_step)
    base.initSimulation()
    _pss_apply(sph, spec["expect"])
    setup_s = time.perf_counter() - t0
    # the first step's stamp ends warm-up step 0 (deferred initialisation + first search)
    t1 = time.perf_counter()
    base.runSimulation()
    if len(stamps) < warmup + steps + 1:
        raise RuntimeError(f"SPlisHSPlasH stopped after {len(stamps)} steps")
    elapsed = stamps[warmup + steps] - stamps[warmup]
    cores = (cpu[warmup + steps] - cpu[warmup]) / elapsed
    tm = sph.TimeManager.getCurrent()
    out.update({
        "code": "SPlisHSPlasH", "version": _pss_version(), "setup_s": setup_s,
        "first_step_s": stamps[0] - t1, "steps": steps, "warmup": warmup + 1,
        "s_per_step": elapsed / steps, "dt_s": tm.getTimeStepSize(),
        "simulated_time_s": tm.getTime(), "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "cpu_cores_busy_in_timed_steps": cores,
    })
    out["fluid_particle_steps_per_s"] = out["particles_fluid"] / out["s_per_step"]
    out["particle_steps_per_s"] = ((out["particles_fluid"] + out["particles_wall"])
                                   / out["s_per_step"])
    out["pair_interactions_per_s"] = out["fluid_particle_steps_per_s"] * out["neighbours_mean"]
    base.cleanup()
    Path(spec["result"]).write_text(json.dumps(out))
    return 0


def _pss_apply(sph, expect: dict):
    """Sets the kernel, the equation of state, the viscosity and the step through the API as
    well: after initSimulation() 2.19.0 reports `kernel` / `gradKernel` 0 (analytic cubic)
    whatever the scene's Configuration says, and a mistyped nested key would go unnoticed.
    _pss_settings() reads everything back after the run, and the parent compares."""
    sim = sph.Simulation.getCurrent()
    sim.setValueInt(sim.KERNEL_METHOD, int(expect["kernel"]))
    sim.setValueInt(sim.GRAD_KERNEL_METHOD, int(expect["kernel"]))
    ts = sim.getTimeStep()
    ts.setValueFloat(sph.TimeStepWCSPH.STIFFNESS, float(expect["stiffness"]))
    ts.setValueFloat(sph.TimeStepWCSPH.EXPONENT, float(expect["exponent"]))
    if expect["viscosity"] is not None:
        vb = sim.getFluidModel(0).getViscosityBase()
        vb.setValueFloat(type(vb).VISCOSITY_COEFFICIENT, float(expect["viscosity"]))
    sph.TimeManager.getCurrent().setTimeStepSize(float(expect["dt"]))


def _pss_settings(sph) -> dict:
    sim = sph.Simulation.getCurrent()
    fm = sim.getFluidModel(0)
    ts = sim.getTimeStep()
    vb = fm.getViscosityBase()
    try:
        base = _BASE[0]
        exporters = [e.key for e in list(base.getParticleExporters())
                     + list(base.getRigidBodyExporters()) if e.exporter.getActive()]
    except Exception as err:          # the binding changed: say so rather than guess
        exporters = [f"unknown ({err})"]
    return {
        "kernel": int(sim.getValueInt(sim.KERNEL_METHOD)),
        "grad_kernel": int(sim.getValueInt(sim.GRAD_KERNEL_METHOD)),
        "simulation_method": int(sim.getValueInt(sim.SIMULATION_METHOD)),
        "cfl_method": int(sim.getValueInt(sim.CFL_METHOD)),
        "boundary_handling_method": int(sim.getValueInt(sim.BOUNDARY_HANDLING_METHOD)),
        "z_sort": bool(sim.getValueBool(sim.ENABLE_Z_SORT)),
        "stiffness": float(ts.getValueFloat(sph.TimeStepWCSPH.STIFFNESS)),
        "exponent": float(ts.getValueFloat(sph.TimeStepWCSPH.EXPONENT)),
        "viscosity_method": int(fm.getValueInt(sph.FluidModel.VISCOSITY_METHOD)),
        "viscosity": (float(vb.getValueFloat(type(vb).VISCOSITY_COEFFICIENT))
                      if vb is not None and hasattr(type(vb), "VISCOSITY_COEFFICIENT") else None),
        "surface_tension_method": int(fm.getValueInt(sph.FluidModel.SURFACE_TENSION_METHOD)),
        "vorticity_method": int(fm.getValueInt(sph.FluidModel.VORTICITY_METHOD)),
        "drag_method": int(fm.getValueInt(sph.FluidModel.DRAG_METHOD)),
        "elasticity_method": int(fm.getValueInt(sph.FluidModel.ELASTICITY_METHOD)),
        "density0": float(fm.getDensity0()),
        "gravitation": [float(g) for g in sim.getVec3ValueReal(sim.GRAVITATION)],
        "time_step_size": float(sph.TimeManager.getCurrent().getTimeStepSize()),
        "active_particle_exporters": exporters,
    }


_BASE: list = []


def _pss_version() -> str:
    try:
        from importlib.metadata import version
        return version("pysplishsplash")
    except Exception:
        return "?"


def _pss_measure(sph, base) -> dict:
    """Particle counts, neighbour counts and health, right after the last timed step (from the
    neighbour lists of that step)."""
    import numpy as np

    sim = sph.Simulation.getCurrent()
    fm = sim.getFluidModel(0)
    n = fm.numActiveParticles()
    fps = fm.getPointSetIndex()
    n_sets = sim.numberOfPointSets()
    counts = np.zeros(n, dtype=np.int64)
    fluid_fluid = 0
    for ps in range(n_sets):
        c = np.fromiter((sim.numberOfNeighbors(fps, ps, i) for i in range(n)), np.int64, n)
        counts += c
        if ps == fps:
            fluid_fluid = float(c.mean())
    n_wall = 0
    for b in range(sim.numberOfBoundaryModels()):
        bm = sim.getBoundaryModel(b)
        if hasattr(bm, "numberOfParticles"):
            n_wall += bm.numberOfParticles()
    every = max(1, n // 20000)
    x = np.array([fm.getPosition(i) for i in range(0, n, every)], dtype=float)
    v = np.array([fm.getVelocity(i) for i in range(0, n, every)], dtype=float)
    rho = np.array([fm.getDensity(i) for i in range(0, n, every)], dtype=float)
    return {
        "particles_fluid": int(n), "particles_wall": int(n_wall),
        "neighbours_mean": float(counts.mean()), "neighbours_mean_fluid_only": fluid_fluid,
        "neighbours_counted": "fluid + boundary particles" if n_sets > 1 else
                              "fluid particles only (volume/density map walls)",
        "particle_radius_m": float(sim.getParticleRadius()),
        "support_radius_m": float(sim.getSupportRadius()),
        "mass_over_rho0_dx3": float(fm.getMass(0) / (fm.getDensity0()
                                                     * (2 * sim.getParticleRadius()) ** 3)),
        "settings": _pss_settings(sph),
        "finite": bool(np.all(np.isfinite(x)) and np.all(np.isfinite(v))),
        "speed_max_m_s": float(np.sqrt((v * v).sum(axis=1)).max()),
        "density_max_over_rho0": float(rho.max() / fm.getDensity0()),
        "z_min_m": float(x[:, 2].min()), "z_max_m": float(x[:, 2].max()),
    }


# --------------------------------------------------------------------------- the parent
def _import_probe(python: str, env: dict) -> tuple[bool, str]:
    r = subprocess.run([python, "-c", "import pysplishsplash"], env=env,
                       capture_output=True, text=True)
    return r.returncode == 0, (r.stderr or "")[-2000:] + f" (exit {r.returncode})"


def splishsplash_env(python: str, threads: int) -> tuple[dict, str | None]:
    """The child's environment; works around the wheel's libGLdispatch crash if needed."""
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    ok, why = _import_probe(python, env)
    if ok:
        return env, None
    for lib in ("/lib/x86_64-linux-gnu/libGLdispatch.so.0",
                "/usr/lib/x86_64-linux-gnu/libGLdispatch.so.0",
                "/usr/lib64/libGLdispatch.so.0", "libGLdispatch.so.0"):
        if "/" in lib and not os.path.exists(lib):
            continue
        env2 = dict(env, LD_PRELOAD=(lib + " " + env.get("LD_PRELOAD", "")).strip())
        if _import_probe(python, env2)[0]:
            return env2, f"LD_PRELOAD={lib} (the wheel's bundled libGLdispatch crashed on import)"
    sys.exit(f"{python} cannot import pysplishsplash:\n{why}")


def expected_settings(args, num: dict) -> dict:
    return {"kernel": KERNELS[args.pss_kernel], "stiffness": num["stiffness"],
            "exponent": GAMMA, "viscosity": None if args.no_viscosity else MU / RHO0,
            "dt": num["dt"], "simulation_method": 0, "cfl_method": 0,
            "boundary_handling_method": BOUNDARIES[args.pss_boundary], "density0": RHO0}


def check_settings(got: dict, want: dict) -> list[str]:
    """What SPlisHSPlasH ran with that differs from what was asked."""
    bad = []
    for key, w in want.items():
        g = got.get("time_step_size" if key == "dt" else key)
        if w is None:
            continue
        if isinstance(w, float):
            if g is None or abs(g - w) > 1e-5 * abs(w):
                bad.append(f"{key} = {g} (asked {w:.6g})")
        elif g != w:
            bad.append(f"{key} = {g} (asked {w})")
    if got.get("active_particle_exporters"):
        bad.append(f"exporters active: {got['active_particle_exporters']}")
    for key in ("surface_tension_method", "vorticity_method", "drag_method",
                "elasticity_method"):
        if got.get(key):
            bad.append(f"{key} = {got[key]} (asked 0)")
    return bad


def run_splishsplash(args, num: dict, folder: Path, scene: Path, env: dict, k: int) -> dict:
    out_dir = folder / f"pss_out_{k}"
    spec = {"scene": str(scene), "output_dir": str(out_dir), "steps": args.steps,
            "warmup": args.warmup, "result": str(folder / f"pss_result_{k}.json"),
            "expect": expected_settings(args, num)}
    spec_path = folder / f"pss_spec_{k}.json"
    spec_path.write_text(json.dumps(spec))
    log = folder / f"pss_log_{k}.txt"
    load = _load()
    t0 = time.perf_counter()
    with open(log, "w") as fh:
        r = subprocess.run([args.splishsplash_python, os.path.abspath(__file__),
                            "--child", str(spec_path)], env=env, stdout=fh,
                           stderr=subprocess.STDOUT, timeout=args.timeout)
    wall = time.perf_counter() - t0
    if r.returncode != 0 or not Path(spec["result"]).exists():
        tail = log.read_text()[-3000:]
        raise RuntimeError(f"SPlisHSPlasH run failed (exit {r.returncode}); log tail:\n{tail}")
    res = json.loads(Path(spec["result"]).read_text())
    res["process_wall_s"] = wall
    res["load_average_1min_before"] = load
    res["settings_mismatch"] = check_settings(res["settings"], spec["expect"])
    if res["settings_mismatch"]:
        warn("SPlisHSPlasH ran with " + "; ".join(res["settings_mismatch"]))
    # the column falls at most sqrt(2 g H) = 2.8 m/s; far more means the run blew up
    # a heuristic: on an idle 2-core machine its 2 threads kept 1.5 cores busy (the rest is
    # serial work and OpenMP waits), with another process on one core about 1.0
    busy = res["cpu_cores_busy_in_timed_steps"]
    if busy < 0.6 * args.threads:
        warn(f"SPlisHSPlasH's {args.threads} threads kept only {busy:.2f} cores busy in the "
             f"timed steps: other work on the machine is taking cores, and OpenMP's barriers "
             f"make SPlisHSPlasH pay for it out of proportion; rerun when it is idle")
    if not res["finite"] or res["speed_max_m_s"] > 10.0 or res["density_max_over_rho0"] > 1.5:
        warn(f"SPlisHSPlasH's run looks unstable (finite {res['finite']}, |v|max "
             f"{res['speed_max_m_s']:.3g} m/s, rho_max/rho0 {res['density_max_over_rho0']:.3g}): "
             f"its timing is not comparable")
    shutil.rmtree(out_dir, ignore_errors=True)
    return res


def run_taichi(args, env: dict) -> dict:
    exe = shutil.which("taichi-cast", path=os.path.dirname(sys.executable) + os.pathsep
                       + os.environ.get("PATH", ""))
    cmd = ([exe] if exe else [sys.executable, "-m", "taichi_cast.cli"]) + [
        "bench", "--particles", str(args.particles), "--support-ratio", str(SUPPORT_RATIO),
        "--steps", str(args.steps), "--warmup", str(args.warmup), "--json"]
    load = _load()
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=args.timeout)
    wall = time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    lines = [ln for ln in r.stdout.splitlines() if ln.strip().startswith("{")]
    if r.returncode != 0 or not lines:
        raise RuntimeError(f"taichi-cast bench failed (exit {r.returncode}, "
                           f"{len(lines)} JSON lines):\n{r.stdout[-1500:]}\n{r.stderr[-3000:]}")
    res = json.loads(lines[-1])
    res["code"] = "taichi-cast"
    res["process_wall_s"] = wall
    # over the whole process (start-up and compilation included): only a rough hint
    res["cpu_cores_busy_whole_process"] = ((ru1.ru_utime + ru1.ru_stime)
                                           - (ru0.ru_utime + ru0.ru_stime)) / wall
    res["load_average_1min_before"] = load
    # taichi-cast's mean time step (the compile step and warm-up steps included)
    res["dt_mean_s"] = res["simulated_time_s"] / (1 + args.warmup + args.steps)
    return res


WARNINGS: list[str] = []


def warn(text: str):
    WARNINGS.append(text)
    print("WARNING: " + text, flush=True)


def _load() -> float | None:
    """The 1-minute load average: other work on the machine shows up here (on a small machine
    OpenMP's barriers suffer badly from it)."""
    try:
        return os.getloadavg()[0]
    except OSError:
        return None


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--particles", type=int, default=100_000, help="fluid particles N")
    p.add_argument("--steps", type=int, default=100, help="timed steps per run")
    p.add_argument("--warmup", type=int, default=20, help="untimed steps before the timed ones")
    p.add_argument("--threads", type=int, default=2, help="OMP_NUM_THREADS / Taichi CPU threads")
    p.add_argument("--repeats", type=int, default=1, help="alternating pairs A B A B ...")
    p.add_argument("--splishsplash-python", default=sys.executable,
                   help="interpreter that has pysplishsplash (default: this one)")
    p.add_argument("--pss-boundary", choices=sorted(BOUNDARIES), default="lattice",
                   help="SPlisHSPlasH walls (Akinci 2012 particles): taichi-cast's wall "
                        "lattice (default) or SPlisHSPlasH's own Poisson-disk surface sampling")
    p.add_argument("--pss-kernel", choices=sorted(KERNELS), default="precomputed",
                   help="SPlisHSPlasH's cubic spline: tabulated (its default) or analytic")
    p.add_argument("--no-viscosity", action="store_true",
                   help="SPlisHSPlasH without its viscosity pass")
    p.add_argument("--only", choices=["splishsplash", "taichi"], default=None,
                   help="run one side only (for checks)")
    p.add_argument("--timeout", type=float, default=3600, help="seconds per run")
    p.add_argument("--keep", action="store_true", help="keep the temporary scene folder")
    p.add_argument("--json", metavar="OUT", default=None, help="write all results here")
    p.add_argument("--child", metavar="SPEC", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        return child_main(args.child)
    if min(args.particles, args.steps, args.threads, args.repeats) < 1 or args.warmup < 0:
        p.error("--particles, --steps, --threads and --repeats must be >= 1, --warmup >= 0")

    num = scene_numbers(args.particles)
    folder = Path(tempfile.mkdtemp(prefix="pss_side_by_side_"))
    print(f"scene: N = {args.particles}, dx = {num['dx']:.6g} m, fluid lattice "
          f"{num['n_fluid_axes']} = {num['n_fluid']}, wall lattice {num['n_wall_lattice']}, "
          f"c = {num['sound_speed']:.4g} m/s, B = {num['stiffness']:.4g} Pa, "
          f"dt = {num['dt']:.4g} s; threads {args.threads}; folder {folder}", flush=True)
    runs = {"splishsplash": [], "taichi": []}
    workaround = None
    try:
        if args.only != "taichi":
            scene = write_scene(folder, num, args.pss_boundary, args.pss_kernel,
                                not args.no_viscosity)
            pss_env, workaround = splishsplash_env(args.splishsplash_python, args.threads)
            if workaround:
                print(f"note: {workaround}", flush=True)
        tc_env = dict(os.environ, OMP_NUM_THREADS=str(args.threads),
                      TAICHI_CAST_THREADS=str(args.threads))
        for k in range(args.repeats):
            if args.only != "taichi":
                r = run_splishsplash(args, num, folder, scene, pss_env, k)
                runs["splishsplash"].append(r)
                print(f"[{k}] SPlisHSPlasH  {r['particles_fluid']} fluid, "
                      f"{r['s_per_step']:.4g} s/step, "
                      f"{r['fluid_particle_steps_per_s']:.4g} fluid particle-steps/s, "
                      f"{r['neighbours_mean']:.3g} neighbours", flush=True)
            if args.only != "splishsplash":
                r = run_taichi(args, tc_env)
                runs["taichi"].append(r)
                print(f"[{k}] taichi-cast   {r['particles_fluid']} fluid, "
                      f"{r['s_per_step']:.4g} s/step, "
                      f"{r['fluid_particle_steps_per_s']:.4g} fluid particle-steps/s, "
                      f"{r['neighbours_mean']:.3g} neighbours", flush=True)
    finally:
        if not args.keep:
            shutil.rmtree(folder, ignore_errors=True)

    summary = {}
    for side, rs in runs.items():
        if len(rs) > 1:
            t = [r["s_per_step"] for r in rs]
            if max(t) > 1.25 * min(t):
                warn(f"{side}'s s/step varies by {max(t) / min(t):.2f} x between repeats: the "
                     f"machine is probably busy (load averages "
                     f"{[r.get('load_average_1min_before') for r in rs]}); rerun")
        if rs:
            summary[side] = {
                "particles_fluid": rs[0]["particles_fluid"],
                "particles_wall": rs[0]["particles_wall"],
                "s_per_step_median": statistics.median(r["s_per_step"] for r in rs),
                "fluid_particle_steps_per_s_median":
                    statistics.median(r["fluid_particle_steps_per_s"] for r in rs),
                "neighbours_mean": statistics.mean(r["neighbours_mean"] for r in rs),
            }
    if runs["splishsplash"] and runs["taichi"]:
        a, b = summary["splishsplash"], summary["taichi"]
        pairs = [t["fluid_particle_steps_per_s"] / s["fluid_particle_steps_per_s"]
                 for s, t in zip(runs["splishsplash"], runs["taichi"])]
        summary["ratio"] = {
            "taichi_over_splishsplash_fluid_particle_steps_per_s":
                b["fluid_particle_steps_per_s_median"] / a["fluid_particle_steps_per_s_median"],
            "per_pair": pairs,
            "splishsplash_over_taichi_s_per_step": a["s_per_step_median"]
                                                    / b["s_per_step_median"],
            "fluid_count_difference":
                (b["particles_fluid"] - a["particles_fluid"]) / a["particles_fluid"],
            "pair_interactions_per_s_ratio":
                (b["fluid_particle_steps_per_s_median"] * b["neighbours_mean"])
                / (a["fluid_particle_steps_per_s_median"] * a["neighbours_mean"]),
        }
    print("\nmedians over", args.repeats, "run(s) each:")
    print(f"{'':24s}{'fluid':>9s}{'walls':>9s}{'s/step':>12s}{'fluid p-steps/s':>17s}"
          f"{'neighbours':>12s}")
    for side, name in (("splishsplash", "SPlisHSPlasH WCSPH"), ("taichi", "taichi-cast")):
        if side in summary:
            s = summary[side]
            print(f"{name:24s}{s['particles_fluid']:9d}{s['particles_wall']:9d}"
                  f"{s['s_per_step_median']:12.4g}{s['fluid_particle_steps_per_s_median']:17.4g}"
                  f"{s['neighbours_mean']:12.3g}")
    if "ratio" in summary:
        q = summary["ratio"]
        print(f"ratio taichi-cast / SPlisHSPlasH (fluid particle-steps/s): "
              f"{q['taichi_over_splishsplash_fluid_particle_steps_per_s']:.3g} "
              f"(per pair: {', '.join(f'{x:.3g}' for x in q['per_pair'])}); "
              f"fluid counts differ by {100 * q['fluid_count_difference']:+.2f} %")
        if abs(q["fluid_count_difference"]) > 0.05:
            warn("the fluid particle counts differ by more than 5 %")
    if args.json:
        doc = {"args": {k: v for k, v in vars(args).items() if k != "child"},
               "scene": num, "ld_preload_workaround": workaround, "runs": runs,
               "summary": summary, "warnings": WARNINGS}
        Path(args.json).write_text(json.dumps(doc, indent=1))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
