"""`direct`: light arriving straight from the emitters, by shadow rays."""

from __future__ import annotations

import numpy as np

from .bundle import RequestBundle
from .facade import LightOp, Param
from .light_sampling import direct_irradiance
from .registry import register


@register("direct")
class Direct(LightOp):
    """Direct illumination: area lights sampled by area (``samples`` shadow rays per request), point lights exactly."""

    PARAMS = {
        "samples": Param(int, 1, "shadow rays per request for area lights",
                         lambda v: None if 1 <= v <= 4096 else "must be between 1 and 4096"),
    }

    def compute(self, requests: RequestBundle) -> np.ndarray:
        e = direct_irradiance(self.scene, requests.position, requests.normal, self.key, requests.sample_id,
                              0, self.params["samples"])
        return self.scene.materials.albedo[requests.material] / np.pi * e
