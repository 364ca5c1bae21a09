"""Rays followed through mirrors and glass to their first diffuse hits: one walk for the renderer's
camera rays and the irradiance cache's pre-pass and hemisphere rays.

A chain ends at its first diffuse hit (a request for the lighting network), at its first surface of
the BSDF library's kinds (also a request, whose normal is the shape's front normal and whose wo
the BSDF reads: only pathtrace draws these, docs/materials.md), at a miss, at a
one-sided diffuse surface met from behind (black), or after ``max_segments`` ray segments. At the
k-th specular hit of a chain (k = 0, 1, ...) glass chooses reflection or refraction by dimension
``fresnel_dim + k`` of the ray's random stream ``(key, sample_id)``; mirrors weight the chain by
their reflectance. Each segment's work after ``intersect`` is one jitted pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..sampling.jit import jit, stream_base, uniform_at
from ..scene.bsdf_kernels import (DIFFUSE_HIT, LIBRARY_HIT, SPECULAR_HIT, arrives_front, leave_surface,
                                  scatter_weight, specular_direction, surface_response)
from ..scene.materials import DIELECTRIC
from .bundle import RequestBundle

# Ray segments a chain follows at most, its first ray included: one rule for the renderer's camera
# chains and the irradiance cache's, so both see the same chains.
MAX_SEGMENTS = 16


@dataclass
class DiffuseHits:
    """The first diffuse hits of a batch of chains, found segment by segment (each segment's hits in
    ray order); every ray has at most one."""

    ray: np.ndarray        # (n,) int64: the index, among the rays followed, of the ray that ended here
    weight: np.ndarray     # (n,3) throughput of the mirrors passed on the way
    position: np.ndarray   # (n,3)
    normal: np.ndarray     # (n,3) geometric normal on the side the chain arrived from (BSDF-library kinds: front)
    wo: np.ndarray         # (n,3) toward where the chain came from
    material: np.ndarray   # (n,) int32
    sample_id: np.ndarray  # (n,) uint64: the ray's id, which keys its random numbers
    first_t: np.ndarray    # (rays followed,) distance to each ray's first surface, inf on a miss
    segments: int          # ray segments traced
    uv: np.ndarray | None = None   # (n,2) texture coordinates, only on scenes with textures
    shading_normal: np.ndarray | None = None  # (n,3) on the side of ``normal``, only on scenes with shading normals

    def __len__(self) -> int:
        return len(self.ray)

    def bundle(self) -> RequestBundle:
        """The hits as illumination requests."""
        return RequestBundle(self.position, self.normal, self.wo, self.material, self.sample_id, self.uv,
                             self.shading_normal)


# DiffuseHits' per-hit columns: (shape of one hit's entry, dtype).
_HIT_COLUMNS = {"ray": ((), np.int64), "weight": ((3,), np.float64), "position": ((3,), np.float64),
                "normal": ((3,), np.float64), "wo": ((3,), np.float64), "material": ((), np.int32),
                "sample_id": ((), np.uint64)}


def follow_specular(scene, key: np.uint64, origin: np.ndarray, direction: np.ndarray, sample_id: np.ndarray,
                    fresnel_dim: int, max_segments: int = MAX_SEGMENTS,
                    emitted: np.ndarray | None = None, first_tmax: np.ndarray | None = None) -> DiffuseHits:
    """Follow rays (origin, direction), named ``sample_id``, through mirrors and glass.

    ``emitted``: when given, (rays, 3) to which each chain adds the emission it sees on the front
    of emitters, weighted by the chain's throughput (the camera sees emitters; gather rays must
    not, since their lighting inputs count direct light already). ``first_tmax``: where given, how
    far the first segment of each ray may reach (a camera's far clip).
    """
    mats = scene.materials
    tables = (mats.kind, mats.albedo, mats.ior, mats.twosided, scene.shape_radiance)
    add_emission = emitted is not None
    emitted = emitted if add_emission else np.zeros((0, 3))
    m = len(origin)
    ray = np.arange(m)
    weight = np.ones((m, 3))
    sample_id = np.asarray(sample_id, dtype=np.uint64)
    # Each DiffuseHits column's parts, one per segment; the empty first part gives the column its
    # dtype when no ray hits anything.
    found = {name: [np.zeros((0, *shape), dtype)] for name, (shape, dtype) in _HIT_COLUMNS.items()}
    first_t = np.full(m, np.inf)
    segments = 0
    found_uv = [np.zeros((0, 2))] if getattr(scene, "has_textures", False) else None
    found_sn = [np.zeros((0, 3))] if getattr(scene, "has_shading_normals", False) else None
    for depth in range(max_segments):
        n = len(ray)
        if not n:
            break
        h = scene.tracer.intersect(origin, direction, first_tmax if depth == 0 else None)
        segments += n
        if depth == 0:
            first_t = np.where(h.hit, h.t, np.inf)
        env = getattr(scene, "environment", None)
        if add_emission and env is not None:
            # Chains that escape see the environment (ray is unique within a segment).
            gone = ~h.hit
            emitted[ray[gone]] += weight[gone] * env.eval(direction[gone])
        hit = {name: np.empty((n, *shape), dtype) for name, (shape, dtype) in _HIT_COLUMNS.items()}
        next_ray, next_weight, next_id = np.empty(n, np.int64), np.empty((n, 3)), np.empty(n, np.uint64)
        next_origin, next_direction = np.empty((n, 3)), np.empty((n, 3))
        n_hits, n_next = _segment(h.hit, h.shape, h.position, h.ng, h.material, direction, ray, weight, sample_id,
                                  *tables, add_emission, emitted, np.uint64(key), fresnel_dim + depth,
                                  depth == max_segments - 1, float(scene.eps),
                                  hit["ray"], hit["weight"], hit["position"], hit["normal"], hit["wo"],
                                  hit["material"], hit["sample_id"],
                                  next_ray, next_weight, next_id, next_origin, next_direction)
        for name, column in hit.items():
            found[name].append(column[:n_hits])
        if found_uv is not None:
            # ``ray`` is ascending (rays are packed in order), so each hit's row in h is found by search.
            rows = np.searchsorted(ray, hit["ray"][:n_hits])
            found_uv.append(scene.surface_uv(h.prim[rows], hit["position"][:n_hits]))
        if found_sn is not None:
            rows = np.searchsorted(ray, hit["ray"][:n_hits])
            found_sn.append(scene.shading_normals_at(h.prim[rows], hit["position"][:n_hits], hit["normal"][:n_hits]))
        ray, weight, sample_id = next_ray[:n_next], next_weight[:n_next], next_id[:n_next]
        origin, direction = next_origin[:n_next], next_direction[:n_next]
    return DiffuseHits(**{name: np.concatenate(parts) for name, parts in found.items()},
                       first_t=first_t, segments=segments,
                       uv=None if found_uv is None else np.concatenate(found_uv),
                       shading_normal=None if found_sn is None else np.concatenate(found_sn))


@jit
def _segment(hit, shape, position, ng, material, d, ray, weight, sample_id,
             kind_tab, albedo_tab, ior_tab, twosided_tab, shape_radiance, add_emission, emitted, key, dim, last, eps,
             hit_ray, hit_weight, hit_position, hit_normal, hit_wo, hit_material, hit_id,
             next_ray, next_weight, next_id, next_origin, next_direction):
    """One segment of every chain: emission seen, diffuse hits written to hit_* and specular ones
    scattered into next_* (unless ``last``), both packed in ray order; returns their counts."""
    n_hits = 0
    n_next = 0
    for i in range(hit.shape[0]):
        if not hit[i]:
            continue
        gx, gy, gz = ng[i, 0], ng[i, 1], ng[i, 2]
        ix, iy, iz = d[i, 0], d[i, 1], d[i, 2]
        front = arrives_front(gx, gy, gz, ix, iy, iz)
        r = ray[i]
        if add_emission and front:
            s = shape[i]
            for c in range(3):
                emitted[r, c] += weight[i, c] * shape_radiance[s, c]
        mt = material[i]
        response = surface_response(kind_tab[mt], twosided_tab[mt], front)
        if response == DIFFUSE_HIT or response == LIBRARY_HIT:
            # A diffuse hit's normal faces the arriving side; a BSDF-library surface keeps its front
            # normal, from which its BSDF tells which side it is seen from (pathtrace draws it).
            sign = 1.0 if front or response == LIBRARY_HIT else -1.0
            hit_ray[n_hits], hit_material[n_hits], hit_id[n_hits] = r, mt, sample_id[i]
            for c in range(3):
                hit_weight[n_hits, c] = weight[i, c]
                hit_position[n_hits, c] = position[i, c]
                hit_normal[n_hits, c] = sign * ng[i, c]
                hit_wo[n_hits, c] = -d[i, c]
            n_hits += 1
        elif response == SPECULAR_HIT and not last:
            u = uniform_at(stream_base(key, sample_id[i]), dim)
            dx, dy, dz, _ = specular_direction(ix, iy, iz, gx, gy, gz, kind_tab[mt] == DIELECTRIC, ior_tab[mt], u)
            f = scatter_weight(kind_tab[mt], albedo_tab, mt)
            j = n_next
            next_ray[j], next_id[j] = r, sample_id[i]
            for c in range(3):
                next_weight[j, c] = weight[i, c] * f[c]
            next_direction[j, 0], next_direction[j, 1], next_direction[j, 2] = dx, dy, dz
            next_origin[j, 0], next_origin[j, 1], next_origin[j, 2] = leave_surface(
                position[i, 0], position[i, 1], position[i, 2], gx, gy, gz, dx, dy, dz, eps)
            n_next += 1
    return n_hits, n_next
