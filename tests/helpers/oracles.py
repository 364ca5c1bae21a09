"""Reference implementations that exist only to test: the plain numpy (or plain Python) way of
what production does in kernels, compared against production by the tests."""

from __future__ import annotations

import math
import threading
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from lightnet.lighting.bundle import RequestBundle
from lightnet.lighting.facade import LightOp
from lightnet.lighting.photons.tracing import CAUSTIC, DIM_BOUNCE0, DIMS_PER_BOUNCE, emit, empty_result
from lightnet.render.camera_kernels import DIM_JITTER_X, DIM_JITTER_Y, DIM_SHIFT_X, DIM_SHIFT_Y
from lightnet.sampling.rng import uniforms
from lightnet.sampling.warp import dot, to_world
from lightnet.scene.materials import DIELECTRIC, DIFFUSE

# --- the counter-based stream (production: sampling.jit, run over arrays by sampling.rng) -------

_C1 = np.uint64(0xBF58476D1CE4E5B9)
_C2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def mix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64's finalizer."""
    with np.errstate(over="ignore"):
        x = x ^ (x >> np.uint64(30))
        x = x * _C1
        x = x ^ (x >> np.uint64(27))
        x = x * _C2
        return x ^ (x >> np.uint64(31))


def uniform(key: np.uint64, index: np.ndarray, dim: int | np.ndarray) -> np.ndarray:
    """Uniform floats in [0, 1): the top 53 bits of mix64(mix64(index ^ key) + (dim + 1) * golden)."""
    with np.errstate(over="ignore"):
        idx = np.asarray(index, dtype=np.uint64)
        d = np.asarray(dim, dtype=np.uint64)
        h = mix64(mix64(idx ^ key) + (d + np.uint64(1)) * _GOLDEN)
    return (h >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


# --- local frames (production: sampling.jit.tangents / frame_to_world) ----------------------------

def frame(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two tangents completing unit normals n to orthonormal frames (Duff et al. 2017, branchless)."""
    sign = np.where(n[:, 2] >= 0, 1.0, -1.0)
    a = -1.0 / (sign + n[:, 2])
    b = n[:, 0] * n[:, 1] * a
    t = np.stack([1 + sign * n[:, 0] ** 2 * a, sign * b, -sign * n[:, 0]], axis=1)
    s = np.stack([b, sign + n[:, 1] ** 2 * a, -n[:, 1]], axis=1)
    return t, s


def cosine_hemisphere(u1: np.ndarray, u2: np.ndarray) -> np.ndarray:
    """Local directions with pdf cos(theta)/pi (production: sampling.jit.cosine_local)."""
    r = np.sqrt(u1)
    phi = 2 * np.pi * u2
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(0.0, 1 - u1))], axis=1)


# --- camera rays (production: scene.camera.film_direction, drawn by render.camera_kernels) --------

def film_directions(cam, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """Unit directions through film positions (pixels, continuous; x right, y down from the top-left)."""
    x = (1.0 - 2.0 * px / cam.width) * cam.tan_x
    y = (1.0 - 2.0 * py / cam.height) * cam.tan_y
    d = np.stack([x, y, np.ones_like(x)], axis=-1) @ cam.to_world[:3, :3].T
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def pixel_offsets(key: np.uint64, pixel: np.ndarray, spp: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Film offsets in [0,1)^2 for every (pixel, sample), shape (len(pixel) * spp,), and sample ids:
    a gx x gy grid of jittered strata, toroidally shifted per pixel when spp is not gx * gy."""
    s = np.tile(np.arange(spp, dtype=np.uint64), len(pixel))
    pix = np.repeat(pixel.astype(np.uint64), spp)
    sample_id = pix * np.uint64(spp) + s
    gx = math.ceil(math.sqrt(spp))
    gy = math.ceil(spp / gx)
    cx = (s % np.uint64(gx)).astype(np.float64)
    cy = (s // np.uint64(gx)).astype(np.float64)
    jx = uniform(key, sample_id, DIM_JITTER_X)
    jy = uniform(key, sample_id, DIM_JITTER_Y)
    ox, oy = (cx + jx) / gx, (cy + jy) / gy
    if gx * gy != spp:
        ox = (ox + uniform(key, pix, DIM_SHIFT_X)) % 1.0
        oy = (oy + uniform(key, pix, DIM_SHIFT_Y)) % 1.0
    return ox, oy, sample_id


# --- a mux target in this process (production: distribution.target.StreamTarget over Redis) -------

class LocalTarget:
    """An op in this process behind the target interface, to test the mux without Redis."""

    def __init__(self, op: LightOp, threads: int = 1, preferred: int = 8192, window: int = 3):
        self.op = op
        self.window = window
        self.preferred = preferred
        self.inflight = 0
        self.sent = 0
        self._lock = threading.Lock()
        self._pool = ThreadPoolExecutor(threads, thread_name_prefix=f"local-{op.name}")

    def submit(self, bundle: RequestBundle) -> Future:
        with self._lock:
            self.inflight += 1
            self.sent += 1
        fut = self._pool.submit(self.op.compute, bundle)
        fut.add_done_callback(self._done)
        return fut

    def _done(self, _fut) -> None:
        with self._lock:
            self.inflight -= 1

    def depth(self) -> float:
        return float(self.inflight)

    def alive(self) -> bool:
        return True

    def close(self) -> None:
        self._pool.shutdown(wait=False)


# --- mirror and glass (production: scene.bsdf_kernels.specular_direction) -------------------------

def scatter_specular(kind: np.ndarray, albedo: np.ndarray, ior: np.ndarray, d: np.ndarray, ng: np.ndarray,
                     u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """New directions and throughput weights at mirror or glass hits; d points at the surface, ng is
    the front normal. Glass reflects with probability F (Fresnel), else refracts, with weight 1."""
    cos_d = np.einsum("ij,ij->i", d, ng)
    entering = cos_d < 0
    n = np.where(entering[:, None], ng, -ng)
    out = d - 2 * np.einsum("ij,ij->i", d, n)[:, None] * n
    weight = albedo.copy()
    glass = kind == DIELECTRIC
    if glass.any():
        eta = np.where(entering[glass], ior[glass], 1.0 / ior[glass])
        cos_i = np.abs(cos_d[glass])
        sin2_t = (1 - cos_i ** 2) / eta ** 2
        cos_t = np.sqrt(np.maximum(0.0, 1 - sin2_t))
        rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
        rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
        fresnel = np.where(sin2_t >= 1, 1.0, 0.5 * (rs * rs + rp * rp))
        refract = u[glass] >= fresnel
        t_dir = d[glass] / eta[:, None] + (cos_i / eta - cos_t)[:, None] * n[glass]
        t_dir /= np.linalg.norm(t_dir, axis=1, keepdims=True)
        out[glass] = np.where(refract[:, None], t_dir, out[glass])
        weight[glass] = 1.0
    return out, weight


# --- photon tracing (production: lighting.photons.tracing.trace_photons, jitted per bounce) --------

def trace_photons_numpy(scene, key: np.uint64, first: int, count: int, total: int, kind: str,
                        exclude_direct: bool = False, max_bounces: int = 64,
                        with_normal: bool = False, toward=None) -> dict[str, np.ndarray]:
    """``trace_photons`` (its docstring has the rules) in numpy, bounce by bounce over all photons."""
    mats = scene.materials
    idx = np.arange(first, first + count, dtype=np.uint64)
    o, d, power = emit(scene, key, idx, total, toward)
    live = np.nonzero(power.max(axis=1) > 0)[0]
    idx, o, d, power = idx[live], o[live], d[live], power[live]
    specular = np.zeros(len(idx), dtype=bool)     # a specular bounce since leaving the light
    n_diffuse = np.zeros(len(idx), dtype=np.int32)
    out_idx, out_bounce, out_pos, out_dir, out_pow, out_nrm = [], [], [], [], [], []
    for bounce in range(max_bounces):
        if not len(idx):
            break
        h = scene.tracer.intersect(o, d)
        hm = np.maximum(h.material, 0)
        kind_h = mats.kind[hm]
        front = dot(h.ng, d) < 0
        is_diff = kind_h == DIFFUSE
        # Misses leave the scene; one-sided diffuse surfaces hit from behind absorb.
        ok = h.hit & (~is_diff | front | mats.twosided[hm])
        sel = np.nonzero(ok)[0]
        idx, d, power, specular, n_diffuse = idx[sel], d[sel], power[sel], specular[sel], n_diffuse[sel]
        pos, ng, hm, is_diff, front = h.position[sel], h.ng[sel], hm[sel], is_diff[sel], front[sel]
        if kind == CAUSTIC:
            store = is_diff & specular
        else:
            store = is_diff & ((n_diffuse >= 1) if exclude_direct else True)
        if store.any():
            s = np.nonzero(store)[0]
            out_idx.append(idx[s])
            out_bounce.append(np.full(len(s), bounce, dtype=np.int32))
            out_pos.append(pos[s])
            out_dir.append(d[s])
            out_pow.append(power[s])
            if with_normal:
                out_nrm.append(np.where(front[s, None], ng[s], -ng[s]))
        if bounce == max_bounces - 1:
            break
        u = uniforms(key, idx, DIM_BOUNCE0 + DIMS_PER_BOUNCE * bounce, DIMS_PER_BOUNCE)
        alb = mats.albedo[hm]
        new_d = np.empty_like(d)
        alive = np.ones(len(idx), dtype=bool)
        if kind == CAUSTIC:
            # After its first diffuse hit a photon can only add to L S+ D S+ D paths, which the
            # global map (not this one) carries.
            alive &= ~is_diff
        elif is_diff.any():
            i = np.nonzero(is_diff)[0]
            # Roulette by the largest albedo channel; the survivors' power is scaled by albedo / q
            # so the expected power per channel is unchanged (unbiased).
            q = np.minimum(alb[i].max(axis=1), 1.0)
            survive = u[i, 2] < q
            nrm = np.where(front[i, None], ng[i], -ng[i])
            new_d[i] = to_world(cosine_hemisphere(u[i, 0], u[i, 1]), nrm)
            power[i] *= alb[i] / np.where(q > 0, q, 1.0)[:, None]
            alive[i] &= survive
        spec = ~is_diff
        if spec.any():
            i = np.nonzero(spec)[0]
            new_d[i], w = scatter_specular(mats.kind[hm[i]], alb[i], mats.ior[hm[i]], d[i], ng[i], u[i, 0])
            power[i] *= w
            specular[i] = True
        n_diffuse = n_diffuse + is_diff
        alive &= power.max(axis=1) > 0
        sel = np.nonzero(alive)[0]
        idx, power, specular, n_diffuse = idx[sel], power[sel], specular[sel], n_diffuse[sel]
        d = new_d[sel]
        o = scene.offset(pos[sel], ng[sel], d)
    if out_idx:
        oi, ob = np.concatenate(out_idx), np.concatenate(out_bounce)
        order = np.lexsort((ob, oi))
        cat = lambda parts: np.concatenate(parts)[order].astype(np.float32)  # noqa: E731
        res = {"position": cat(out_pos), "direction": cat(out_dir), "power": cat(out_pow)}
        if with_normal:
            res["normal"] = cat(out_nrm)
        return res
    return empty_result(with_normal)


# --- caustic projection (production: lighting/photons/projection.aim, jitted) ----------------------

def aim(x: np.ndarray, n: np.ndarray | None, u_choice: np.ndarray, u_phi: np.ndarray,
        bounds: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """lighting/photons/projection.aim in numpy: directions from points x toward the bounds, and
    the power factor p(d) / q(d).

    n: emitter normals (area lights: p = max(d . n, 0) / pi) or None (point lights: p = 1/(4 pi)).
    u_choice picks the cone and, rescaled within the cone's share, cos theta; u_phi the azimuth.
    Returns (d (m,3), factor (m,), projected (m,) bool): rows where x lies inside a bound are not
    projected (d is undefined there, factor 1): the caller emits them as without projection.
    Rows where no cone reaches above the emitter's horizon get factor 0.
    """
    centres, radii = bounds
    m, J = len(x), len(radii)
    if m == 0 or J == 0:
        return np.zeros((m, 3)), np.zeros(m), np.ones(m, dtype=bool)
    v = centres[None, :, :] - x[:, None, :]                      # (m,J,3)
    dist = np.linalg.norm(v, axis=2)
    projected = ~(dist <= radii[None, :]).any(axis=1)
    dist = np.where(dist > radii[None, :], dist, 1.0)            # rows not projected: any value
    axis = v / dist[..., None]
    s = np.minimum(radii[None, :] / dist, 1.0)                   # sin(alpha)
    cos_a = np.sqrt(1.0 - s * s)
    omc = s * s / (1.0 + cos_a)                                  # 1 - cos(alpha), no cancellation
    omega = 2 * np.pi * omc
    if n is None:
        w = omega
    else:
        # The largest emission cosine inside the cone: cos(max(theta_c - alpha, 0)), 0 when the
        # whole cone lies below the horizon (no photon could leave toward it).
        theta_c = np.arccos(np.clip(np.einsum("mjk,mk->mj", axis, n), -1.0, 1.0))
        gap = np.maximum(theta_c - np.arcsin(s), 0.0)
        w = omega * np.where(gap < np.pi / 2, np.cos(gap), 0.0)
    W = w.sum(axis=1)
    alive = projected & (W > 0)
    cdf = np.cumsum(w, axis=1) / np.where(W > 0, W, 1.0)[:, None]
    cdf[:, -1] = 1.0
    j = np.minimum((u_choice[:, None] >= cdf).sum(axis=1), J - 1)
    rows = np.arange(m)
    lo = np.where(j > 0, cdf[rows, np.maximum(j - 1, 0)], 0.0)
    share = cdf[rows, j] - lo
    u1 = np.clip((u_choice - lo) / np.where(share > 0, share, 1.0), 0.0, 1.0)
    cos_t = 1.0 - u1 * omc[rows, j]
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t * cos_t))
    phi = 2 * np.pi * u_phi
    local = np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], axis=1)
    d = to_world(local, axis[rows, j])
    # q(d): the mixture over every cone that contains d (the chosen one always does).
    inside = np.einsum("mjk,mk->mj", axis, d) >= cos_a - 1e-12
    inside[rows, j] = True
    q = (np.where(inside, w / np.where(omega > 0, omega, 1.0), 0.0)).sum(axis=1) / np.where(W > 0, W, 1.0)
    p = np.maximum(np.einsum("ij,ij->i", d, n), 0.0) / np.pi if n is not None else np.full(m, 1 / (4 * np.pi))
    factor = np.where(alive, p / np.where(q > 0, q, 1.0), 0.0)
    factor[~projected] = 1.0
    return d, factor, projected
