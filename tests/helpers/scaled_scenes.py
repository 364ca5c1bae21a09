"""One scene document at another world scale (every length times ``s``), for the scale-invariance
test and its benchmark. Area emitters keep their radiance; a point light's intensity is scaled by
s^2 so the irradiance it gives the (scaled) scene stays the same."""

from __future__ import annotations

import copy

import numpy as np


def scale_scene_doc(doc: dict, s: float) -> dict:
    d = copy.deepcopy(doc)
    m = np.diag([s, s, s, 1.0])
    for sh in d.get("shapes", []):
        if "to_world" in sh:
            sh["to_world"] = (m @ np.array(sh["to_world"], dtype=float)).tolist()
        if "center" in sh:
            sh["center"] = [c * s for c in sh["center"]]
            sh["radius"] = sh["radius"] * s
    cam = d["camera"]
    if "to_world" in cam:
        t = np.array(cam["to_world"], dtype=float)
        t[:3, 3] *= s
        cam["to_world"] = t.tolist()
    if "look_at" in cam:
        for k in ("origin", "target"):
            cam["look_at"][k] = [c * s for c in cam["look_at"][k]]
    for em in d.get("emitters", []):
        if em.get("type") == "point":
            em["position"] = [c * s for c in em["position"]]
            em["intensity"] = (np.asarray(em["intensity"], dtype=float) * s * s).tolist()
    return d
