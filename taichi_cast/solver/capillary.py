"""The melt's surface tension (issue 31; docs/model.md "Surface tension"): a continuum surface
force on the free surface's top row, computed inside the flow's fused rates pass (flow.py calls
`sums` for each pair and `force` once per particle, one pass a step). The unit normals and
curvatures it takes from the neighbours are the previous step's, kept in the state struct (the
pass writes the new ones to the work struct; flow.py's integrate moves them over).

Wetting: where the mould material has a contact angle, the walls count as melt in the colour
gradient (so melt against a wall is no free surface) and a contact line force pulls the line
where the free surface meets a wall towards that angle; without one the walls are left out of
the colour (melt meets them as a surface that does not wet them).
"""

import math

import taichi as ti

from ..kinds import FLUID, WALL
from ..sph_kernel import w_cubic

# |grad c| h above which melt is the free surface's top row, which carries the surface force
# (0.59 on a flat face; the row below 0.06-0.07, a disordered interior below 0.03): on ring-packed
# 2D droplets of 8-16 spacings the top row's curvature then comes out within 3 % of the row's own,
# with 0.05 dx of jitter within 7 %; at 0.1 the jittered interior enters (+24 to +76 %;
# benchmarks/csf_droplet_curvature.py --rings)
SURFACE_FORCE_GRADIENT = 0.2


@ti.data_oriented
class SurfaceTension:
    def __init__(self, fields, res):
        self.f = fields
        self.dim = fields.dim
        self.dx = float(res.dx)
        self.particle_volume = float(res.particle_volume)
        self.surface_delta = 1.0 / float(res.surface_kappa)
        self.contact_line = res.contact_angle is not None
        self.cos_contact = math.cos(math.radians(res.contact_angle or 180.0))
        # the line's delta function: the free surface's and the wall's colour gradients, each
        # of which integrates across its flat face to the free-surface factor
        self.line_delta = self.surface_delta ** 2

    @staticmethod
    def pair_members(vec):
        """What the rates pass carries per particle for it: the melt's colour gradient, i's last
        unit normal, the curvature's sums over the neighbours on the free surface's top row,
        and their normals' sum, and the walls' colour gradient (for the contact line)."""
        return dict(st_n=vec, st_nhat=vec, st_div=ti.f32, st_wsum=ti.f32, st_ksum=ti.f32,
                    st_nsum=vec, st_wall=vec)

    @ti.func
    def sums(self, kind_j, j, r, h, grad, acc: ti.template()):
        """The continuum surface force's pair sums (docs/model.md 'Surface tension'), from the
        unit normals n^ and curvatures the last pass left on the free surface's top row:
        the colour gradient n_i = -sum_j V grad_i W_ij over the melt (outward; without a contact
        angle the walls are not in it: melt meets them as a surface that does not wet them),
        the walls' sum_j grad_i W_ij, the divergence sum_j V (n^_j - n^_i) . grad_i W_ij and the
        kernel sum sum_j V W_ij over the top row (Morris 2000, Int. J. Numer. Meth. Fluids
        33:333, eq. 18), the row's curvatures weighted by W, and the sum of W n^_j."""
        if kind_j != WALL:
            acc.st_n -= self.particle_volume * grad
        elif ti.static(self.contact_line):
            acc.st_wall += grad
        if kind_j == FLUID:
            nhat_j = self.f.state.normal[j]
            w = w_cubic(r, h, self.dim)
            acc.st_nsum += w * nhat_j
            if nhat_j.norm_sqr() > 0.0:
                acc.st_wsum += self.particle_volume * w
                acc.st_ksum += self.particle_volume * w * self.f.state.curvature[j]
                if acc.st_nhat.norm_sqr() > 0.0:
                    acc.st_div += self.particle_volume * (nhat_j - acc.st_nhat).dot(grad)

    @ti.func
    def force(self, i, m, acc: ti.template()):
        """The continuum surface force (Brackbill, Kothe & Zemach 1992, J. Comput. Phys.
        100:335; Morris 2000) on melt of the free surface's top row (|n| h above
        SURFACE_FORCE_GRADIENT): a = -(sigma / rho) kappa (n . m^) m^ / S, with
        - S the colour gradient's measure of a flat lattice face's top row (setup/resolve.py
          free_surface_factor), which makes the delta function's integral across a face 1;
        - kappa the divergence of the unit normals over the top row, Shepard-normalised by the
          row's kernel sum (Morris 2000), then averaged over the row with the kernel (the
          neighbours' from the last pass): a single particle's scatters by +-30 %;
        - moved to the surface, which lies half a spacing outside the row's centres:
          kappa / (1 + kappa dx / (2 (d - 1))), each of the d - 1 principal curvatures of a
          sphere 1 / r -> 1 / (r + dx / 2) (at most doubled where a concave corner is sharper
          than a spacing);
        - m^ the kernel-weighted mean of the row's unit normals: only the force's component
          along the surface's normal acts. The colour gradient of a particle beside a gap in
          the row tilts towards the gap, and its tangential part pushed the particle away from
          it, opening the gap further (a resting droplet's speeds started 4 times higher and
          e-folded in 18 ms instead of 24).
        Writes i's unit normal and curvature (zero off the row) for the next pass."""
        n = acc.st_n
        wall_gradient = self.particle_volume * acc.st_wall
        if ti.static(self.contact_line):
            n -= wall_gradient             # the walls count as melt: the free surface's alone
        size = n.norm()
        h = self.f.work.h[i]
        nhat = ti.Vector.zero(ti.f32, self.dim)
        force = ti.Vector.zero(ti.f32, self.dim)
        curvature = 0.0
        if size * h > SURFACE_FORCE_GRADIENT:
            nhat = n / size
            if acc.st_wsum > 0.0:
                w0 = self.particle_volume * w_cubic(0.0, h, self.dim)
                wsum = acc.st_wsum + w0
                curvature = acc.st_div / wsum                        # Morris (2000)
                kappa = (acc.st_ksum + w0 * curvature) / wsum        # averaged over the row
                kappa = kappa / ti.max(1.0 + self.dx * kappa / (2.0 * (self.dim - 1)), 0.5)
                mean_normal = acc.st_nsum + w_cubic(0.0, h, self.dim) * nhat
                mean_normal = mean_normal / ti.max(mean_normal.norm(), 1e-12)
                force = -(self.f.mat.sigma[m] / acc.rho * kappa * self.surface_delta
                          * n.dot(mean_normal)) * mean_normal
            if ti.static(self.contact_line):
                force += self.contact_line_force(self.f.mat.sigma[m] / acc.rho, h, nhat, size,
                                                 wall_gradient)
        self.f.work.surface_normal[i] = nhat
        self.f.work.surface_curvature[i] = curvature
        return force

    @ti.func
    def contact_line_force(self, sigma_over_rho, h, nhat, size, wall_gradient):
        """The contact line force (Huber et al. 2016, J. Comput. Phys. 310:459):
        f = sigma (cos theta_e - cos theta) t^ delta_line, the unbalanced Young force where the
        free surface meets a wall, on top-row melt within a wall's reach (the walls' colour
        gradient |grad c_w| h above SURFACE_FORCE_GRADIENT, as for the row), with
        - cos theta = n^ . n_w, n^ the free surface's unit normal (size its colour gradient's
          length), n_w the wall's into the melt (-grad c_w / |grad c_w|): the angle the
          surface makes with the wall through the melt;
        - t^ the part of n^ along the wall, normalised: the way the line moves as it spreads;
        - delta_line = |grad c| |grad c_w| / S^2, each colour gradient's integral across its
          flat face being S (setup/resolve.py free_surface_factor).
        Where the angle is larger than theta_e the line is pushed out, where smaller pulled in,
        so delta_line's error scales the force, not the angle it rests at; measured within 15
        degrees at 60-120, short above (case/materials.py CONTACT_ANGLE_MAX)."""
        force = ti.Vector.zero(ti.f32, self.dim)
        wall = wall_gradient.norm()
        if wall * h > SURFACE_FORCE_GRADIENT:
            n_wall = -wall_gradient / wall
            cos_theta = nhat.dot(n_wall)
            along = nhat - cos_theta * n_wall
            along_size = along.norm()
            if along_size > 1e-6:
                force = (sigma_over_rho * (self.cos_contact - cos_theta) * size * wall
                         * self.line_delta / along_size) * along
        return force
