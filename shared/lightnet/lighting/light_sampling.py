"""Next-event estimation: irradiance from emitters by shadow rays, shared by `direct` and `pathtrace`."""

from __future__ import annotations

import numpy as np

from ..sampling.rng import uniforms
from ..sampling.warp import dot


def direct_irradiance(scene, p: np.ndarray, n: np.ndarray, key: np.uint64, index: np.ndarray,
                      first_dim: int, samples: int) -> np.ndarray:
    """Irradiance E at points p (normal n) from all emitters, shadowed: (len(p), 3).

    Area lights: ``samples`` shadow rays per point, emitter chosen by power and point by area
    (area sampling, pdf turned into solid angle by dist^2 / cos_light). Point lights: one exact
    shadow ray each, I cos / r^2.
    """
    m = len(p)
    e = np.zeros((m, 3))
    if m == 0:
        return e
    al = scene.area_lights
    if al.count and samples > 0:
        u = uniforms(key, index, first_dim, 3 * samples).reshape(m * samples, 3)
        pr = np.repeat(p, samples, axis=0)
        nr = np.repeat(n, samples, axis=0)
        lp, ln, le, pdf_a = al.sample(u[:, 0], u[:, 1], u[:, 2])
        d = lp - pr
        dist2 = dot(d, d)
        dist = np.sqrt(dist2)
        w = d / dist[:, None]
        cos_s = dot(nr, w)
        cos_l = -dot(ln, w)
        ok = (cos_s > 0) & (cos_l > 0) & (dist2 > 0)
        idx = np.nonzero(ok)[0]
        contrib = np.zeros((m * samples, 3))
        if len(idx):
            o = scene.offset(pr[idx], nr[idx], w[idx])
            # Aim at a point lifted off the emitter toward the receiver, so the emitter's own
            # surface can never occlude the ray whatever the angle.
            target = scene.offset(lp[idx], ln[idx], -w[idx])
            sd = target - o
            tmax = np.linalg.norm(sd, axis=1)
            vis = ~scene.tracer.occluded(o, sd / tmax[:, None], tmax * (1 - 1e-6))
            g = cos_s[idx] * cos_l[idx] / (dist2[idx] * pdf_a[idx])
            contrib[idx] = le[idx] * (g * vis)[:, None]
        e += contrib.reshape(m, samples, 3).mean(axis=1)
    pl = scene.point_lights
    for k in range(pl.count):  # loops over lights, never over points
        d = pl.position[k] - p
        dist2 = dot(d, d)
        w = d / np.sqrt(dist2)[:, None]
        cos_s = dot(n, w)
        idx = np.nonzero(cos_s > 0)[0]
        if not len(idx):
            continue
        o = scene.offset(p[idx], n[idx], w[idx])
        tmax = np.linalg.norm(pl.position[k] - o, axis=1) * (1 - 1e-4)
        vis = ~scene.tracer.occluded(o, w[idx], tmax)
        e[idx] += pl.intensity[k] * (cos_s[idx] * vis / dist2[idx])[:, None]
    return e
