"""The environment: light arriving from infinitely far away in every direction a ray escapes to.

Mitsuba's ``constant`` (radiance L from every direction) and ``envmap`` (a lat-long image). Where it enters:
camera chains that escape see L (lighting/chains.py ``follow_specular`` with ``emitted``),
``pathtrace`` adds beta L where a path escapes (BSDF sampling: for a uniform environment the
cosine-weighted diffuse sample is already the ideal density, so no light sample is drawn and no
MIS weight is needed), and ``direct_irradiance`` (``direct`` and every op that gathers through
it) adds L pi times the visible share of the hemisphere, by cosine-weighted shadow rays.
Photon maps shoot photons from it (lighting/photons/tracing.py: from discs across the scene's
bounding sphere, every direction alike).
An envmap is drawn in ``direct`` by its own density too (MIS with the cosine sample).
"""

from __future__ import annotations

import numpy as np

# Mixed into a node's stream key for its environment shadow rays: their own counter-based stream,
# keyed by (seed, node, sample index) as every other, without shifting the dimensions already used.
ENV_STREAM_SALT = np.uint64(0x5EED_E7F1_0C0A_57A7)


class Environment:
    """A constant environment of radiance ``radiance`` (RGB, W m^-2 sr^-1) in every direction."""

    kind = "constant"

    def __init__(self, radiance: np.ndarray):
        self.radiance = np.asarray(radiance, dtype=np.float64).reshape(3)

    def eval(self, direction: np.ndarray) -> np.ndarray:
        """Radiance (n, 3) arriving along the escaping unit directions ``direction`` (n, 3)."""
        return np.broadcast_to(self.radiance, (len(direction), 3))


class EnvMapDesc:
    """An ``envmap`` emitter as the scene file gives it: a lat-long image, ``to_world``, ``scale``."""

    def __init__(self, filename, to_world: np.ndarray, scale: float):
        self.filename, self.to_world, self.scale = filename, np.asarray(to_world, float), float(scale)


class EnvMap:
    """Mitsuba's ``envmap``: a lat-long image (rows from +y down to -y, u from atan2(x, -z)) in
    the frame ``to_world``, times ``scale``, looked up bilinearly: pixel centres at
    u = (i + 1/2) / W (wrapping around), rows at exactly v = j / (H - 1) from pole to pole.

    ``sample``/``pdf``: directions by luminance x sin(theta), used by `direct` (MIS with its
    cosine sample); `pathtrace` reaches it by BSDF sampling only and photons leave it uniformly,
    unbiased and, for a map with a small bright sun, noisier (docs/scene-format.md "Lights").
    """

    kind = "envmap"

    def __init__(self, image: np.ndarray, to_world: np.ndarray, scale: float = 1.0):
        img = np.asarray(image, dtype=np.float64)[..., :3] * scale
        self.height, self.width = img.shape[:2]
        if self.height < 2 or self.width < 1:
            raise ValueError(f"an envmap needs at least 1 x 2 pixels, got {self.width} x {self.height}")
        self.data = np.concatenate([img, img[:, :1]], axis=1)   # column W repeats column 0: the wrap
        m = np.asarray(to_world, dtype=np.float64)[:3, :3]
        self.to_local = np.linalg.inv(m)
        # Mean radiance over the sphere (each row weighted by its band's solid angle): the photon
        # maps' selection weight for the sky.
        theta = np.linspace(0.0, np.pi, self.height)
        w = np.sin(theta)
        w[[0, -1]] = np.sin(np.pi / (2 * (self.height - 1))) / 2   # the pole rows' half bands
        self.radiance = (img * w[:, None, None]).sum(axis=(0, 1)) / (w.sum() * self.width)
        # Importance sampling: a piecewise-constant density over W x (H - 1) cells of (u, t) (t = theta /
        # pi), each weighted by the largest luminance among the data its bilinear lookup can touch
        # (so it is positive wherever the map is) times sin(theta) at its centre.
        lum = np.abs(img @ np.array([0.2126, 0.7152, 0.0722]))
        lum = np.maximum(lum[:-1], lum[1:])                                  # rows j, j + 1
        # cell c spans u in [c/W, (c+1)/W): the lookup reaches columns c-1 .. c+1 (the 1/2-pixel shift)
        lum = np.maximum(np.maximum(np.roll(lum, 1, axis=1), lum), np.roll(lum, -1, axis=1))
        sin_c = np.sin(np.pi * (np.arange(self.height - 1) + 0.5) / (self.height - 1))
        cell = np.maximum(lum, 0.0) * sin_c[:, None]
        cell = np.where(cell > 0, cell, 0.0)
        total = cell.sum()
        self.cell_pdf = cell / total * cell.size if total > 0 else np.ones_like(cell)  # density in (u, t)
        row = self.cell_pdf.sum(axis=1)
        self.row_cdf = np.cumsum(row) / row.sum()
        self.col_cdf = np.cumsum(self.cell_pdf, axis=1) / np.maximum(row[:, None], 1e-300)

    def pdf(self, direction: np.ndarray) -> np.ndarray:
        """Solid-angle density (n,) with which ``sample`` draws the unit world ``direction``."""
        v = np.asarray(direction, dtype=np.float64) @ self.to_local.T
        v = v / np.linalg.norm(v, axis=1, keepdims=True)
        u = np.arctan2(v[:, 0], -v[:, 2]) / (2 * np.pi)
        u -= np.floor(u)
        t = np.arccos(np.clip(v[:, 1], -1.0, 1.0)) / np.pi
        ci = np.minimum((u * self.width).astype(np.int64), self.width - 1)
        cj = np.minimum((t * (self.height - 1)).astype(np.int64), self.height - 2)
        sin_t = np.sin(np.pi * t)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(sin_t > 0, self.cell_pdf[cj, ci] / (2 * np.pi ** 2 * sin_t), 0.0)

    def sample(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Directions (n, 3) drawn by the map's luminance x sin(theta), and their solid-angle pdf,
        from uniforms u (n, 4): row, column, and the position inside the cell."""
        cj = np.minimum(np.searchsorted(self.row_cdf, u[:, 0], side="right"), self.height - 2)
        ci = np.empty(len(u), np.int64)
        for j in np.unique(cj):   # over the map's rows, never over samples
            r = cj == j
            ci[r] = np.minimum(np.searchsorted(self.col_cdf[j], u[r, 1], side="right"), self.width - 1)
        uu = (ci + u[:, 2]) / self.width
        t = (cj + u[:, 3]) / (self.height - 1)
        theta, phi = np.pi * t, 2 * np.pi * uu
        st = np.sin(theta)
        # inverse of eval's mapping: u = atan2(x, -z) / 2 pi, t = acos(y) / pi
        local = np.stack([st * np.sin(phi), np.cos(theta), -st * np.cos(phi)], axis=1)
        world = local @ np.linalg.inv(self.to_local).T
        world /= np.linalg.norm(world, axis=1, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            pdf = np.where(st > 0, self.cell_pdf[cj, ci] / (2 * np.pi ** 2 * st), 0.0)
        return world, pdf

    def eval(self, direction: np.ndarray) -> np.ndarray:
        """Radiance (n, 3) arriving along the escaping directions ``direction`` (n, 3)."""
        v = np.asarray(direction, dtype=np.float64) @ self.to_local.T
        with np.errstate(invalid="ignore", divide="ignore"):
            v = v / np.linalg.norm(v, axis=1, keepdims=True)
        u = np.arctan2(v[:, 0], -v[:, 2]) / (2 * np.pi) - 0.5 / self.width
        u -= np.floor(u)
        t = np.arccos(np.clip(v[:, 1], -1.0, 1.0)) / np.pi
        x, y = u * self.width, t * (self.height - 1)
        i = np.minimum(x.astype(np.int64), self.width - 1)
        j = np.minimum(y.astype(np.int64), self.height - 2)
        fx, fy = (x - i)[:, None], (y - j)[:, None]
        d = self.data
        return ((1 - fy) * ((1 - fx) * d[j, i] + fx * d[j, i + 1])
                + fy * ((1 - fx) * d[j + 1, i] + fx * d[j + 1, i + 1]))


def build_environment(desc) -> Environment | EnvMap | None:
    """The scene's environment from its description's ``environment`` (radiance or EnvMapDesc)."""
    if desc is None:
        return None
    if isinstance(desc, EnvMapDesc):
        from .textures import load_image
        return EnvMap(load_image(desc.filename), desc.to_world, desc.scale)
    return Environment(desc)
