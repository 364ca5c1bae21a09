"""`direct`: light arriving straight from the emitters, by shadow rays."""

from __future__ import annotations

import numpy as np

from ..errors import CodecError
from .bundle import RequestBundle
from .facade import LightOp, Param, in_range
from .light_sampling import direct_irradiance, shadow_ray_memory
from .registry import register


class Direct(LightOp):
    """Direct illumination: area lights sampled by area (``samples`` shadow rays per request), point lights exactly."""

    PARAMS = {"samples": Param(int, 1, "shadow rays per request for area lights", in_range(1, 4096))}
    READS = ("position", "normal", "material", "sample_id")
    LIBRARY_MATERIALS = False   # diffuse, mirror and glass only (docs/materials.md)

    @classmethod
    def reads_for(cls, scene) -> tuple[str, ...]:
        """READS, ``uv`` where the scene has textures (the reflectance is drawn at it), and
        ``wo`` and ``shading_normal`` where it has shading normals (scene/normals.py)."""
        return (cls.READS + (("uv",) if getattr(scene, "has_textures", False) else ())
                + (("wo", "shading_normal") if getattr(scene, "has_shading_normals", False) else ()))

    def compute(self, requests: RequestBundle) -> np.ndarray:
        ns = None
        if getattr(self.scene, "has_shading_normals", False):
            if requests.shading_normal is None or requests.wo is None:
                raise CodecError("a.shading_normal: missing from the request bundle (the scene has shading normals: "
                                 "direct reads shading_normal and wo)")
            # A viewer below the shading hemisphere sees a black point (Mitsuba 3's diffuse BSDF).
            seen = (requests.wo * requests.shading_normal).sum(axis=1) > 0.0
            ns = requests.shading_normal
        e = direct_irradiance(self.scene, requests.position, requests.normal, self.key, requests.sample_id,
                              self.params["samples"], ns)
        if ns is not None:
            e[~seen] = 0.0
        if getattr(self.scene, "has_textures", False):
            if requests.uv is None:
                raise CodecError("a.uv: missing from the request bundle (the scene has textures: direct reads uv)")
            return self.scene.materials.albedo_at(requests.material, requests.uv) / np.pi * e
        return self.scene.materials.albedo[requests.material] / np.pi * e

    @classmethod
    def memory_estimate(cls, params, scene, rows, threads):
        """Each thread's bundle of ``rows`` requests, ``samples`` shadow rays each."""
        return shadow_ray_memory("samples", "request", params, rows, threads)


register("direct")(Direct)
