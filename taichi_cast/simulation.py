"""A casting simulation composed of its solvers: describe (case/), set up (setup/), step
(solver/), watch (analysis/).

`Simulation(case)` checks the memory it will need, lays out the initial particles (numpy),
allocates every Taichi field once and uploads them; `step()` advances one time step as a short
list of passes, each in its own solver with its equations (physics.md numbers in their
docstrings); `check()` runs the watchdog, the fill and the stage control between steps;
`run()` / `next_frame()` drive frames; `snapshot()` reads the particles back.

Once the melt is at rest (every liquid particle slower than thermal.rest_speed for
thermal.rest_time) or at thermal.max_flow_time, the run enters the heat-only stage: velocities
are zeroed (the kinetic energy discarded is recorded), the neighbour grid is built once, and
only conduction runs, at the diffusion-limited time step, until all melt is solid or end_time.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import taichi as ti

from . import runtime
from .analysis.reports import Geometry, Population, Reports
from .case import Case
from .errors import TaichiCastError
from .kinds import VENTED, WALL
from .setup.layout import build_layout
from .setup.resolve import Switches, check_resources, prepare, resolve
from .solver.boundary import Boundary
from .solver.exits import Exits
from .solver.fields import ParticleFields, misaligned
from .solver.fill import Fill
from .solver.flow import VERLET_EULER_EVERY, Flow
from .solver.fronts import Fronts
from .solver.neighbours import NeighbourGrid
from .solver.pour import ENDED_BASIN, Inflow, PourDriver
from .solver.thermal import Thermal



@dataclass
class Clock:
    """Simulated time, step counts and wall time per stage."""
    t: float = 0.0
    steps: int = 0
    flow_steps: int = 0
    compile_s: float | None = None
    wall_s: float = 0.0
    stage_wall: dict = field(default_factory=lambda: {"flow": 0.0, "heat": 0.0})
    stage_name: str = "flow"
    stage_started: float | None = None


@dataclass
class StageState:
    """Flow, or the heat-only stage (from when and why)."""
    name: str = "flow"
    heat_only_since: float | None = None
    heat_only_reason: str | None = None
    rest_since: float | None = None
    kinetic_energy_discarded: float = 0.0


@dataclass
class FrameState:
    begun: bool = False
    target: float | None = None      # the frame next_frame is on its way to


@ti.data_oriented
class Simulation:
    """A case turned into Taichi fields; `step()`/`run()` advance it, `snapshot()` reads it,
    `reports` (analysis/reports.py) reads out the rest: summaries, the fill, the watchdog."""

    def __init__(self, case: Case, arch: str = "cpu", mould_cache: bool = True, log=None):
        self.source_case = case
        case, self.mould_sample = prepare(case, use_cache=mould_cache, log=log)
        self.case = case
        self.arch = arch
        self.dim = dim = case.dim
        self.res = res = resolve(case)
        check_resources(case, res)
        runtime.init(arch)
        # the initial particles as numpy: uploaded below, then let go (only their geometry stays)
        layout = build_layout(case, res, self.mould_sample)
        self.sw = sw = Switches.build(case, res, layout)
        self.inlet = layout.inlet
        self.population = Population(n_fluid=layout.n_fluid, n_wall=layout.n_wall, n=layout.n,
                                     n_active=layout.n_fluid + layout.n_wall)
        # the solvers, each owning its passes; the fields are shared, owned by `fields`
        self.fields = f = ParticleFields(dim, layout, res, len(res.outlet_names), sw.variable_h)
        margin = res.wall_layers * res.dx + res.cell_size
        self.grid = NeighbourGrid(dim, f.state.x, f.props.kind,
                                  np.asarray(case.domain.lower) - margin,
                                  np.asarray(case.domain.upper) + margin, res.cell_size, layout.n,
                                  deterministic=(arch == "cpu"), retired_from=VENTED,
                                  mould_code=WALL)
        self.thermal = Thermal(f, self.grid, res, sw)
        self.inflow = Inflow(f, layout, self.thermal)
        self.exits = Exits(f, layout, res, sw)
        self.flow = Flow(f, self.grid, self.exits, self.inflow, res, sw,
                         launch_by_pass=runtime.profiling())
        self.boundary = Boundary(f, self.grid, res)
        self.fronts = Fronts(f, self.grid, res, sw)
        self.fill = Fill(f, layout, res)
        self.pour = (PourDriver(layout.inlet, self.inflow, f, res,
                                capacity_particles=int(layout.cavity_mask.sum()))
                     if layout.inlet else None)
        mass = f.upload(layout, res)
        if arch == "vulkan":
            self._check_layout()
        # host state, one small record each
        self.clock = Clock()
        self.stage_state = StageState()
        self.frames = FrameState()
        # the read-outs, handed what they read (and owning the monitors' state)
        self.reports = Reports(
            fields=f, grid=self.grid, flow=self.flow, res=res, dim=dim,
            geometry=Geometry(cavity_mask=layout.cavity_mask, vent_mask=layout.vent_mask,
                              spill=layout.spill, mould_sample=self.mould_sample,
                              plan=layout.inlet),
            pour=self.pour, fill=self.fill, clock=self.clock, stage_state=self.stage_state,
            population=self.population)
        f.reset_health()
        self.thermal.update_phase(self.n_active)
        self.initial_mass = float(mass[: layout.n_fluid].astype(np.float64).sum())
        self.reports.initial_enthalpy = self.reports.total_enthalpy()

    def _device_fields(self):
        """The solvers' attributes, among them every Taichi field of the simulation."""
        parts = (self.fields, self.grid, self.thermal, self.inflow, self.exits, self.flow,
                 self.boundary, self.fronts, self.fill, self.pour)
        return [v for part in parts if part is not None for v in vars(part).values()]

    def _check_layout(self):
        """On the SPIR-V backend a member off its alignment (an f64 four bytes off, a 4-byte
        member after a field of bytes of odd size) is read and written over its neighbour
        (solver/fields.py): refuse to run on such a layout rather than compute with it."""
        bad = misaligned(self._device_fields())
        if bad:
            raise TaichiCastError(
                f"--arch {self.arch}: {len(bad)} field member(s) sit off their alignment in the "
                f"device's memory layout ({', '.join(bad[:4])}), where Taichi's SPIR-V backend "
                f"would read and write them over their neighbours. This is a bug in taichi_cast "
                f"(solver/fields.py keeps the f64 and the byte fields in trees of their own); "
                f"run with --arch cpu.")

    # ----------------------------------------------------------- stepping
    def step(self, t_target: float | None = None):
        """Advance one time step (never past t_target): a flow step, or in the heat-only stage a
        conduction step."""
        n = self.n_active
        t_before = self.t
        target = 1e30 if t_target is None else t_target
        clock = self.clock
        if self.stage == "heat":
            if not self.thermal.lists_tried:
                self.thermal.build_lists(n)                     # H0 nothing moves: neighbours once
            clock.t = self.thermal.heat_time(target)            # H1 dt: the diffusion limit
            self.thermal.conduct(n)                             # H2 eq. (24); T, f_s eq. (23)
        else:
            self.grid.build(n)                                  # P1 counting sort into cells
            if clock.steps % self.case.sph.sort_every == 0:
                self._reorder(n)                                # P2 memory into cell order
            self.flow.forces(n, self.boundary)                  # P3-P5 p, walls, eqs. (16)-(22)
            self.thermal.flow_pass(n, clock.flow_steps)         # P6 eq. (24), on its cadence
            if self.fronts.due(clock.flow_steps):
                self.fronts.check(n)                            # P7 fronts meeting (cold shuts)
            euler = int(clock.flow_steps % VERLET_EULER_EVERY == 0)
            reinit = int(self.res.reinit_every > 0 and clock.flow_steps > 0
                         and clock.flow_steps % self.res.reinit_every == 0)
            clock.t = self.flow.integrate(n, target, euler,     # P8 time step, Verlet, exits,
                                          reinit)               #    density from the arrangement
            clock.flow_steps += 1
        clock.steps += 1
        if self.pour is not None and self.stage == "flow":    # P9 inflow
            self.population.n_active = self.pour.after_step(self.t, self.t - t_before,
                                                            self.n_active,
                                                            self.fill.state.time is not None)

    def _reorder(self, n: int):
        self.fields.reorder(n, self.grid.sorted_index)
        self.grid.reset_identity(n)
        if self.res.thermal_active:
            self.thermal.refresh_conductivity(n)     # k is per slot (work), not sorted

    def check(self):
        """Between steps: the watchdog, the fill, the stage (flow -> heat-only)."""
        self.reports.check_health()
        self.update_fill()
        if self.pour is not None and self.stage == "flow":
            if self.pour.regulated:                                   # the pourer (pour.py)
                self.pour.regulate(self.t, self.fill.basin_share(), self.reports.outflow_mass())
            if self.pour.state.ended_by == ENDED_BASIN:
                self.fill.mark_full(self.t, ENDED_BASIN)
        self._check_stage()

    def update_fill(self):
        return self.fill.update(self.n_active, self.t,
                                poured=self.pour is not None and self.pour.state.emitted > 0,
                                regulated=self.pour is not None and self.pour.regulated)

    def enter_heat_only(self, reason: str):
        """Stop the flow and continue with conduction only (see the module docstring)."""
        if self.stage == "heat":
            return
        n = self.n_active
        if self.res.thermal_active and self.clock.flow_steps > 0:
            self.thermal.catch_up(n)         # bring H up to the switch time
        self.stage_state.kinetic_energy_discarded = float(self.flow.zero_velocities(n))
        # the pour is over when the flow stops (a buffer still behind the plane stays melt there)
        if self.pour is not None:
            self.pour.stop(self.t)
        self.grid.build(n)
        self._reorder(n)
        self.grid.build(n)
        st = self.stage_state
        st.name = "heat"
        st.heat_only_since = self.t
        st.heat_only_reason = reason
        self._stage_clock_switch()

    def _stage_clock_switch(self):
        now = time.perf_counter()
        c = self.clock
        if c.stage_started is not None:
            c.stage_wall[c.stage_name] += now - c.stage_started
        c.stage_name = self.stage
        c.stage_started = now

    def _check_stage(self):
        """Flow -> heat-only when the melt has come to rest (or at max_flow_time)."""
        th = self.case.thermal
        if self.stage != "flow" or not self.res.thermal_active or th.heat_only == "never":
            return
        if self.pour is not None and (not self.pour.state.closed
                                      or self.pour.state.emitted == 0):
            return                    # the melt cannot be at rest while it is still poured
        if th.max_flow_time is not None and self.t >= th.max_flow_time * (1 - 1e-12):
            self.enter_heat_only(f"thermal.max_flow_time = {th.max_flow_time} s reached")
            return
        st = self.stage_state
        if float(self.fields.health.v_max[None]) < th.rest_speed:
            if st.rest_since is None:
                st.rest_since = self.t
            elif self.t - st.rest_since >= th.rest_time:
                self.enter_heat_only(f"melt at rest (every particle slower than "
                                     f"{th.rest_speed} m/s for {th.rest_time} s)")
        else:
            st.rest_since = None

    @property
    def all_solid(self) -> bool:
        return self.res.thermal_active and self.res.solidifying and \
            self.thermal.liquid_left == 0

    @property
    def ends_when_solid(self) -> bool:
        """The run ends when all melt is solid: process.until = "solidified", or a run to
        end_time whose thermal.stop_when_solid stops it sooner."""
        until = self.case.process.until
        return until == "solidified" or (until == "end_time"
                                         and self.case.thermal.stop_when_solid)

    @property
    def finished(self) -> bool:
        if self.case.process.until == "filled":
            return self.fill.state.time is not None
        return self.ends_when_solid and self.all_solid and not self.pouring_active

    @property
    def pouring_active(self) -> bool:
        return self.pour is not None and not self.pour.state.done

    def advance_to(self, t_target: float, check_every: int = 25, progress=None,
                   wall_budget: float | None = None):
        """Step until t_target (or the run is finished); with wall_budget (s), stop sooner once
        that much wall time has gone (an interactive driver calls again)."""
        start = time.perf_counter()
        if self.clock.stage_started is None:
            self._stage_clock_switch()
        k = 0
        mft = self.case.thermal.max_flow_time if self.res.thermal_active else None
        while self.t < t_target * (1 - 1e-12) and not self.finished:
            if wall_budget is not None and k and time.perf_counter() - start > wall_budget:
                break
            switch_due = (mft is not None and self.stage == "flow"
                          and self.case.thermal.heat_only != "never")
            # the flow stage ends exactly at max_flow_time
            self.step(min(t_target, mft) if switch_due and mft > self.t else t_target)
            if self.clock.compile_s is None:
                self.clock.compile_s = time.perf_counter() - start
            k += 1
            if switch_due and self.t >= mft * (1 - 1e-12):
                self._check_stage()
            if k % check_every == 0:
                self.check()
                if progress:
                    progress(self.t)
        self.check()
        self._stage_clock_switch()
        self.clock.wall_s += time.perf_counter() - start

    def begin(self):
        """Prepare t = 0 (the heat-only stage of an instant fill, the first fill and shot records);
        done once, by run() or by a driver that steps frame by frame (the viewer)."""
        if self.frames.begun:
            return
        self.frames.begun = True
        if self.res.thermal_active and self.case.thermal.heat_only == "from_start":
            self.enter_heat_only("thermal.heat_only = 'from_start' (instant fill)")
        self.update_fill()
        self._frame_records()

    def done(self, end_time: float | None = None) -> bool:
        end = self.case.end_time if end_time is None else end_time
        return self.t >= end * (1 - 1e-12) or self.finished

    def next_frame(self, end_time: float | None = None, fps: float | None = None, progress=None,
                   wall_budget: float | None = None) -> bool:
        """Advance to the next output frame: 1/fps in the flow stage, output.heat_frame_interval
        in the heat-only stage, never past end_time. Returns False when wall_budget (s) ran out
        before the frame was reached (the next call goes on to the same frame)."""
        self.begin()
        if self.frames.target is None:
            end = self.case.end_time if end_time is None else end_time
            fps = self.case.output.fps if fps is None else fps
            if self.stage == "flow":
                t_frame = (math.floor(self.t * fps + 1e-6) + 1) / fps
            else:
                t_frame = self.t + self.case.output.heat_frame_interval
            self.frames.target = min(t_frame, end)
        self.advance_to(self.frames.target, progress=progress, wall_budget=wall_budget)
        if self.t < self.frames.target * (1 - 1e-12) and not self.finished:
            return False
        self.frames.target = None
        self._frame_records()
        return True

    def run(self, end_time: float | None = None, fps: float | None = None,
            on_frame: "Callable | None" = None,
            progress: "Callable | None" = None, resume_frame: int | None = None):
        """Run to end_time (or until all melt is solid, thermal.stop_when_solid), calling
        on_frame(sim, frame_index) at t = 0, every 1/fps in the flow stage and every
        output.heat_frame_interval in the heat-only stage. resume_frame: the state is that of
        frame k restored from a checkpoint; go on from there (frame k is not called again)."""
        if resume_frame is None:
            self.begin()
            if on_frame:
                on_frame(self, 0)
            k = 0
        else:
            k = resume_frame
        while not self.done(end_time):
            self.next_frame(end_time, fps, progress=progress)
            k += 1
            if progress:
                progress(self.t)
            if on_frame:
                on_frame(self, k)

    def neighbour_counts(self) -> np.ndarray:
        """Neighbours inside the support of each particle (in current memory order)."""
        self.grid.build(self.n_active)
        out = np.zeros(self.n_active, dtype=np.int32)
        self.flow.neighbour_counts(self.n_active, out)
        return out

    # ----------------------------------------------------------- snapshots
    def snapshot(self) -> dict:
        """All particles in their original order, as numpy arrays (SI units, T in deg C).

        Only particles in play: a pour adds its particles at the end, in the order they entered.
        kind: 0 liquid, 1 mould/wall, 2 frozen melt, 3 melt in the inlet buffer, 5 left through
        an outlet, 6 spilled over the top (5 and 6 keep where and how fast they left). Thermal
        results per particle: H (J/kg), fs (solid fraction), t_frozen (when it became rigid, -1
        if not), t_solid (when f_s reached 1, -1 if not), cooling_rate (K/s) and
        thermal_gradient (K/m) at t_solid, and niyama = G / sqrt(cooling rate) in (K s)^0.5 / m
        (NaN until solid; divide by 1000 for the customary (K s)^0.5 / mm).
        """
        return self.reports.snapshot()

    def _frame_records(self):
        """At every output frame: the fill's and the pour's histories, and in the flow stage
        the watches (analysis/reports.py)."""
        self.fill.state.history.append([self.t, self.fill.state.fraction])
        if self.pour is not None:
            self.pour.record_shot(self.t)
            if self.pour.regulated:
                self.pour.record_rate(self.t, self.reports.behind_inlet())
        if self.stage == "flow":
            self.reports.watch_frame()

    # ----------------------------------------------------------- read-only faces
    t = property(lambda self: self.clock.t)
    steps = property(lambda self: self.clock.steps)
    flow_steps = property(lambda self: self.clock.flow_steps)
    compile_s = property(lambda self: self.clock.compile_s)
    wall_s = property(lambda self: self.clock.wall_s)
    stage = property(lambda self: self.stage_state.name)
    n_active = property(lambda self: self.population.n_active)
    n_fluid = property(lambda self: self.population.n_fluid)
    n_wall = property(lambda self: self.population.n_wall)
    n = property(lambda self: self.population.n)
