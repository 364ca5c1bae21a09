"""Emitters: area lights (triangles and spheres, sampled by area, with the one jitted sampler that
photon emission and next-event estimation share) and point lights."""

from __future__ import annotations

import math

import numpy as np

from ..sampling.jit import jit, jit_inline, sphere_dir


class AreaLights:
    """All emitting primitives in one table, chosen with probability proportional to power.

    Entries are triangles or analytic spheres; each has an area, a radiance and a shape id.
    Sampling is by area on the chosen primitive (pdf converted to solid angle by the caller).
    """

    def __init__(self, tri: np.ndarray, tri_radiance: np.ndarray, tri_normal: np.ndarray, tri_area: np.ndarray,
                 sph_center: np.ndarray, sph_radius: np.ndarray, sph_radiance: np.ndarray):
        tri = tri.reshape(-1, 3, 3)
        self.tri_normal = tri_normal.reshape(-1, 3)
        self.sph_center = sph_center.reshape(-1, 3)
        self.sph_radius = sph_radius.reshape(-1)
        self.area = np.concatenate([tri_area, 4 * np.pi * self.sph_radius ** 2])
        self.radiance = np.concatenate([tri_radiance.reshape(-1, 3), sph_radiance.reshape(-1, 3)])
        self.n_tri = len(tri)
        power = self.area * self.radiance.mean(axis=1)
        self.total_power = float(power.sum()) * np.pi  # flux of one-sided Lambertian emitters
        self.count = len(self.area)
        self.pmf = power / power.sum() if self.count else np.zeros(0)
        self.cdf = np.cumsum(self.pmf)
        if self.count:
            self.cdf[-1] = 1.0
        # Edge form of the triangles for the jitted sampler.
        self.tri_p0 = np.ascontiguousarray(tri[:, 0])
        self.tri_e1 = np.ascontiguousarray(tri[:, 1] - tri[:, 0])
        self.tri_e2 = np.ascontiguousarray(tri[:, 2] - tri[:, 0])

    def kernel_args(self) -> tuple:
        """The tables, in the order ``sample_emitter`` takes them after the three uniforms."""
        return (self.cdf, self.pmf, self.area, self.n_tri, self.tri_p0, self.tri_e1, self.tri_e2,
                self.tri_normal, self.sph_center, self.sph_radius)

    def sample(self, u_select: np.ndarray, u1: np.ndarray, u2: np.ndarray):
        """Points on emitters: (position, unit normal, radiance, pdf per unit area incl. selection),
        drawn by ``sample_emitter``, the sampler next-event estimation inlines."""
        n = len(u_select)
        k, pos, nrm, pdf_area = np.empty(n, np.int64), np.empty((n, 3)), np.empty((n, 3)), np.empty(n)
        _sample_points(*(np.ascontiguousarray(u, dtype=np.float64) for u in (u_select, u1, u2)),
                       *self.kernel_args(), k, pos, nrm, pdf_area)
        return pos, nrm, self.radiance[k], pdf_area


@jit_inline
def _sphere_point(k, u1, u2, s_c, s_r):
    nx, ny, nz = sphere_dir(u1, u2)
    return s_c[k, 0] + nx * s_r[k], s_c[k, 1] + ny * s_r[k], s_c[k, 2] + nz * s_r[k], nx, ny, nz


@jit_inline
def sample_emitter(u0, u1, u2, cdf, pmf, area, n_tri, t_p0, t_e1, t_e2, t_n, s_c, s_r):
    """One point on the emitters: index, position, unit normal and pdf per unit area (selection included).

    The sphere case lives in its own function: written inline, it made numba's code for the common
    triangle case 20x slower (measured: 100 ns against 5 ns per call).
    """
    # Binary search by hand (numba's np.searchsorted is slow per scalar call).
    lo, hi = 0, len(cdf) - 1
    while lo < hi:
        mid = (lo + hi) >> 1
        if cdf[mid] <= u0:
            lo = mid + 1
        else:
            hi = mid
    k = lo
    if k >= n_tri:
        px, py, pz, nx, ny, nz = _sphere_point(k - n_tri, u1, u2, s_c, s_r)
        return k, px, py, pz, nx, ny, nz, pmf[k] / area[k]
    su = math.sqrt(u1)
    b1 = u2 * su
    b2 = 1.0 - (1.0 - su) - b1
    px = t_p0[k, 0] + t_e1[k, 0] * b1 + t_e2[k, 0] * b2
    py = t_p0[k, 1] + t_e1[k, 1] * b1 + t_e2[k, 1] * b2
    pz = t_p0[k, 2] + t_e1[k, 2] * b1 + t_e2[k, 2] * b2
    return k, px, py, pz, t_n[k, 0], t_n[k, 1], t_n[k, 2], pmf[k] / area[k]



@jit
def _sample_points(u0, u1, u2, cdf, pmf, area, n_tri, t_p0, t_e1, t_e2, t_n, s_c, s_r, k, pos, nrm, pdf_area):
    for i in range(u0.shape[0]):
        k[i], pos[i, 0], pos[i, 1], pos[i, 2], nrm[i, 0], nrm[i, 1], nrm[i, 2], pdf_area[i] = sample_emitter(
            u0[i], u1[i], u2[i], cdf, pmf, area, n_tri, t_p0, t_e1, t_e2, t_n, s_c, s_r)


class PointLights:
    def __init__(self, position: np.ndarray, intensity: np.ndarray):
        self.position = position.reshape(-1, 3)
        self.intensity = intensity.reshape(-1, 3)
        self.count = len(self.position)
        self.total_power = float((4 * np.pi * self.intensity.mean(axis=1)).sum())
