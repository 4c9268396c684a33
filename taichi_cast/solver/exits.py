"""Where melt leaves: outlets (vents, overflows), spills over the top, and escapes.

A melt particle inside an outlet's box leaves through it. Where the top is open (an STL mould's
opening, a box without a top wall), melt leaving the domain through the top face, or anywhere
above the top of the walls beside the pouring opening (over the rim), has spilled: counted, not
an error. Leaving anywhere else means it went through a wall: counted as escaped, which the
watchdog turns into an error. A particle that left keeps its last position and velocity (the
snapshots show where it left) but the neighbour grid bins it apart.
"""

import numpy as np
import taichi as ti

from ..kinds import SPILLED, VENTED


@ti.data_oriented
class Exits:
    def __init__(self, fields, layout, res, switches, case):
        self.f = fields
        self.sw = switches
        self.dim = fields.dim
        self.n_outlets = len(case.outlet)
        spill = layout.spill
        self.spill_axis = spill.axis
        self.spill_sign = spill.sign
        self.wall_top = spill.wall_top
        self.top_face = spill.top_face
        zero = [0.0] * self.dim
        # the bounds positions meet, in f64 as positions are (fields.py)
        self.open_lo = ti.Vector(list(spill.open_lo) if spill.rim_spill else zero, dt=ti.f64)
        self.open_hi = ti.Vector(list(spill.open_hi) if spill.rim_spill else zero, dt=ti.f64)
        self.dom_lo = ti.Vector(list(np.asarray(case.domain.lower) - 0.5 * res.dx), dt=ti.f64)
        self.dom_hi = ti.Vector(list(np.asarray(case.domain.upper) + 0.5 * res.dx), dt=ti.f64)

    @ti.func
    def retire(self, i, k, v):
        """Melt particle i leaves the simulation through outlet k (k = n_outlets: spilled over
        the top); its mass, enthalpy and speed are counted."""
        self.f.props.kind[i] = VENTED if k < self.n_outlets else SPILLED
        mass = ti.cast(self.f.props.mass[i], ti.f64)
        ti.atomic_add(self.f.outlets.count[k], 1)
        ti.atomic_add(self.f.outlets.mass[k], mass)
        ti.atomic_add(self.f.outlets.enthalpy[k], mass * self.f.state.H[i])
        ti.atomic_add(self.f.outlets.mass_speed[k], mass * ti.cast(v.norm(), ti.f64))
        t = ti.cast(self.f.clock.t[None], ti.f32)
        if self.f.outlets.first[k] < 0.0:
            self.f.outlets.first[k] = t

    @ti.func
    def leave(self, i, x, v_new):
        """After melt particle i moved to x: an outlet, a spill or an escape? Returns 1 when it
        left the simulation."""
        gone = 0
        for k in ti.static(range(self.n_outlets)):
            if gone == 0:
                inside = 1
                for d in ti.static(range(self.dim)):
                    if x[d] < self.f.outlet_lo[k][d] or x[d] > self.f.outlet_hi[k][d]:
                        inside = 0
                if inside:
                    self.retire(i, k, v_new)
                    gone = 1
        out = 0
        for d in ti.static(range(self.dim)):
            if x[d] < self.dom_lo[d] or x[d] > self.dom_hi[d]:
                out = 1
        if ti.static(self.sw.rim_spill):
            # over the rim: above the mould's top, outside the pouring opening
            if gone == 0 and self.spill_sign * x[self.spill_axis] > self.wall_top:
                beside = 0
                for d in ti.static(range(self.dim)):
                    if d != self.spill_axis:
                        if x[d] < self.open_lo[d] or x[d] > self.open_hi[d]:
                            beside = 1
                if beside:
                    self.retire(i, self.n_outlets, v_new)
                    gone = 1
        if out and gone == 0:
            spill = 0
            if ti.static(self.spill_axis >= 0 and self.sw.top_open):
                up = self.spill_sign * x[self.spill_axis]
                if up >= self.wall_top or up > self.top_face:
                    spill = 1
            if spill:
                self.retire(i, self.n_outlets, v_new)
                gone = 1
            else:
                ti.atomic_add(self.f.health.escaped[None], 1)
                ti.atomic_max(self.f.health.escaped_example[None], self.f.props.id[i])
        return gone
