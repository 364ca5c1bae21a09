"""`pathtrace`: unbiased reference for the light reflected at each request point.

Next-event estimation at every diffuse vertex; BSDF-sampled continuation counts emitters only after
a specular bounce (NEE cannot reach lights through glass or mirrors), so each light path is counted
exactly once. Russian roulette after ``rr_depth`` bounces. Per-bounce work runs in jitted kernels
(pathtrace_kernels) between the batched Embree calls.
"""

from __future__ import annotations

import numpy as np

from .bundle import RequestBundle
from .facade import LightOp, Param, in_range
from ..scene.materials import DIFFUSE
from .light_sampling import add_point_lights, shadow_ray_memory
from .nee_kernels import accumulate_visible
from .pathtrace_kernels import classify_hits, compact, scatter
from .registry import register

_HARD_MAX_DEPTH = 256  # guarantees termination whatever the roulette draws


class PathTrace(LightOp):
    """Path-traced reflected radiance (no emission at the request point itself; the renderer adds that)."""

    PARAMS = {
        "max_depth": Param(int, -1, "bounces after the request point (-1: unbounded, roulette ends paths; a hard "
                           f"cap of {_HARD_MAX_DEPTH} guarantees termination)", in_range(-1, _HARD_MAX_DEPTH)),
        "rr_depth": Param(int, 5, "bounce from which roulette starts (survival probability = max throughput, "
                          "at most 0.95)", in_range(0, _HARD_MAX_DEPTH)),
        "max_diffuse_bounces": Param(int, -1, "diffuse vertices with NEE; with 1 the op computes exactly direct + "
                                     "caustic paths (L D, L S+ D), the reference for the caustic photon map",
                                     in_range(-1, _HARD_MAX_DEPTH)),
        "light_samples": Param(int, 1, "shadow rays per diffuse vertex", in_range(1, 1024)),
    }
    # Not wo: scatter reads it only at mirror and glass vertices, and a request is a diffuse point,
    # so the first vertex never does (later vertices get wo from their own hits).
    READS = ("position", "normal", "material", "sample_id")

    def compute(self, requests: RequestBundle) -> np.ndarray:
        scene = self.scene
        mats = scene.materials
        max_depth = self.params["max_depth"]
        max_depth = _HARD_MAX_DEPTH if max_depth < 0 else min(max_depth, _HARD_MAX_DEPTH)
        rr_depth = self.params["rr_depth"]
        max_diff = self.params["max_diffuse_bounces"]
        ls = self.params["light_samples"]
        n = len(requests)
        out = np.zeros((n, 3))
        # Live path state, compacted every bounce so work shrinks with the surviving paths.
        row = np.arange(n, dtype=np.int64)
        p = np.ascontiguousarray(requests.position)
        nrm = np.ascontiguousarray(requests.normal)
        wo = np.zeros((n, 3))   # not read at a diffuse vertex (see READS)
        mat = np.ascontiguousarray(requests.material)
        sid = np.ascontiguousarray(requests.sample_id, dtype=np.uint64)
        beta = np.ones((n, 3))
        diffuse_done = np.zeros(n, dtype=np.int32)
        lights = scene.area_lights.kernel_args() + (scene.area_lights.radiance,)
        for bounce in range(max_depth + 1):
            m = len(row)
            if not m:
                break
            dim = bounce * (3 * ls + 4)
            alive = np.empty(m, dtype=np.bool_)
            spec = np.empty(m, dtype=np.bool_)
            ro, rd = np.empty((m, 3)), np.empty((m, 3))
            # Shadow rays are written in float32, the precision Embree traces them in: no conversions.
            shadow_o, shadow_d = np.empty((m * ls, 3), np.float32), np.empty((m * ls, 3), np.float32)
            shadow_tmax, shadow_rgb = np.empty(m * ls, np.float32), np.empty((m * ls, 3))
            if scene.point_lights.count:
                # Point lights are few and exact: numpy is fine; before scatter, which updates beta.
                i = np.nonzero(mats.kind[mat] == DIFFUSE)[0]
                i = i if max_diff < 0 else i[diffuse_done[i] < max_diff]
                add_point_lights(scene, p[i], nrm[i], beta[i] * mats.albedo[mat[i]] / np.pi, row[i], out)
            scatter(mats.kind, mats.albedo, mats.ior, p, nrm, wo, mat, sid, beta, diffuse_done, self.key,
                    dim, ls, max_diff, bounce >= rr_depth, scene.eps, lights,
                    shadow_o, shadow_d, shadow_tmax, shadow_rgb, ro, rd, alive, spec)
            if lights[0].size:
                accumulate_visible(shadow_rgb, ~scene.tracer.occluded(shadow_o, shadow_d, shadow_tmax), ls, row, out)
            if bounce == max_depth:
                break
            n_alive = int(np.count_nonzero(alive))
            if not n_alive:
                break
            if n_alive < 0.9 * m:
                # Enough paths ended (roulette, diffuse budget) to be worth dropping before tracing.
                keep = np.nonzero(alive)[0]
                row, beta, sid, diffuse_done = row[keep], beta[keep], sid[keep], diffuse_done[keep]
                ro, rd, spec, alive = ro[keep], rd[keep], spec[keep], alive[keep]
                m = n_alive
            # Any remaining ended paths go to Embree as zero-length rays, cheaper than compacting.
            h = scene.tracer.intersect(ro, rd, None if n_alive == m else np.where(alive, np.inf, 0.0))
            cont = np.empty(m, dtype=np.bool_)
            nrm, wo = np.empty((m, 3)), np.empty((m, 3))
            classify_hits(h.hit & alive, h.shape, h.ng, np.maximum(h.material, 0), rd, spec, beta, row,
                          scene.shape_radiance, mats.kind, mats.twosided, out, cont, nrm, wo)
            row, beta, sid, diffuse_done, p, nrm, wo, mat = compact(cont, row, beta, sid, diffuse_done,
                                                                    h.position, nrm, wo, h.material)
        return out

    @classmethod
    def memory_estimate(cls, params, scene, rows, threads):
        """Each thread's live paths (``rows`` at most), ``light_samples`` shadow rays per vertex."""
        return shadow_ray_memory("light_samples", "vertex", params, rows, threads)


register("pathtrace")(PathTrace)
