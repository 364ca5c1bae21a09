"""Material table as arrays indexed by material id, so bundles look materials up vectorized.

``kind``, ``albedo``, ``ior`` and ``twosided`` are what every op reads for the three kinds all ops
draw (diffuse, mirror, dielectric: their codes and arrays are unchanged, so are their images);
``params`` holds each material's BSDF-library parameter row (scene/bsdfs/kinds.py) for the kinds
only the library draws (conductor, roughconductor, roughdielectric, plastic, phong).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .bsdfs import kinds, parameter_row
from .bsdfs.kinds import DIELECTRIC, DIFFUSE, FIRST_LIBRARY_KIND, MIRROR  # noqa: F401  (re-exported)
from .description import MaterialDesc
from .textures import TextureTable

_CODES = kinds.CODES


def _row(m: MaterialDesc) -> np.ndarray:
    if m.type in ("diffuse", "mirror"):
        return parameter_row(m.type, reflectance=m.reflectance, twosided=m.twosided)
    if m.type == "dielectric":
        return parameter_row(m.type, ior=m.ior)
    return parameter_row(m.type, reflectance=m.reflectance, specular_reflectance=m.specular_reflectance,
                         specular_transmittance=m.specular_transmittance, eta=m.eta, k=m.k, alpha=m.alpha,
                         distribution=m.distribution, ior=m.ior, exponent=m.exponent, nonlinear=m.nonlinear,
                         twosided=m.twosided)


class MaterialTable:
    """Every material of a scene as arrays, row i the material of id i."""

    def __init__(self, mats: list[MaterialDesc]):
        self.names = [m.name for m in mats]
        self.kind = np.array([_CODES[m.type] for m in mats], dtype=np.int8)
        self.albedo = np.array([m.reflectance for m in mats], dtype=np.float64).reshape(-1, 3)
        self.ior = np.array([m.ior for m in mats], dtype=np.float64)
        self.twosided = np.array([m.twosided for m in mats], dtype=bool)
        self.params = np.array([_row(m) for m in mats], dtype=np.float64).reshape(-1, kinds.N_PARAMS)
        # Textured diffuse reflectance (scene/textures.py): ``texture[m]`` indexes ``textures``, -1
        # where constant. ``albedo`` keeps each textured material's mean colour, clamped to [0, 1]:
        # what ops that do not draw textures use (docs/materials.md).
        self.texture = np.full(len(mats), -1, dtype=np.int32)
        descs, where = [], {}
        for i, m in enumerate(mats):
            tex = getattr(m, "reflectance_texture", None)
            if tex is not None:
                self.texture[i] = where.setdefault(tex.key(), len(descs))
                if self.texture[i] == len(descs):
                    descs.append(tex)
        # drawn with its texture's mean only (a shape without uvs: Scene's _mean_where_no_uv)
        mean_only = np.array([bool(getattr(m, "texture_mean_only", False)) for m in mats], dtype=bool)
        try:
            self.textures = TextureTable(descs)
        except ValueError as exc:   # an image that changed or broke after the scene was checked
            from ..errors import ValidationError
            raise ValidationError([f"materials: texture {exc}"]) from None
        textured = self.texture >= 0
        if textured.any():
            self.albedo[textured] = np.clip(self.textures.mean[self.texture[textured]], 0.0, 1.0)
        self.texture[mean_only] = -1
        for i in np.nonzero(textured & (self.kind >= FIRST_LIBRARY_KIND) | mean_only & textured)[0]:
            # plastic, roughplastic, phong with a textured kd: their rows from the texture's mean (the
            # lobe-sampling weight is the mean's, as in Mitsuba); pathtrace puts the texel into 0..2.
            m = dataclasses.replace(mats[i], reflectance=self.albedo[i].copy())
            self.params[i] = _row(m)
            if m.type == "phong" and (m.reflectance + m.specular_reflectance).max() > 1:
                from ..errors import ValidationError
                raise ValidationError([f"materials.{m.name}.specular_reflectance: the texture's mean "
                                       "diffuse_reflectance + specular_reflectance above 1 creates energy, got "
                                       f"{(m.reflectance + m.specular_reflectance).round(4).tolist()}"])

    @property
    def has_textures(self) -> bool:
        """Whether some material draws a texture (then requests carry ``uv``)."""
        return bool((self.texture >= 0).any())

    def albedo_at(self, material: np.ndarray, uv: np.ndarray | None) -> np.ndarray:
        """(n, 3) diffuse reflectance of ``material[i]`` at ``uv[i]``: the texture where the material
        has one, else its constant albedo (``uv`` may be None where no material is textured)."""
        out = self.albedo[material]
        if not self.has_textures:
            return out
        t = self.texture[material]
        rows = np.nonzero(t >= 0)[0]
        if len(rows) and uv is None:
            from ..errors import CodecError
            raise CodecError("a.uv: missing from the request bundle (the scene has textures, drawn at uv)")
        if len(rows):
            out[rows] = self.textures.eval(t[rows], uv[rows])
        return out

    def index(self, name: str) -> int:
        return self.names.index(name)

    def library_kinds(self) -> list[tuple[str, str]]:
        """(material name, kind) of each material only the BSDF library draws."""
        return [(n, kinds.NAMES[int(k)]) for n, k in zip(self.names, self.kind) if k >= FIRST_LIBRARY_KIND]
