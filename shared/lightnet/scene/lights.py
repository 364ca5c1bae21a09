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


POINT, SPOT, DIRECTIONAL = 0, 1, 2   # PointLights.kind: the delta lights


class PointLights:
    """The delta lights: point, spot (a point light within a cone, Mitsuba's falloff) and
    directional (irradiance E from one direction). Each adds one exact shadow ray per shading point
    (lighting/light_sampling.py); photon emission: photons/tracing.py.

    ``kind``/``direction``/``cutoff``/``beam`` may be left out: all point lights, as before.
    ``bounds``: the scene's bounding sphere (centre, radius), where directional light enters.
    """

    def __init__(self, position: np.ndarray, intensity: np.ndarray, kind: np.ndarray | None = None,
                 direction: np.ndarray | None = None, cutoff: np.ndarray | None = None,
                 beam: np.ndarray | None = None, bounds: tuple[np.ndarray, float] | None = None):
        self.position = position.reshape(-1, 3)
        self.intensity = intensity.reshape(-1, 3)
        self.count = len(self.position)
        n = self.count
        self.kind = np.zeros(n, np.int64) if kind is None else np.asarray(kind, np.int64).reshape(-1)
        self.direction = np.zeros((n, 3)) if direction is None else np.asarray(direction, float).reshape(-1, 3)
        self.cutoff = np.zeros(n) if cutoff is None else np.asarray(cutoff, float).reshape(-1)
        self.beam = np.zeros(n) if beam is None else np.asarray(beam, float).reshape(-1)
        self.cos_cutoff = np.cos(self.cutoff)
        self.cos_beam = np.cos(self.beam)
        self.center, self.radius = (np.zeros(3), 1.0) if bounds is None else (np.asarray(bounds[0], float),
                                                                                float(bounds[1]))
        # Emitted flux over 4 pi per light: 1 for a point; a spot's falloff integrated over its cone
        # (2 pi [1 - (sin c - sin b) / (c - b)], the linear-in-angle ramp integrated in closed form);
        # a directional light's E pi r^2 through the disc covering the bounding sphere.
        share = np.ones(n)
        for j in range(n):  # over lights, never over points
            c, b = self.cutoff[j], self.beam[j]
            if self.kind[j] == SPOT:
                solid = (2 * np.pi * (1 - np.cos(c)) if c - b < 1e-9
                         else 2 * np.pi * (1 - (np.sin(c) - np.sin(b)) / (c - b)))
                share[j] = solid / (4 * np.pi)
            elif self.kind[j] == DIRECTIONAL:
                share[j] = self.radius ** 2 / 4
        self.share = share
        self.has_delta_kinds = bool((self.kind != POINT).any())
        self.total_power = float((4 * np.pi * self.intensity.mean(axis=1) * (share if self.has_delta_kinds else 1.0)).sum())

    def falloff(self, j: int, w_out: np.ndarray) -> np.ndarray:
        """Light j's emitted intensity factor along unit directions ``w_out`` (from the light):
        1 for points; a spot: 1 within the beam, (cutoff - angle) / (cutoff - beam) to the cutoff,
        0 beyond (Mitsuba 3's spot)."""
        if self.kind[j] != SPOT:
            return np.ones(len(w_out))
        cos_t = np.clip(w_out @ self.direction[j], -1.0, 1.0)
        c, b = self.cutoff[j], self.beam[j]
        ramp = (c - np.arccos(cos_t)) / (c - b) if c > b else np.ones_like(cos_t)
        return np.where(cos_t > self.cos_cutoff[j], np.where(cos_t >= self.cos_beam[j], 1.0, ramp), 0.0)
