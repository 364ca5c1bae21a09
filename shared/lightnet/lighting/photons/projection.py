"""Projection maps for caustic photons (Jensen, "Realistic Image Synthesis Using Photon Mapping",
ch. 9): shoot only toward the specular objects.

A caustic path L S+ D leaves the light toward a mirror or glass surface, so a photon whose first
hit is diffuse can never be stored in a caustic map. Jensen rasterizes each light's view of the
specular objects' bounds into cells and emits only through the covered cells, the photon power
scaled by the covered fraction. Here the projection is exact and per emission point: every
specular shape is bounded by a sphere, which seen from the point x is a cone of half-angle
asin(r / |c - x|). A photon picks one cone (probability proportional to its solid angle times the
largest emission cosine inside it), a direction uniformly in it, and carries the emitted power
times p(d) / q(d), where p is the light's own direction density (cos / pi for an area light,
1 / (4 pi) for a point light) and q the mixture density of all cones containing d. Directions
outside every cone are never shot; they could only reach a diffuse surface first. So the map is
unbiased and the power per photon is, on average, the light's power times the covered fraction.
Where x lies inside a bound the photon is emitted as without projection.
"""

from __future__ import annotations

import math

import numpy as np

from ...sampling.jit import frame_to_world, jit
from ...scene.materials import DIFFUSE


def specular_bounds(scene) -> tuple[np.ndarray, np.ndarray]:
    """Bounding spheres (centres (J,3), radii (J,)) of the shapes with a mirror or glass material:
    spheres exactly, triangle shapes by the sphere around their bounding box. Radii are padded by
    the scene's ray offset (and a relative 1e-6), so grazing directions are kept."""
    specular = scene.materials.kind != DIFFUSE
    centres, radii = [], []
    if len(scene.sphere_radius):
        s = specular[scene.shape_material[scene.sphere_shape]]
        centres.append(scene.sphere_center[s])
        radii.append(scene.sphere_radius[s])
    if len(scene.triangles):
        tri_spec = specular[scene.shape_material[scene.tri_shape]]
        for shape in np.unique(scene.tri_shape[tri_spec]):   # loops over shapes, not triangles
            pts = scene.triangles[scene.tri_shape == shape].reshape(-1, 3)
            c = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
            centres.append(c[None])
            radii.append(np.array([np.linalg.norm(pts - c, axis=1).max()]))
    if not centres:
        return np.zeros((0, 3)), np.zeros(0)
    c = np.concatenate(centres).reshape(-1, 3)
    r = np.concatenate(radii).astype(np.float64)
    return c, r * (1 + 1e-6) + 2 * scene.eps + 1e-6 * scene.extent


def aim(x: np.ndarray, n: np.ndarray | None, u_choice: np.ndarray, u_phi: np.ndarray,
        bounds: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Directions from points x toward the bounds, and the power factor p(d) / q(d).

    n: emitter normals (area lights: p = max(d . n, 0) / pi) or None (point lights: p = 1/(4 pi)).
    u_choice picks the cone and, rescaled within the cone's share, cos theta; u_phi the azimuth.
    Returns (d (m,3), factor (m,), projected (m,) bool): rows where x lies inside a bound are not
    projected (d is undefined there, factor 1): the caller emits them as without projection.
    Rows where no cone reaches above the emitter's horizon get factor 0.

    One jitted pass over the rows: the same in numpy (tests/helpers/oracles.py, the tests' reference) took
    half of a caustic map's setup time.
    """
    centres, radii = bounds
    m = len(x)
    d = np.zeros((m, 3))
    factor = np.zeros(m)
    projected = np.ones(m, dtype=np.bool_)
    if m and len(radii):
        nn = np.zeros((1, 3)) if n is None else np.ascontiguousarray(n, dtype=np.float64)
        _aim_kernel(np.ascontiguousarray(x, dtype=np.float64), nn, n is not None,
                    np.ascontiguousarray(u_choice, dtype=np.float64), np.ascontiguousarray(u_phi, dtype=np.float64),
                    np.ascontiguousarray(centres, dtype=np.float64), np.ascontiguousarray(radii, dtype=np.float64),
                    d, factor, projected)
    return d, factor, projected


@jit
def _aim_kernel(x, n, has_n, u_choice, u_phi, centres, radii, d, factor, projected):
    J = radii.shape[0]
    w = np.empty(J)
    ax = np.empty((J, 3))
    cos_a = np.empty(J)
    omc = np.empty(J)
    for i in range(x.shape[0]):
        inside = False
        W = 0.0
        for j in range(J):
            vx, vy, vz = centres[j, 0] - x[i, 0], centres[j, 1] - x[i, 1], centres[j, 2] - x[i, 2]
            dist = math.sqrt(vx * vx + vy * vy + vz * vz)
            if dist <= radii[j]:
                inside = True
                break
            ax[j, 0], ax[j, 1], ax[j, 2] = vx / dist, vy / dist, vz / dist
            s = min(radii[j] / dist, 1.0)
            cos_a[j] = math.sqrt(1.0 - s * s)
            omc[j] = s * s / (1.0 + cos_a[j])
            wj = 2.0 * math.pi * omc[j]
            if has_n:
                c = ax[j, 0] * n[i, 0] + ax[j, 1] * n[i, 1] + ax[j, 2] * n[i, 2]
                gap = max(math.acos(min(max(c, -1.0), 1.0)) - math.asin(s), 0.0)
                wj = wj * math.cos(gap) if gap < 0.5 * math.pi else 0.0
            w[j] = wj
            W += wj
        if inside:
            projected[i] = False
            factor[i] = 1.0
            continue
        if W <= 0.0:
            continue
        # Pick the cone; the choice's own random number, rescaled, then gives cos theta.
        t = u_choice[i] * W
        acc = 0.0
        k = J - 1
        for j in range(J):
            if t < acc + w[j]:
                k = j
                break
            acc += w[j]
        if k == J - 1:
            acc = W - w[k]
        u1 = min(max((t - acc) / w[k], 0.0), 1.0) if w[k] > 0.0 else 0.0
        ct = 1.0 - u1 * omc[k]
        st = math.sqrt(max(0.0, 1.0 - ct * ct))
        phi = 2.0 * math.pi * u_phi[i]
        dx, dy, dz = frame_to_world(st * math.cos(phi), st * math.sin(phi), ct, ax[k, 0], ax[k, 1], ax[k, 2])
        d[i, 0], d[i, 1], d[i, 2] = dx, dy, dz
        q = 0.0
        for j in range(J):
            if j == k or ax[j, 0] * dx + ax[j, 1] * dy + ax[j, 2] * dz >= cos_a[j] - 1e-12:
                if w[j] > 0.0:
                    q += w[j] / (2.0 * math.pi * omc[j])
        q /= W
        if has_n:
            p = max(dx * n[i, 0] + dy * n[i, 1] + dz * n[i, 2], 0.0) / math.pi
        else:
            p = 1.0 / (4.0 * math.pi)
        factor[i] = p / q if q > 0.0 else 0.0
