"""`pathtrace`: unbiased reference for the light reflected at each request point.

Next-event estimation at every diffuse vertex; BSDF-sampled continuation counts emitters only after
a specular bounce (NEE cannot reach lights through glass or mirrors), so each light path is counted
exactly once. At a surface of the BSDF library's kinds (conductor, roughconductor, roughdielectric,
plastic, roughplastic, phong: scene/bsdfs) both count, weighted by multiple importance sampling (power heuristic):
the shadow rays against the BSDF's pdf, the emitter its sampled direction reaches against the
lights' (docs/materials.md). Russian roulette after ``rr_depth`` bounces. Per-bounce work runs in jitted kernels
(pathtrace_kernels) between the batched Embree calls.
"""

from __future__ import annotations

import numpy as np

from ..errors import CodecError
from .bundle import RequestBundle
from .facade import LightOp, Param, in_range
from ..scene.lights import DIRECTIONAL, SPOT
from ..scene.materials import DIFFUSE, FIRST_LIBRARY_KIND
from .light_sampling import add_point_lights, shadow_ray_memory
from .nee_kernels import accumulate_visible
from .pathtrace_kernels import classify_hits, compact, library_point_light, scatter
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
    # wo: a request at a BSDF-library surface (a chain ends there, docs/materials.md) is drawn
    # seen from it; at a diffuse request it is never read, so a scene without such materials does
    # not send it (36 instead of 48 bytes a request on the wire).
    READS = ("position", "normal", "wo", "material", "sample_id")

    @classmethod
    def reads_for(cls, scene) -> tuple[str, ...]:
        mats = getattr(scene, "materials", None)
        # uv: read only where a material is textured (scene/textures.py), so other scenes' bytes stay.
        uv = ("uv",) if getattr(scene, "has_textures", False) else ()
        # shading_normal (and wo, whose side of it decides a vertex): only where a mesh shades smooth.
        shaded = getattr(scene, "has_shading_normals", False)
        sn = ("shading_normal",) if shaded else ()
        if not shaded and mats is not None and hasattr(mats, "library_kinds") and not mats.library_kinds():
            return tuple(f for f in cls.READS if f != "wo") + uv
        return cls.READS + uv + sn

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
        # (not carried where the scene has no BSDF-library material: never read at a diffuse vertex)
        wo = np.zeros((n, 3)) if requests.wo is None else np.ascontiguousarray(requests.wo, dtype=np.float64)
        mat = np.ascontiguousarray(requests.material)
        sid = np.ascontiguousarray(requests.sample_id, dtype=np.uint64)
        beta = np.ones((n, 3))
        diffuse_done = np.zeros(n, dtype=np.int32)
        lights = scene.area_lights.kernel_args() + (scene.area_lights.radiance,)
        # The light pdf per unit area of an emitter point is mean(Le) / sum(area * mean(Le)).
        inv_power = np.pi / scene.area_lights.total_power if scene.area_lights.count else 0.0
        library = bool(np.any(mats.kind >= FIRST_LIBRARY_KIND))
        textured = scene.has_textures
        if textured and requests.uv is None:
            raise CodecError("a.uv: missing from the request bundle (the scene has textures: pathtrace reads uv)")
        uv = requests.uv
        shaded = scene.has_shading_normals
        if shaded and (requests.shading_normal is None or requests.wo is None):
            raise CodecError("a.shading_normal: missing from the request bundle (the scene has shading normals: "
                             "pathtrace reads shading_normal and wo)")
        snrm = np.ascontiguousarray(requests.shading_normal, dtype=np.float64) if shaded else nrm
        for bounce in range(max_depth + 1):
            m = len(row)
            if not m:
                break
            if textured:
                # Per-vertex tables (row i: vertex i's material, its reflectance drawn at its uv): the
                # kernels run unchanged, and untextured scenes never take this path.
                tabs = (mats.kind[mat], mats.albedo_at(mat, uv), mats.ior[mat], mats.params[mat])
                tex_lib = np.nonzero((mats.texture[mat] >= 0) & (tabs[0] >= FIRST_LIBRARY_KIND))[0]
                tabs[3][tex_lib, 0:3] = tabs[1][tex_lib]   # plastic's, phong's kd drawn (kinds.COLOR_A)
                tmat = np.arange(m, dtype=np.int32)
            else:
                tabs, tmat = (mats.kind, mats.albedo, mats.ior, mats.params), mat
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
                if shaded:   # a viewer below the shading hemisphere sees a black vertex (as in scatter)
                    i = i[(wo[i] * snrm[i]).sum(1) > 0.0]
                add_point_lights(scene, p[i], nrm[i], beta[i] * tabs[1][tmat[i]] / np.pi, row[i], out,
                                 snrm[i] if shaded else None)
                if library:
                    self._library_point_lights(p, nrm, wo, tmat, beta, row, out, tabs[0], tabs[3])
            mis_pdf = np.empty(m)
            scatter(*tabs, p, nrm, wo, tmat, sid, beta, diffuse_done,
                    self.key, dim, ls, max_diff, bounce >= rr_depth, scene.eps, lights,
                    shadow_o, shadow_d, shadow_tmax, shadow_rgb, ro, rd, alive, spec, mis_pdf, snrm, shaded)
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
                ro, rd, spec, alive, mis_pdf = ro[keep], rd[keep], spec[keep], alive[keep], mis_pdf[keep]
                m = n_alive
            # Any remaining ended paths go to Embree as zero-length rays, cheaper than compacting.
            h = scene.tracer.intersect(ro, rd, None if n_alive == m else np.where(alive, np.inf, 0.0))
            if getattr(scene, "environment", None) is not None:
                # Escaping paths see the environment at full weight: BSDF sampling is its only
                # estimator here, so there is nothing to weight against (scene/environment.py).
                gone = np.nonzero(alive & ~h.hit)[0]
                np.add.at(out, row[gone], beta[gone] * scene.environment.eval(rd[gone]))
            cont = np.empty(m, dtype=np.bool_)
            nrm, wo = np.empty((m, 3)), np.empty((m, 3))
            classify_hits(h.hit & alive, h.shape, h.ng, np.maximum(h.material, 0), rd, spec, beta, row,
                          scene.shape_radiance, mats.kind, mats.twosided, out, cont, nrm, wo,
                          h.t, mis_pdf, inv_power, ls)
            if textured:
                uv = scene.surface_uv(h.prim, h.position)[cont]
            row, beta, sid, diffuse_done, p, nrm, wo, mat = compact(cont, row, beta, sid, diffuse_done,
                                                                    h.position, nrm, wo, h.material)
            snrm = np.ascontiguousarray(scene.shading_normals_at(h.prim[cont], p, nrm)) if shaded else nrm
        return out

    def _library_point_lights(self, p, nrm, wo, mat, beta, row, out, kind_tab, params_tab) -> None:
        """out[row] += beta * f cos * I / r^2 at the BSDF-library vertices, one shadow ray per point
        light (point lights are few: a loop over lights, a kernel over the vertices). ``kind_tab``,
        ``params_tab``: the tables ``mat`` indexes (the scene's, or per vertex on textured scenes)."""
        scene = self.scene
        i = np.nonzero(kind_tab[mat] >= FIRST_LIBRARY_KIND)[0]
        if not len(i):
            return
        pl = scene.point_lights
        for j in range(pl.count):
            o, d = np.empty((len(i), 3), np.float32), np.empty((len(i), 3), np.float32)
            tmax, c = np.empty(len(i), np.float32), np.empty((len(i), 3))
            lp, inten = pl.position[j], pl.intensity[j]
            if pl.kind[j] == DIRECTIONAL:
                # A point light so far away (1e7 bounding radii) that its irradiance E across the
                # scene departs from E by under 3e-7 relative, and its direction by under 1e-7 rad.
                far = 1e7 * pl.radius
                lp, inten = pl.center - pl.direction[j] * far, inten * far * far
            library_point_light(kind_tab, params_tab, mat[i], p[i], nrm[i], wo[i], beta[i], lp,
                                inten, scene.eps, o, d, tmax, c)
            if pl.kind[j] == SPOT:
                v = p[i] - lp
                with np.errstate(invalid="ignore", divide="ignore"):
                    c *= pl.falloff(j, v / np.linalg.norm(v, axis=1)[:, None])[:, None]
            visible = ~scene.tracer.occluded(o, d, tmax)
            accumulate_visible(c, visible, 1, row[i], out)

    @classmethod
    def memory_estimate(cls, params, scene, rows, threads):
        """Each thread's live paths (``rows`` at most), ``light_samples`` shadow rays per vertex."""
        return shadow_ray_memory("light_samples", "vertex", params, rows, threads)


register("pathtrace")(PathTrace)
