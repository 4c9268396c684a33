"""The melt's surface tension (issue 31; docs/model.md "Surface tension"): the Laplace pressure
sigma kappa of the free surface, applied through the pressure term's own pair operator, computed
inside the flow's fused rates pass (flow.py calls `sums` for each pair and `force` once per
particle, one pass a step). The unit normals, curvatures and Laplace pressures it takes from the
neighbours are the previous step's, kept in the state struct (the pass writes the new ones to
the work struct; flow.py's integrate moves them over).
"""

import taichi as ti

from ..kinds import FLUID, WALL
from ..sph_kernel import w_cubic

# |grad c| h above which melt is the free surface's top row, where the curvature is measured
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

    @staticmethod
    def pair_members(vec):
        """What the rates pass carries per particle for it: the melt's colour gradient, i's last
        unit normal, the curvature's sums over the neighbours on the free surface's top row,
        the kernel sums that carry the Laplace pressure inwards, and the two sums of the
        pressure operator over the melt."""
        return dict(st_n=vec, st_nhat=vec, st_div=ti.f32, st_wsum=ti.f32, st_ksum=ti.f32,
                    st_lsum=ti.f32, st_msum=ti.f32, st_grad=vec, st_grad_rho2=vec)

    @ti.func
    def sums(self, kind_j, j, r, h, grad, mj, rho_j, acc: ti.template()):
        """The pair sums (docs/model.md 'Surface tension'), over the melt only: the walls are
        not in them, so melt meets a wall as a free surface that does not wet it (a contact
        angle of 180 degrees).
        - the colour gradient n_i = -sum_j V grad_i W_ij (outward);
        - from the unit normals n^ and curvatures the last pass left on the top row: the
          divergence sum_j V (n^_j - n^_i) . grad_i W_ij and the kernel sum sum_j V W_ij over
          the row (Morris 2000, Int. J. Numer. Meth. Fluids 33:333, eq. 18), and the row's
          curvatures weighted by W;
        - the neighbours' last Laplace pressures weighted by W;
        - sum_j m_j grad_i W_ij and sum_j m_j / rho_j^2 grad_i W_ij, the pressure term's
          (eq. 17) two sums for a pressure that is the same on both sides of each pair."""
        if kind_j != WALL:
            acc.st_n -= self.particle_volume * grad
            acc.st_grad += mj * grad
            acc.st_grad_rho2 += (mj / (rho_j * rho_j)) * grad
        if kind_j == FLUID:
            nhat_j = self.f.state.normal[j]
            w = w_cubic(r, h, self.dim)
            acc.st_msum += w
            acc.st_lsum += w * self.f.state.laplace[j]
            if nhat_j.norm_sqr() > 0.0:
                acc.st_wsum += self.particle_volume * w
                acc.st_ksum += self.particle_volume * w * self.f.state.curvature[j]
                if acc.st_nhat.norm_sqr() > 0.0:
                    acc.st_div += self.particle_volume * (nhat_j - acc.st_nhat).dot(grad)

    @ti.func
    def force(self, i, m, acc: ti.template()):
        """The Laplace pressure's force on melt particle i: the pressure term of eq. (17) with
        p_i and p_j lowered by i's Laplace pressure Pi_i = sigma kappa,
            a_i = Pi_i sum_j m_j (1 / rho_i^2 + 1 / rho_j^2) grad_i W_ij,
        which vanishes where i has its full set of neighbours and pulls the free surface in
        where it has not, by as much as the surface's own pressure pushes it out: melt at
        rest inside a surface of uniform curvature stands at p = sigma kappa whatever the
        kernel sum's shortfall at its surface. For a uniform Pi the pairs cancel, so a droplet
        cannot push itself along (the continuum surface force of Brackbill, Kothe & Zemach
        1992 on the top row, tried first, gave 0.83-0.90 of the jump in 3D and grew at the
        melt's own viscosity). kappa, on the top row (|n| h above SURFACE_FORCE_GRADIENT):
        - the divergence of the unit normals over the row, Shepard-normalised by the row's
          kernel sum (Morris 2000), then averaged over the row with the kernel (the
          neighbours' from the last pass): a single particle's scatters by +-30 %;
        - moved to the surface, which lies half a spacing outside the row's centres:
          kappa / (1 + kappa dx / (2 (d - 1))), each of the d - 1 principal curvatures of a
          sphere 1 / r -> 1 / (r + dx / 2) (at most doubled where a concave corner is sharper
          than a spacing).
        Below the row, Pi is the kernel average of the melt neighbours' last values, so the
        rows under the surface (which also see it through their kernel sums) take the row's.
        Writes i's unit normal, curvature (zero off the row) and Pi for the next pass."""
        n = acc.st_n
        size = n.norm()
        h = self.f.work.h[i]
        nhat = ti.Vector.zero(ti.f32, self.dim)
        curvature = 0.0
        laplace = 0.0
        if acc.st_msum > 0.0:
            laplace = acc.st_lsum / acc.st_msum
        if size * h > SURFACE_FORCE_GRADIENT:
            nhat = n / size
            if acc.st_wsum > 0.0:
                w0 = self.particle_volume * w_cubic(0.0, h, self.dim)
                wsum = acc.st_wsum + w0
                curvature = acc.st_div / wsum                        # Morris (2000)
                kappa = (acc.st_ksum + w0 * curvature) / wsum        # averaged over the row
                kappa = kappa / ti.max(1.0 + self.dx * kappa / (2.0 * (self.dim - 1)), 0.5)
                laplace = self.f.mat.sigma[m] * kappa
        self.f.work.surface_normal[i] = nhat
        self.f.work.surface_curvature[i] = curvature
        self.f.work.surface_laplace[i] = laplace
        return self.f.state.laplace[i] * (acc.st_grad / (acc.rho * acc.rho) + acc.st_grad_rho2)
