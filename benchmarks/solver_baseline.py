"""The pressure solver's numbers on the cases issue 30 names: per simulated second of flow, how
many steps, how long each, and how far the liquid's density strays from its rest density.

For each case the flow stage is stepped in-process (Simulation.advance_to) to the issue's time:
gravity_plate and bearing_block their first 0.12 s and 0.3 s, thin_lid_shot_2d its whole shot
(to the end of its flow stage, thermal.max_flow_time), the demo (solidify_sand_2d) its flow
stage, dambreak_3d its first 0.3 s (of 1 s: the whole would take some 12 minutes on 2 cores).
Reported:

- flow steps, the mean time step (simulated time / steps) and the smallest the watchdog saw;
- wall time per simulated second, the compile excluded (the first step is taken, and timed,
  apart) and the density sampling excluded;
- the liquid's density error |rho / rho0 - 1|, mean and max over the liquid, sampled at
  `--samples` evenly spaced times: as the solver carries it (rho, what the pressure sees), and
  by the arrangement (the neighbour sum of analysis/reports.compaction over the melt whose
  support is full), which is where a continuity density can disagree with its particles
  (issue 27);
- iterations per step: 1 for the weakly compressible solver (one force pass).

    python benchmarks/solver_baseline.py                      (all five, some 15 minutes on 2 cores)
    python benchmarks/solver_baseline.py --cases dambreak_3d --json /tmp/wcsph.json

Runs on the CPU with the machine's threads (TAICHI_CAST_THREADS); compare figures only from one
machine in one sitting.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from taichi_cast import runtime  # noqa: E402
from taichi_cast.case import load_case  # noqa: E402
from taichi_cast.kinds import FLUID  # noqa: E402

# case -> the simulated time of flow to measure (None: the case's flow stage, max_flow_time)
CASES = {"gravity_plate": 0.12, "bearing_block": 0.3, "thin_lid_shot_2d": None,
         "solidify_sand_2d": None, "dambreak_3d": 0.3}


def density_errors(sim) -> dict:
    """|rho / rho0 - 1| of the liquid as the solver carries it, and the arrangement's over the
    full-support melt (analysis/numerics.compaction's mean and 5th percentile)."""
    n = sim.n_active
    f = sim.fields
    kind = f.props.kind.to_numpy()[:n]
    liquid = kind == FLUID
    if not liquid.any():
        return {}
    rho0 = sim.res.materials.rho0[f.props.material.to_numpy()[:n]]
    err = np.abs(f.state.rho.to_numpy()[:n] / rho0 - 1.0)[liquid]
    c = sim.reports.compaction() or {}
    return {"mean": float(err.mean()), "max": float(err.max()),
            "arrangement_mean": c.get("mean"), "arrangement_p5": c.get("p5")}


def measure(name: str, t_end: float | None, samples: int) -> dict:
    from taichi_cast.simulation import Simulation
    case = load_case(ROOT / "moulds" / f"{name}.toml")
    sim = Simulation(case, arch="cpu")
    sim.begin()
    if sim.stage != "flow":
        return {"case": name, "skipped": "no flow stage"}
    if t_end is None:
        t_end = float(case.thermal.max_flow_time)
    t0 = time.perf_counter()
    sim.step()                                            # the compile, timed apart
    compile_s = time.perf_counter() - t0
    first_t, first_steps = sim.t, sim.flow_steps
    wall, errs = 0.0, []
    for k in range(1, samples + 1):
        target = first_t + (t_end - first_t) * k / samples
        t0 = time.perf_counter()
        sim.advance_to(target)
        wall += time.perf_counter() - t0
        if sim.stage != "flow":
            break
        errs.append(density_errors(sim))
    steps = sim.flow_steps - first_steps
    simulated = sim.t - first_t
    errs = [e for e in errs if e]
    pick = lambda key, fn: (float(fn([e[key] for e in errs if e.get(key) is not None]))  # noqa
                            if errs else None)
    h = sim.fields.health.to_numpy()
    return {"case": name, "solver": "wcsph", "particles": {"melt": sim.n_fluid,
                                                           "mould": sim.n_wall},
            "simulated_s": simulated, "flow_steps": steps, "mean_dt_s": simulated / steps,
            "iterations_per_step": 1, "wall_s": wall, "compile_s": compile_s,
            "wall_per_simulated_s": wall / simulated,
            "density_error": {"mean": pick("mean", np.mean), "max": pick("max", np.max),
                              "arrangement_mean": pick("arrangement_mean", np.mean),
                              "arrangement_p5_min": pick("arrangement_p5", np.min),
                              "samples": len(errs)},
            "sound_speed": sim.res.sound_speed, "v_max_last": float(h["v_max"]),
            # which limit set the steps (run.json numerics.time_step; the compile step included)
            "time_step": sim.reports.time_step_bounds()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", nargs="*", default=list(CASES), choices=list(CASES))
    ap.add_argument("--samples", type=int, default=10)
    ap.add_argument("--json", type=Path, help="write the figures here")
    args = ap.parse_args(argv)
    runtime.init("cpu")
    rows = []
    for name in args.cases:
        r = measure(name, CASES[name], args.samples)
        rows.append(r)
        if "skipped" in r:
            print(f"{name}: {r['skipped']}")
            continue
        d = r["density_error"]
        print(f"{name}: {r['simulated_s']:.4g} s in {r['flow_steps']} steps "
              f"(dt {r['mean_dt_s']:.3g} s), {r['wall_per_simulated_s']:.1f} s wall per "
              f"simulated s; density error mean {d['mean']:.2%} max {d['max']:.2%}, "
              f"arrangement mean {d['arrangement_mean']:.4f} (p5 min "
              f"{d['arrangement_p5_min']:.3f}); steps mostly bound by "
              f"{r['time_step']['mostly']} ({r['time_step']['share'][r['time_step']['mostly']]:.2%})",
              flush=True)
        if args.json:                            # after each case: a cut-short run keeps them
            args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
