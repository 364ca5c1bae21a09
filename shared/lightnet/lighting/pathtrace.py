"""`pathtrace`: unbiased reference for the light reflected at each request point.

Next-event estimation at every diffuse vertex; BSDF-sampled continuation counts emitters only after
a specular bounce (NEE cannot reach lights through glass or mirrors), so each light path is counted
exactly once. Russian roulette after ``rr_depth`` bounces.
"""

from __future__ import annotations

import numpy as np

from ..sampling.rng import uniforms
from ..sampling.warp import cosine_hemisphere, dot, to_world
from ..scene.bsdf import scatter_specular
from ..scene.materials import DIFFUSE
from .bundle import RequestBundle
from .facade import LightOp, Param
from .light_sampling import direct_irradiance
from .registry import register

_HARD_MAX_DEPTH = 256  # guarantees termination whatever the roulette draws


def _int_at_least(lo):
    return lambda v: None if v >= lo else f"must be >= {lo}"


@register("pathtrace")
class PathTrace(LightOp):
    """Path-traced reflected radiance (no emission at the request point itself; the renderer adds that)."""

    PARAMS = {
        "max_depth": Param(int, -1, "bounces after the request point; -1 = unbounded (roulette)", _int_at_least(-1)),
        "rr_depth": Param(int, 5, "bounce from which Russian roulette starts", _int_at_least(0)),
        "max_diffuse_bounces": Param(int, -1, "diffuse vertices with NEE; 1 = emitted + direct + caustics",
                                     _int_at_least(-1)),
        "light_samples": Param(int, 1, "shadow rays per diffuse vertex", _int_at_least(1)),
    }

    def compute(self, requests: RequestBundle) -> np.ndarray:
        sc = self.scene
        mats = sc.materials
        max_depth = self.params["max_depth"]
        max_depth = _HARD_MAX_DEPTH if max_depth < 0 else min(max_depth, _HARD_MAX_DEPTH)
        rr_depth = self.params["rr_depth"]
        max_diff = self.params["max_diffuse_bounces"]
        ls = self.params["light_samples"]
        n = len(requests)
        out = np.zeros((n, 3))
        # Live path state, compacted every bounce so work shrinks with the surviving paths.
        row = np.arange(n)
        p, nrm, wo = requests.position, requests.normal, requests.wo
        mat = requests.material
        sid = requests.sample_id
        beta = np.ones((n, 3))
        diffuse_done = np.zeros(n, dtype=np.int32)
        for bounce in range(max_depth + 1):
            if not len(row):
                break
            dim = bounce * (3 * ls + 4)
            kind = mats.kind[mat]
            alb = mats.albedo[mat]
            is_diff = kind == DIFFUSE
            u = uniforms(self.key, sid, dim + 3 * ls, 4)
            # Next-event estimation at diffuse vertices that may still scatter diffusely.
            nee = is_diff & ((max_diff < 0) | (diffuse_done < max_diff))
            if nee.any():
                i = np.nonzero(nee)[0]
                e = direct_irradiance(sc, p[i], nrm[i], self.key, sid[i], dim, ls)
                np.add.at(out, row[i], beta[i] * alb[i] / np.pi * e)
            diffuse_done = diffuse_done + is_diff
            # Past the diffuse budget a path may only continue through specular chains.
            alive = ~is_diff | nee
            if bounce == max_depth:
                break
            # Sample the next direction.
            new_d = np.empty((len(row), 3))
            if is_diff.any():
                i = np.nonzero(is_diff)[0]
                new_d[i] = to_world(cosine_hemisphere(u[i, 0], u[i, 1]), nrm[i])
                beta[i] *= alb[i]
            spec = ~is_diff
            if spec.any():
                i = np.nonzero(spec)[0]
                d_in = -wo[i]
                new_d[i], w = scatter_specular(kind[i], alb[i], mats.ior[mat[i]], d_in, nrm[i], u[i, 2])
                beta[i] *= w
            if bounce >= rr_depth:
                q = np.minimum(beta.max(axis=1), 0.95)
                survive = u[:, 3] < q
                beta = beta / np.where(q > 0, q, 1.0)[:, None]
                alive &= survive
            alive &= beta.max(axis=1) > 0
            keep = np.nonzero(alive)[0]
            row, p, nrm, new_d, beta = row[keep], p[keep], nrm[keep], new_d[keep], beta[keep]
            sid, diffuse_done, spec = sid[keep], diffuse_done[keep], spec[keep]
            if not len(row):
                break
            o = sc.offset(p, nrm, new_d)
            h = sc.tracer.intersect(o, new_d)
            wo_new = -new_d
            # Emitters reached by BSDF sampling count only after specular bounces (NEE did the rest).
            em = sc.emitted(h.shape, h.ng, wo_new)
            if spec.any():
                np.add.at(out, row[spec], beta[spec] * em[spec])
            # Continue from hits; one-sided diffuse surfaces seen from behind are black.
            hm = h.material
            ok = h.hit.copy()
            front = dot(h.ng, wo_new) > 0
            kind_h = np.where(ok, mats.kind[np.maximum(hm, 0)], -1)
            two = np.where(ok, mats.twosided[np.maximum(hm, 0)], False)
            ok &= front | two | (kind_h != DIFFUSE)
            keep = np.nonzero(ok)[0]
            row, beta, sid, diffuse_done = row[keep], beta[keep], sid[keep], diffuse_done[keep]
            p, wo, mat = h.position[keep], wo_new[keep], hm[keep]
            ng = h.ng[keep]
            kk = kind_h[keep]
            # Diffuse vertices use the normal on the side the path arrived from; specular keep the front normal.
            flip = (dot(ng, wo) < 0) & (kk == DIFFUSE)
            nrm = np.where(flip[:, None], -ng, ng)
        return out
