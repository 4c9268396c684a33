"""`taichi-cast bench`: particle-steps per second on a standard 3D dam break.

The case: a water column a x a x 2a (a = 0.2 m) at one end of a closed tank 4a x a x 2.5a, the
spacing chosen so the column holds about N particles. The first step is timed separately (it
includes Taichi's compilation, `compile_s`), then `warmup` steps run untimed, then `steps` steps
are timed. `pair_interactions_per_s` = fluid particle-steps/s x mean neighbours of a fluid
particle, the figure that compares codes with different kernel supports.

With `thermal=True` the column is A356 at 700 deg C in an H13 die at 200 deg C: the flow steps then
include the conduction pass (eq. 24) every `heat_every` steps, the conduction pass is timed alone,
and after the flow steps the run enters the heat-only stage and times as many conduction-only steps.
The ratios compare the two stages measured in the same run on the same particles.
"""
from __future__ import annotations

import time

import numpy as np

from .case import case_from_dict

COLUMN = 0.2


def bench_case(particles: int, support_ratio: float | None, thermal: bool = False):
    dx = COLUMN * (2.0 / particles) ** (1.0 / 3.0)
    sph = {"spacing": dx}
    if support_ratio is not None:
        sph["smoothing_ratio"] = support_ratio / 2.0
    fluid = {"material": "water", "lower": [0, 0, 0], "upper": [COLUMN, COLUMN, 2 * COLUMN]}
    extra = {}
    if thermal:
        fluid.update(material="a356", temperature=700.0)
        extra = {"mould": {"material": "h13_steel", "temperature": 200.0},
                 "thermal": {"heat_only": "never"}}
    return case_from_dict({
        "schema": 1, "name": "bench_dambreak_3d", "dim": 3, "end_time": 10.0,
        "domain": {"lower": [0, 0, 0], "upper": [4 * COLUMN, COLUMN, 2.5 * COLUMN], "walls": "box"},
        "sph": sph, "fluid": [fluid], **extra,
    }, source="bench")


def run_bench(particles: int = 100_000, steps: int = 100, warmup: int = 20,
              support_ratio: float | None = None, arch: str = "cpu",
              thermal: bool = False) -> dict:
    from .kinds import FLUID
    from .simulation import Simulation

    case = bench_case(particles, support_ratio, thermal)
    t0 = time.perf_counter()
    sim = Simulation(case, arch=arch)
    setup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    sim.step()
    sim.fields.clock.t[None]  # wait for the device
    compile_s = time.perf_counter() - t0
    for _ in range(warmup):
        sim.step()
    sim.fields.clock.t[None]
    t_sim0 = sim.t
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step()
    sim.fields.clock.t[None]
    elapsed = time.perf_counter() - t0
    flow_dt = (sim.t - t_sim0) / steps
    sim.reports.check_health()
    counts = sim.neighbour_counts()
    kind = sim.fields.props.kind.to_numpy()
    nbr_fluid = float(np.mean(counts[kind == FLUID]))
    s_per_step = elapsed / steps
    fluid_ps = sim.n_fluid / s_per_step
    import taichi as ti
    res = {
        "arch": arch,
        "particles_fluid": sim.n_fluid,
        "particles_wall": sim.n_wall,
        "spacing_m": sim.res.dx,
        "support_radius_dx": sim.res.support / sim.res.dx,
        "neighbours_mean": nbr_fluid,
        "neighbours_mean_all": float(np.mean(counts)),
        "setup_s": setup_s,
        "compile_s": compile_s,
        "steps": steps,
        "s_per_step": s_per_step,
        "particle_steps_per_s": sim.n / s_per_step,
        "fluid_particle_steps_per_s": fluid_ps,
        "pair_interactions_per_s": fluid_ps * nbr_fluid,
        "simulated_time_s": sim.t,
        "taichi": ".".join(map(str, ti.__version__)),
    }
    if thermal:
        res.update(_bench_heat(sim, steps, s_per_step, flow_dt))
    return res


def _bench_heat(sim, steps: int, s_per_flow_step: float, flow_dt: float) -> dict:
    passes = 10
    t0 = time.perf_counter()
    for _ in range(passes):
        sim.thermal.conduct(sim.n)
    sim.fields.clock.t[None]
    conduct_s = (time.perf_counter() - t0) / passes
    sim.enter_heat_only("bench")
    sim.step()                      # compiles the heat-only time step
    t_sim0 = sim.t
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step()
    sim.fields.clock.t[None]
    heat_s = (time.perf_counter() - t0) / steps
    heat_dt = (sim.t - t_sim0) / steps
    sim.reports.check_health()
    return {
        "heat_every": sim.res.heat_every,
        "conduction_pass_s": conduct_s,
        "conduction_share_of_flow_step": conduct_s / sim.res.heat_every / s_per_flow_step,
        "flow_dt_s": flow_dt,
        "heat_only_s_per_step": heat_s,
        "heat_only_dt_s": heat_dt,
        "heat_only_step_cost_ratio": heat_s / s_per_flow_step,
        "heat_only_dt_ratio": heat_dt / flow_dt,
        "heat_only_simulated_time_speedup": (heat_dt / heat_s) / (flow_dt / s_per_flow_step),
    }


def run_render_bench(particles: int = 200_000, size=(1280, 720), frames: int = 10,
                     arch: str = "cpu", style: str = "particles") -> dict:
    """ms per frame of the renderer: a block of `particles` spheres (a melt column on the
    lattice, a quarter of it hot) seen by the iso camera, colours from the temperature map.
    style 'surface': the block's surface reconstructed each frame (post/surface.py, as a 3D
    run's frames are) and drawn as triangles, the two timed apart."""
    from .post.colours import colour_map, value_colours
    from .post.render import Renderer, camera_preset
    if style not in ("particles", "surface"):
        raise ValueError(f"render style '{style}' is unknown: choose particles or surface")

    side = int(round((particles / 2) ** (1 / 3)))
    nx, ny, nz = side, side, max(1, particles // (side * side))
    dx = 0.002
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"),
                 axis=-1).reshape(-1, 3)[:particles]
    pts = ((g + 0.5) * dx).astype(np.float32)
    T = 20.0 + 680.0 * (pts[:, 2] > 0.75 * pts[:, 2].max())
    lut = colour_map("inferno")
    cols = lut[(np.clip((T - 20) / 680, 0, 1) * 255).astype(int)]
    w, h = size
    cam = camera_preset("iso", pts.min(axis=0), pts.max(axis=0), w / h)
    if style == "surface":
        from .post.surface import reconstruct
        scale = (20.0, 700.0)

        def frame():
            surf = reconstruct(pts, dx, 1.3, {"T": T})
            t_draw = time.perf_counter()
            img = ren.render(np.zeros((0, 3)), np.zeros((0, 3)), 0.0, cam,
                             mesh=(surf.vertices, surf.triangles,
                                   value_colours(surf.point_data["T"], scale, lut),
                                   surf.normals))
            return img, surf.seconds, time.perf_counter() - t_draw, len(surf.triangles)
    else:
        def frame():
            t_draw = time.perf_counter()
            img = ren.render(pts, cols, 0.5 * dx, cam)
            return img, 0.0, time.perf_counter() - t_draw, 0
    t0 = time.perf_counter()
    ren = Renderer(w, h, len(pts) if style == "particles" else 1, arch=arch)
    frame()                                            # compiles
    first_s = time.perf_counter() - t0
    recon = draw = 0.0
    t0 = time.perf_counter()
    for _ in range(frames):
        img, r_s, d_s, triangles = frame()
        recon += r_s
        draw += d_s
    per = (time.perf_counter() - t0) / frames
    covered = float(np.mean(np.any(img != img[0, 0], axis=2)))
    out = {"arch": arch, "style": style, "particles": len(pts), "width": w, "height": h,
           "frames": frames, "first_frame_s": first_s, "ms_per_frame": 1000 * per,
           "image_fraction_covered": covered}
    if style == "surface":
        out.update(reconstruct_ms_per_frame=1000 * recon / frames,
                   draw_ms_per_frame=1000 * draw / frames, triangles=triangles)
    return out
