"""`direct`: light arriving straight from the emitters, by shadow rays."""

from __future__ import annotations

import numpy as np

from .bundle import RequestBundle
from .facade import LightOp, Param, in_range
from .light_sampling import direct_irradiance
from .registry import register


@register("direct")
class Direct(LightOp):
    """Direct illumination: area lights sampled by area (``samples`` shadow rays per request), point lights exactly."""

    PARAMS = {"samples": Param(int, 1, "shadow rays per request for area lights", in_range(1, 4096))}

    def compute(self, requests: RequestBundle) -> np.ndarray:
        e = direct_irradiance(self.scene, requests.position, requests.normal, self.key, requests.sample_id,
                              self.params["samples"])
        return self.scene.materials.albedo[requests.material] / np.pi * e
