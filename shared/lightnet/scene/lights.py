"""Emitters: area lights (triangles and spheres, sampled by area) and point lights."""

from __future__ import annotations

import numpy as np

from ..sampling.warp import uniform_sphere


class AreaLights:
    """All emitting primitives in one table, chosen with probability proportional to power.

    Entries are triangles or analytic spheres; each has an area, a radiance and a shape id.
    Sampling is by area on the chosen primitive (pdf converted to solid angle by the caller).
    """

    def __init__(self, tri: np.ndarray, tri_radiance: np.ndarray, tri_normal: np.ndarray, tri_area: np.ndarray,
                 sph_center: np.ndarray, sph_radius: np.ndarray, sph_radiance: np.ndarray):
        self.tri = tri.reshape(-1, 3, 3)
        self.tri_normal = tri_normal.reshape(-1, 3)
        self.sph_center = sph_center.reshape(-1, 3)
        self.sph_radius = sph_radius.reshape(-1)
        self.area = np.concatenate([tri_area, 4 * np.pi * self.sph_radius ** 2])
        self.radiance = np.concatenate([tri_radiance.reshape(-1, 3), sph_radiance.reshape(-1, 3)])
        self.n_tri = len(self.tri)
        power = self.area * self.radiance.mean(axis=1)
        self.total_power = float(power.sum()) * np.pi  # flux of one-sided Lambertian emitters
        self.count = len(self.area)
        self.pmf = power / power.sum() if self.count else np.zeros(0)
        self.cdf = np.cumsum(self.pmf)
        if self.count:
            self.cdf[-1] = 1.0
        # Edge form of the triangles for the jitted sampler.
        self.tri_p0 = np.ascontiguousarray(self.tri[:, 0])
        self.tri_e1 = np.ascontiguousarray(self.tri[:, 1] - self.tri[:, 0])
        self.tri_e2 = np.ascontiguousarray(self.tri[:, 2] - self.tri[:, 0])

    def kernel_args(self) -> tuple:
        """The tables, in the order ``nee_kernels.sample_emitter`` takes them after the three uniforms."""
        return (self.cdf, self.pmf, self.area, self.n_tri, self.tri_p0, self.tri_e1, self.tri_e2,
                self.tri_normal, self.sph_center, self.sph_radius)

    def sample(self, u_select: np.ndarray, u1: np.ndarray, u2: np.ndarray):
        """Points on emitters: (position, unit normal, radiance, pdf per unit area incl. selection)."""
        k = np.minimum(np.searchsorted(self.cdf, u_select, side="right"), self.count - 1)
        n = len(k)
        pos = np.empty((n, 3))
        nrm = np.empty((n, 3))
        is_tri = k < self.n_tri
        if is_tri.any():
            kt = k[is_tri]
            su = np.sqrt(u1[is_tri])
            b0, b1 = 1 - su, u2[is_tri] * su
            t = self.tri[kt]
            pos[is_tri] = t[:, 0] * b0[:, None] + t[:, 1] * b1[:, None] + t[:, 2] * (1 - b0 - b1)[:, None]
            nrm[is_tri] = self.tri_normal[kt]
        if (~is_tri).any():
            ks = k[~is_tri] - self.n_tri
            d = uniform_sphere(u1[~is_tri], u2[~is_tri])
            nrm[~is_tri] = d
            pos[~is_tri] = self.sph_center[ks] + d * self.sph_radius[ks][:, None]
        pdf_area = self.pmf[k] / self.area[k]
        return pos, nrm, self.radiance[k], pdf_area


class PointLights:
    def __init__(self, position: np.ndarray, intensity: np.ndarray):
        self.position = position.reshape(-1, 3)
        self.intensity = intensity.reshape(-1, 3)
        self.count = len(self.position)
        self.total_power = float((4 * np.pi * self.intensity.mean(axis=1)).sum())
