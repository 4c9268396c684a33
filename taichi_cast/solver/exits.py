"""Where melt leaves: outlets (vents, overflows), spills over the top, and escapes.

A melt particle inside an outlet's box leaves through it. Where the top is open (an STL mould's
opening, a box without a top wall), melt leaving the domain through the top face, or anywhere
higher than an STL mould's pouring opening and beside it (over the rim), has spilled: counted, not
an error. Leaving anywhere else means it went through a wall: counted as escaped, which the
watchdog turns into an error. A particle that left keeps its last position and velocity (the
snapshots show where it left) but the neighbour grid bins it apart.
"""

import numpy as np
import taichi as ti

from ..kinds import SPILLED, VENTED


@ti.data_oriented
class Exits:
    def __init__(self, fields, layout, res, switches):
        self.f = fields
        self.sw = switches
        self.dim = fields.dim
        self.n_outlets = len(res.outlet_names)
        spill = layout.spill
        self.spill_axis = spill.axis
        self.spill_sign = spill.sign
        self.wall_top = spill.wall_top
        self.rim_level = spill.rim_level
        self.top_face = spill.top_face
        self.dx = float(res.dx)
        # the columns over the pouring opening (setup/layout.spill_rule), as i32: a byte field
        # would shift the alignment of what follows it on Vulkan (fields.py)
        cols = spill.rim_columns if spill.rim_spill else np.zeros((1,) * (self.dim - 1), bool)
        self.rim_columns = ti.field(ti.i32, shape=cols.shape)
        self.rim_columns.from_numpy(cols.astype(np.int32))
        self.rim_shape = ti.Vector(list(cols.shape), dt=ti.i32)
        self.rim_origin = ti.Vector(list(spill.rim_origin) if spill.rim_spill
                                    else [0.0] * (self.dim - 1), dt=ti.f64)
        self.other_axes = [d for d in range(self.dim) if d != max(spill.axis, 0)]
        # the bounds positions meet, in f64 as positions are (fields.py)
        self.dom_lo = ti.Vector(list(np.asarray(res.domain_lower) - 0.5 * res.dx), dt=ti.f64)
        self.dom_hi = ti.Vector(list(np.asarray(res.domain_upper) + 0.5 * res.dx), dt=ti.f64)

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
            # over the rim: higher than the pouring opening, and beside it
            if gone == 0 and self.spill_sign * x[self.spill_axis] > self.rim_level:
                c = ti.Vector.zero(ti.i32, self.dim - 1)
                beside = 0
                for a in ti.static(range(self.dim - 1)):
                    c[a] = ti.cast(ti.floor((x[self.other_axes[a]] - self.rim_origin[a])
                                            / self.dx), ti.i32)
                    if c[a] < 0 or c[a] >= self.rim_shape[a]:
                        beside = 1
                if beside == 0:
                    beside = 1 - self.rim_columns[c]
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
