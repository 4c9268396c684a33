"""The pour: an inlet buffer of melt moving in at the prescribed speed (setup/inflow.py plans
it), fed layer by layer from a pool of particles allocated at set-up, started, stopped and (for
a die-casting shot) following the plunger's speed profile.

The host side is one PourState whose `phase` says where the pour is:
    waiting   before inlet.start
    pouring   layers are emitted as the buffer moves in
    draining  the stop is due: the buffer still behind the inlet plane flows in (a shot's
              plunger stops where it is and stays)
    closed    the inlet speed is zero and nothing more enters
"""

from dataclasses import dataclass, field

import taichi as ti

from ..case.materials import enthalpy
from ..kinds import FLUID, INLET

WAITING, POURING, DRAINING, CLOSED = "waiting", "pouring", "draining", "closed"

# The pourer of a gravity pour that runs until the casting is full (inlet.stop = 'filled'): like
# a foundryman pouring a choked system, it keeps the basin (or the part's own cup) at its level
# rather than stopping the first time it brims. Its signal is the share of the opening's cells
# with melt standing in them (fill.py; for a stream that covers the whole opening, the share
# of the stream's cells the melt has backed up into): the opening is the cavity's top layer, the
# rim, so the rate falls in proportion as soon as melt stands there and is nil at BASIN_HIGH
# (half the old cup-full rule's 60 %, at which a choked basin was already spilling); the rate
# follows that target with a lag of a few checks (THROTTLE_LAG per check, every 25 steps), so
# that one surge does not shut the pour. The pour ends when the mould holds the cavity's
# capacity at rho0 (poured less spilled and vented), or when the basin has stood full with the pour throttled off for BASIN_DWELL s
# (its level not falling: the part takes no more).
BASIN_LOW = 0.0
BASIN_HIGH = 0.3
THROTTLE_LAG = 0.25
THROTTLE_OFF = 0.05
BASIN_DWELL = 0.3
ENDED_CAPACITY = "cavity capacity poured"
ENDED_BASIN = "basin full"


@dataclass
class PourState:
    phase: str = WAITING
    emitted: int = 0                  # particles drawn from the pool
    last_layer_depth: float = 0.0     # depth of the last buffer layer behind the inlet plane
    e_inflow: float = 0.0             # enthalpy brought in, J (J/m in 2D)
    speed_now: float = 0.0            # the inlet speed on the device
    plunger_travel: float = 0.0
    pool_exhausted_at: float | None = None
    stopped_at: float | None = None
    shot_history: list = field(default_factory=list)
    throttle: float = 1.0             # the pourer's share of the planned rate (gravity pours)
    full_since: float | None = None   # the basin full with the pour throttled off, since
    ended_by: str | None = None       # the pourer's reason to stop (capacity, basin full)
    rate_history: list = field(default_factory=list)   # [t, planned, actual kg/s] per frame
    entered_at_last_record: tuple = (0.0, 0)   # (t, particles past the plane) at the last frame

    @property
    def done(self) -> bool:
        """The stop was due (draining or closed)."""
        return self.phase in (DRAINING, CLOSED)

    @property
    def inlet_open(self) -> bool:
        return self.phase in (POURING, DRAINING)

    @property
    def closed(self) -> bool:
        """Nothing more will enter."""
        return self.phase == CLOSED


@ti.data_oriented
class Inflow:
    """The inlet's kernels: emitting a buffer layer and moving the buffer."""

    def __init__(self, fields, layout, thermal):
        self.f = fields
        self.thermal = thermal
        self.dim = fields.dim
        inl = layout.inlet
        d = self.dim
        self.inlet_material_index = int(layout.inlet_material) if inl is not None else 0
        # the centre in f64, as positions are (fields.py)
        self.inlet_centre = ti.Vector(list(inl.centre) if inl else [0.0] * d, dt=ti.f64)
        self.inlet_normal = ti.Vector(list(inl.normal) if inl else [0.0] * d, dt=ti.f32)

    @ti.kernel
    def emit(self, first: ti.i32, depth: ti.f32, H_in: ti.f64):
        """One layer of the inlet buffer from the pool, `depth` behind the inlet plane."""
        m = self.inlet_material_index
        for q in range(self.f.inlet_offsets.shape[0]):
            i = first + q
            x = self.inlet_centre + ti.cast(self.f.inlet_offsets[q] + depth * self.inlet_normal,
                                            ti.f64)
            v = self.f.inlet_speed[None] * self.inlet_normal
            self.f.props.kind[i] = INLET
            self.f.state.x[i] = x
            self.f.state.v[i] = v
            self.f.state.v_prev[i] = v
            self.f.state.rho[i] = self.f.mat.rho0[m]
            self.f.state.rho_prev[i] = self.f.mat.rho0[m]
            self.f.state.a_diss_prev[i] = ti.Vector.zero(ti.f32, self.dim)
            self.f.state.drho_diss_prev[i] = 0.0
            self.thermal.set_phase(i, m, H_in)
            self.f.record.t_frozen[i] = -1.0
            self.f.record.t_solid[i] = -1.0
            self.f.record.t_cold_shut[i] = -1.0

    @ti.func
    def move_buffer(self, i, dtf):
        """The buffer moves at the prescribed speed; past the inlet plane it is liquid."""
        v_in = self.f.inlet_speed[None] * self.inlet_normal
        x = self.f.state.x[i] + ti.cast(dtf * v_in, ti.f64)
        self.f.state.x[i] = x
        self.f.state.v[i] = v_in
        self.f.state.v_prev[i] = v_in
        if (x - self.inlet_centre).dot(self.inlet_normal) >= 0.0:
            self.f.props.kind[i] = FLUID
            self.f.state.rho_prev[i] = self.f.state.rho[i]
            self.f.state.a_diss_prev[i] = ti.Vector.zero(ti.f32, self.dim)


class PourDriver:
    """Inlet bookkeeping after each flow step (host side): start, new buffer layers, the stop
    (inflow.py's rule: time, mass or filled) and the next step's speed."""

    def __init__(self, plan, inflow: Inflow, fields, res, capacity_particles: int = 0):
        """capacity_particles: the cavity's lattice cells, the particles it holds at rho0."""
        self.plan = plan
        self.inflow = inflow
        self.f = fields
        self.dx = res.dx
        self.state = PourState()
        # a gravity pour to the full casting is regulated; a shot's plunger and a pour by time
        # or mass follow their plan
        self.regulated = plan.shot is None and plan.stop == "filled"
        self.capacity_mass = capacity_particles * plan.particle_mass
        self.H_in = float(enthalpy(res.materials.laws[inflow.inlet_material_index],
                                   res.inlet_temperature))

    def after_step(self, t: float, dt: float, n_active: int, filled: bool) -> int:
        """Advance the pour over the step that ended at t; returns the new count of particles
        in play."""
        plan, st, dx = self.plan, self.state, self.dx
        moved = st.speed_now * dt           # how far the buffer went in this step
        if st.phase != WAITING and plan.shot is not None:
            st.plunger_travel += moved / plan.gate_ratio
        if st.done:
            if plan.shot is not None:
                # a die-casting plunger stops where it is and stays: the buffer is its face,
                # holding the melt in the biscuit (it would splash out of an open sleeve)
                if st.phase == DRAINING:
                    self._set_speed(0.0)
                    st.phase = CLOSED
                return n_active
            # a pour: the buffer still behind the plane flows in, then the inlet closes
            if st.phase == DRAINING:
                st.last_layer_depth += moved
                if st.last_layer_depth >= 0.5 * dx:
                    self._set_speed(0.0)
                    st.phase = CLOSED
                else:
                    self._set_speed(self._profile_speed(t))
            return n_active
        if st.phase == WAITING:
            if t + 1e-12 < plan.start:
                return n_active
            st.phase = POURING
            self._set_speed(self._profile_speed(t))
            for layer in range(plan.layers):
                n_new = self._emit_layer(-(layer + 0.5) * dx, n_active, t)
                if n_new == n_active:
                    break
                n_active = n_new
            return n_active
        st.last_layer_depth += moved
        if self.regulated and st.ended_by is not None:
            # the pourer stops (regulate): what is behind the plane flows in at the plan's rate
            st.phase = DRAINING
            st.stopped_at = t
            self._set_speed(self._profile_speed(t))
            return n_active
        while st.last_layer_depth >= -(plan.layers - 1.5) * dx:
            n_new = n_active if self._stop_due(t, filled) else \
                self._emit_layer(st.last_layer_depth - dx, n_active, t)
            if n_new == n_active:
                st.phase = DRAINING
                st.stopped_at = t
                break
            n_active = n_new
        self._set_speed(self._profile_speed(t))
        return n_active

    def stop(self, t: float):
        """The flow stopped (heat-only stage): the pour is over."""
        if not self.state.done:
            self.state.phase = DRAINING if self.state.inlet_open else CLOSED
            self.state.stopped_at = t

    def regulate(self, t: float, basin_share: float, left_kg: float = 0.0):
        """The pourer (module constants): the rate from the basin's level, the end of the pour
        once the mould holds the cavity's capacity (what was poured less left_kg, the melt that
        spilled or left through outlets) or the basin stands full."""
        st = self.state
        if not self.regulated or st.phase != POURING:
            return
        span = BASIN_HIGH - BASIN_LOW
        target = min(max((BASIN_HIGH - basin_share) / span, 0.0), 1.0)
        st.throttle += THROTTLE_LAG * (target - st.throttle)
        if st.throttle < 1e-3 and target == 0.0:
            st.throttle = 0.0
        if st.emitted * self.plan.particle_mass - left_kg >= self.capacity_mass > 0:
            st.ended_by = ENDED_CAPACITY
        elif basin_share >= BASIN_HIGH and st.throttle <= THROTTLE_OFF:
            if st.full_since is None:
                st.full_since = t
            elif t - st.full_since >= BASIN_DWELL:
                st.ended_by = ENDED_BASIN
        else:
            st.full_since = None
        self._set_speed(self._profile_speed(t))

    def record_rate(self, t: float, behind_inlet: int):
        """[t, planned, actual kg/s] per frame: the actual is the mass that crossed the inlet
        plane since the last frame (emitted less what is still in the buffer behind it,
        behind_inlet particles now) over the time since."""
        st = self.state
        t0, e0 = st.entered_at_last_record
        entered = st.emitted - behind_inlet
        actual = ((entered - e0) * self.plan.particle_mass / (t - t0)) if t > t0 else 0.0
        planned = self.plan.mass_flow_rate if st.phase in (WAITING, POURING) and \
            t + 1e-12 >= self.plan.start else 0.0
        st.rate_history.append([t, planned, actual])
        st.entered_at_last_record = (t, entered)

    def record_shot(self, t: float):
        """[t, plunger speed, gate speed, plunger travel] per frame of a die-casting shot."""
        if self.plan.shot is not None:
            st = self.state
            ratio = self.plan.gate_ratio
            st.shot_history.append([t, st.speed_now / ratio, st.speed_now, st.plunger_travel])

    def _profile_speed(self, t: float) -> float:
        speed = self.plan.gate_speed(t - self.plan.start, self.state.plunger_travel)
        if self.regulated and self.state.phase == POURING:
            speed *= self.state.throttle
        return speed

    def _set_speed(self, v: float):
        """The inlet speed on the device, written only when it changes."""
        if v != self.state.speed_now:
            self.state.speed_now = v
            self.f.inlet_speed[None] = v

    def _emit_layer(self, depth: float, n_active: int, t: float) -> int:
        plan, st = self.plan, self.state
        if st.emitted + plan.points > plan.pool:
            if st.pool_exhausted_at is None:
                st.pool_exhausted_at = t
            return n_active
        self.inflow.emit(n_active, depth, self.H_in)
        st.emitted += plan.points
        st.last_layer_depth = depth
        st.e_inflow += plan.points * plan.particle_mass * self.H_in
        return n_active + plan.points

    def _stop_due(self, t: float, filled: bool) -> bool:
        plan, st = self.plan, self.state
        if plan.stop == "time":
            # stop_time is when melt stops crossing the plane: the buffer behind it drains
            # (layers - 1) spacings after the last layer enters; a shot's plunger simply stops
            drain = (0.0 if plan.shot is not None else
                     (plan.layers - 1) * self.dx / max(st.speed_now, 1e-12))
            return t >= plan.start + plan.stop_time - drain
        if plan.stop == "mass":
            return (st.emitted + plan.points) * plan.particle_mass > plan.stop_mass * (1 + 1e-9)
        if self.regulated:
            return filled or st.ended_by is not None
        return filled
