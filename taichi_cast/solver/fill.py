"""The fill: melt particles inside the cavity's lattice cells (the fill fraction), when each
cavity cell first held melt (fill-time maps), and when the cavity counts as full: filled to
process.fill_threshold, or the melt standing over most of the pouring opening (the cup is
full; what is still empty then is trapped, and pouring on spills).

Only a cup can be full: the opening's cells in the inlet's own stream (setup/layout.py) do not
count, so an inlet that covers the whole opening (a part poured straight into its top) never
stops as "cup full", and a narrow stream into a wide opening needs the melt to stand around it
(issue 16: a real part stopped after 2.4 ms, 0.1 % full). Where the stream covers the whole
opening, the mould is full when the melt has backed up into the stream: in most of the stream's
opening cells its pressure exceeds twice the stream's stagnation pressure, rho v^2 (the inlet
then drives a piston into a full mould, which would only compress the melt)."""

from dataclasses import dataclass, field

import taichi as ti

from ..kinds import FLUID, FROZEN

OPENING_FULL = 0.6     # melt over this share of the opening's cells: the pouring cup is full
BACKED_UP = 2.0        # x the stream's stagnation pressure rho v^2 / 2: the melt has backed up


@dataclass
class FillState:
    fraction: float = 0.0
    time: float | None = None        # when the cavity counted as full
    reason: str | None = None        # "fill threshold", "cup full" or "backed up to the inlet"
    history: list = field(default_factory=list)   # [t, fraction] per frame


@ti.data_oriented
class Fill:
    def __init__(self, fields, layout, res):
        self.f = fields
        self.dim = fields.dim
        self.dx = float(res.dx)
        self.threshold = res.fill_threshold
        self.cells = max(int(layout.cavity_mask.sum()), 1)
        self.opening_cells = int((layout.cavity_code == 2).sum())      # the cup's
        self.stream_cells = int((layout.cavity_code == 3).sum())       # the inlet stream's
        self.inlet_speed_nominal = float(layout.inlet.speed) if layout.inlet is not None else 0.0
        # a die-casting plunger drives the melt into a closed die whatever the pressure ahead
        # (its slow phase stands the biscuit full at far more than rho v^2): only the fill
        # threshold ends a shot (`taichi-cast case --process die` stopped at 4.7 % otherwise)
        self.shot = layout.inlet is not None and layout.inlet.shot is not None
        rho_in = float(res.materials.rho0[layout.inlet_material]) if layout.inlet else 0.0
        self.p_backed_up = BACKED_UP * 0.5 * rho_in * self.inlet_speed_nominal ** 2
        self.lattice_origin = ti.Vector(list(res.domain_lower), dt=ti.f64)
        self.state = FillState()

    def basin_share(self) -> float:
        """The share of the opening's cells with melt standing in them (of the stream's cells
        the melt has backed up into, where the stream covers the whole opening): the pourer's
        signal (pour.py), as of the last update."""
        if self.opening_cells > 0:
            return int(self.f.fill.opening_count[None]) / self.opening_cells
        if self.stream_cells > 0 and not self.shot:
            return int(self.f.fill.stream_count[None]) / self.stream_cells
        return 0.0

    def mark_full(self, t: float, reason: str):
        """The pourer ended the pour with the basin standing full: the cavity counts as full
        (what is still empty is trapped)."""
        if self.state.time is None:
            self.state.time = t
            self.state.reason = reason

    def update(self, n: int, t: float, poured: bool, regulated: bool = False) -> float:
        """Fill fraction now (melt particles in cavity cells / cavity cells) and arrival times;
        poured: some melt has come through the inlet (a cup cannot be full before); regulated:
        a pourer keeps the basin full (pour.py), so a brimming basin only throttles it."""
        self.track(n, t)
        st = self.state
        st.fraction = int(self.f.fill.count[None]) / self.cells
        cup_full = (self.opening_cells > 0 and
                    int(self.f.fill.opening_count[None]) >= OPENING_FULL * self.opening_cells)
        backed_up = (not self.shot and self.opening_cells == 0 and self.stream_cells > 0 and
                     int(self.f.fill.stream_count[None]) >= OPENING_FULL * self.stream_cells)
        if st.time is None and (st.fraction >= self.threshold or
                                ((cup_full or backed_up) and poured and not regulated)):
            st.time = t
            st.reason = ("fill threshold" if st.fraction >= self.threshold else
                         "cup full" if cup_full else "backed up to the inlet")
        return st.fraction

    @ti.kernel
    def track(self, n: ti.i32, t: ti.f32):
        """Melt particles inside the cavity (the fill fraction), and the first time each cavity
        cell held melt."""
        self.f.fill.count[None] = 0
        self.f.fill.opening_count[None] = 0
        self.f.fill.stream_count[None] = 0
        for c in ti.grouped(self.f.opening_hit):
            self.f.opening_hit[c] = 0
        # melt standing in the opening: slower than the pour speed (the falling stream is faster)
        standing2 = self.inlet_speed_nominal * self.inlet_speed_nominal
        for i in range(n):
            kind = self.f.props.kind[i]
            if kind == FLUID or kind == FROZEN:
                c = ti.cast(ti.floor((self.f.state.x[i] - self.lattice_origin) / self.dx), ti.i32)
                inside = 1
                for d in ti.static(range(self.dim)):
                    if c[d] < 0 or c[d] >= self.f.cavity_field.shape[d]:
                        inside = 0
                if inside:
                    if self.f.cavity_field[c] != 0:
                        ti.atomic_add(self.f.fill.count[None], 1)
                        code = self.f.cavity_field[c]
                        speed2 = self.f.state.v[i].norm_sqr()
                        if code == 2 and speed2 < standing2:
                            if ti.atomic_max(self.f.opening_hit[c], 1) == 0:
                                ti.atomic_add(self.f.fill.opening_count[None], 1)
                        if code == 3 and self.f.work.p[i] > self.p_backed_up:
                            if ti.atomic_max(self.f.opening_hit[c], 1) == 0:
                                ti.atomic_add(self.f.fill.stream_count[None], 1)
                        if self.f.arrival[c] < 0.0:
                            self.f.arrival[c] = t
