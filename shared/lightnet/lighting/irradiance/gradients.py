"""`irradiance_gradients`: Ward & Heckbert (1992) irradiance caching with rotational and translational
gradients; the light arriving along each hemisphere ray is asked of the node's input.

Determinism guarantee (docs/irradiance-gradients.md): the cache is built once, in ``setup()``,
from a fixed seeded set of camera first hits visited in pixel order, and then frozen. ``compute``
only reads it; a request the frozen cache does not cover (rare) gets a deterministic fallback:
interpolation with a relaxed threshold (2a), else a private record computed at the request
itself, keyed by the request's sample_id and never inserted. So every request's result is a pure
function of (scene, params, seed, request): the same whatever the tiling, thread count, order or
machine that serves it.
"""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ...sampling.rng import mix64, uniforms
from ...sampling.warp import cosine_hemisphere, to_world
from ..bundle import RequestBundle
from ..chains import follow_specular
from ..diagnostics import OpWarnings
from ..facade import LightOp, Param, in_range, positive
from .records import RecordIndex, Records, record_estimates, stratified_directions
from ..lengths import LENGTH_TYPES, length_check, resolve_length, scene_length
from ..registry import register
from ...cpuclock import counted

# Hemisphere rays are named by ids that never collide with camera sample ids (small integers):
# bit 62 marks a cache record's ray, bit 61 in addition a fallback record's.
RECORD_BIT = np.uint64(1 << 62)
FALLBACK_BIT = np.uint64(1 << 61)
_FALLBACK_MASK = np.uint64((1 << 40) - 1)
# Final-gather rays (render phase, ``final_gather`` > 0) set bit 60 alone: (hash of the request's
# sample id) x k + ray, so they collide neither with camera ids nor with record rays.
GATHER_BIT = np.uint64(1 << 60)
_GATHER_MASK = np.uint64((1 << 52) - 1)
GATHER_RAYS = 1 << 16   # gather rays per input call: a bundle's requests go in pieces of this many rays

DIM_JITTER = 0          # + 0, 1: stratum jitter of a hemisphere ray, pixel jitter of a pre-pass ray
DIM_FRESNEL = 2         # + specular depth: Fresnel choice along a chain (lighting/chains.py)
RELAXED = 2.0           # render-phase fallback: interpolation with threshold RELAXED * a
MAX_FILL_ITERATIONS = 64
PREPASS_STAGE = "irradiance cache pre-pass"   # the stages this op reports to ctx.progress
CACHE_STAGE = "irradiance cache points covered"
TASK_RECORDS = 32       # a cluster's fill round is cut into tasks of at least this many records,
MAX_ROUND_TASKS = 64    # and at most this many tasks (the cut does not change the records)
# Memory estimate (network/memory.py), calibrated on the Cornell box with bench/memory_estimate.py.
RECORD_BYTES = 400          # per irradiance record (and per prepass point)
HEMISPHERE_RAY_BYTES = 400  # per hemisphere ray of a record batch (its bundle and radiance)


LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def luminance(rgb: np.ndarray) -> np.ndarray:
    """Rec. 709 luminance of each row, element by element: a BLAS product (``rgb @ LUMINANCE``)
    may round a row differently depending on where it sits in the matrix and how many rows there
    are, and setup computes records in chunks split by ``setup_threads`` (all cores by default), so
    the gradient limit's R, and with it the cache, would differ between machines with different
    core counts."""
    return rgb[:, 0] * LUMINANCE[0] + rgb[:, 1] * LUMINANCE[1] + rgb[:, 2] * LUMINANCE[2]


class IrradianceGradients(LightOp):
    """Irradiance cache with gradients; outgoing radiance albedo / pi * E(P) at diffuse requests.

    Records come from one stratified, cosine-distributed hemisphere of M x N rays; the radiance
    along each ray is ``inputs[0].compute`` at the ray's diffuse hit (through mirror/glass chains),
    one bundle per batch of records. The cache is filled in ``setup()`` (see the module doc).
    """

    PARAMS = {
        "a": Param(float, 0.15, "error threshold: record i counts at P where "
                   "w_i = 1 / (|P - P_i| / R_i + sqrt(1 - N . N_i)) > 1/a", positive),
        "M": Param(int, 12, "theta strata of a record's hemisphere (cosine distributed)", in_range(1, 256)),
        "N": Param(int, 36, "phi strata (Ward & Heckbert: about pi * M); a record costs M x N rays", in_range(3, 1024)),
        "min_spacing": Param(LENGTH_TYPES, scene_length(0.005), "lower clamp of R_i: `{scene: f}` (fraction of the "
                             "scene's diagonal), `{world: x}` or a bare number (world units)", length_check()),
        "max_spacing": Param(LENGTH_TYPES, scene_length(0.15), "upper clamp of R_i (a length, as `min_spacing`)",
                             length_check()),
        "prepass_spp": Param(int, 1, "seeded camera first hits per pixel that place the records", in_range(1, 64)),
        "batch_rays": Param(int, 1 << 18, "hemisphere rays per input bundle", in_range(1024, 1 << 24)),
        "gradient_limit": Param(bool, False, "bound each record's R by its gradient, R <= E / |grad E| "
                                "(irradiance may change by at most its own value over R; gi.yaml: on)"),
        "neighbour_clamp": Param(bool, False, "clamp each new record's R by earlier records, "
                                 "R_i <= R_j + |P_i - P_j| (Krivanek et al. 2006)"),
        "setup_threads": Param(int, 0, "threads computing record batches in setup (0: all cores)", in_range(0, 256)),
        "final_gather": Param(int, 0, "gather rays per request in the render; 0: the cache is interpolated at the "
                              "request; k > 0: k cosine rays from each request, whose diffuse hits send the sum of "
                              "inputs 2 and 3 (direct light, caustics) plus albedo / pi x the cache's irradiance, "
                              "or with one input that input's answer, so the error falls with spp (gi.yaml: 4)",
                              in_range(0, 64)),
    }
    INPUTS = (1, 3)
    READS = ("position", "normal", "material", "sample_id")   # its inputs get bundles of its own rays

    @classmethod
    def reads_for(cls, scene) -> tuple[str, ...]:
        """READS, and ``uv`` where the scene has textures (drawn at the request point)."""
        return cls.READS + ("uv",) if getattr(scene, "has_textures", False) else cls.READS
    LIBRARY_MATERIALS = False   # diffuse, mirror and glass only (docs/materials.md)

    def __init__(self, scene, params, inputs, ctx):
        super().__init__(scene, params, inputs, ctx)
        p = self.params
        self.warnings = OpWarnings("irradiance_gradients", self.name)
        if getattr(scene, "has_shading_normals", False):
            # Its records' hemispheres and rotation gradients stand on the geometric normal; its
            # inputs (the gathers' hits) shade with the shading normals (docs/materials.md).
            self.warnings.warn("shading-normals", "the irradiance cache's records use face normals (the "
                               "scene's shading normals are drawn by its inputs at the gathered hits, not "
                               "at the request point; docs/materials.md)")
        self.a = p["a"]
        self.M, self.N = p["M"], p["N"]
        self.min_spacing = resolve_length(p["min_spacing"], scene)
        # Records with a very large R dominate Ward's weights far into darker corners (a +2-3 %
        # bias of the Cornell box's indirect light at 25 %); 15 % halves it.
        self.max_spacing = resolve_length(p["max_spacing"], scene)
        if self.min_spacing > self.max_spacing:
            raise ValueError(f"min_spacing {self.min_spacing} > max_spacing {self.max_spacing}")
        self.setup_threads = p["setup_threads"] or (os.cpu_count() or 1)
        self.gather_k = p["final_gather"]
        if len(inputs) > 1 and not self.gather_k:
            raise ValueError("final_gather: inputs 2 and 3 (the direct light at final-gather hits) need final_gather > 0")
        # With final gathering and no direct-light inputs, the hits ask input 1 itself (a photon
        # map's final gather): the op keeps no records at all.
        self.uses_cache = not self.gather_k or len(inputs) > 1
        self.cache = RecordIndex(self.a)
        self.stats: dict[str, float] = {}
        self._ready = False
        self._lock = threading.Lock()

    # --- records ------------------------------------------------------------------------------

    def make_records(self, position: np.ndarray, normal: np.ndarray, ray_base: np.ndarray) -> Records:
        """Records at (position, normal); ray j*N+k of row i is named ray_base[i] + j*N + k.

        Work is cut into bundles of about ``batch_rays`` rays, each one call of the input; the
        pieces are independent, so they may run on threads without changing any result.
        """
        B = len(position)
        if B == 0:
            return Records.empty()
        # At least one piece per setup thread, so a small batch still keeps every core busy.
        pieces = max(-(-B * self.M * self.N // self.params["batch_rays"]), min(self.setup_threads, -(-B // 64)))
        per = -(-B // pieces)
        chunks = [slice(i, min(i + per, B)) for i in range(0, B, per)]
        if len(chunks) > 1 and self.setup_threads > 1:
            with ThreadPoolExecutor(min(self.setup_threads, len(chunks))) as pool:
                parts = list(pool.map(counted(lambda s: self._records_chunk(position[s], normal[s], ray_base[s])), chunks))
        else:
            parts = [self._records_chunk(position[s], normal[s], ray_base[s]) for s in chunks]
        return Records.concat(parts)

    def _records_chunk(self, position, normal, ray_base) -> Records:
        M, N = self.M, self.N
        B = len(position)
        ray_id = (ray_base[:, None] + np.arange(M * N, dtype=np.uint64)[None, :]).reshape(B, M, N)
        u = uniforms(self.key, ray_id.ravel(), DIM_JITTER, 2)
        d, cos_t, sin_t = stratified_directions(normal, u[:, 0].reshape(B, M, N), u[:, 1].reshape(B, M, N), M, N)
        L, dist = self.incident(np.repeat(position, M * N, axis=0), np.repeat(normal, M * N, axis=0),
                                d.reshape(-1, 3), ray_id.ravel())
        E, R, gr, gt = record_estimates(normal, d, cos_t, sin_t, L.reshape(B, M, N, 3), dist.reshape(B, M, N))
        R = np.clip(R, self.min_spacing, self.max_spacing)
        if self.params["gradient_limit"]:
            # Where irradiance changes fast the record's R must be small whatever the geometry says:
            # the harmonic mean distance alone left record-sized blotches (issue 13, item 6).
            g = np.linalg.norm(np.einsum("c,bcx->bx", LUMINANCE, gt), axis=1)
            e = luminance(E)
            with np.errstate(divide="ignore", invalid="ignore"):
                R = np.where(g > 0, np.minimum(R, e / g), R)
            R = np.maximum(R, self.min_spacing)
        return Records(position.copy(), normal.copy(), E, R, gr, gt)

    def incident(self, p: np.ndarray, n: np.ndarray, d: np.ndarray,
                 ray_id: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Radiance arriving at p from direction d (toward -d), and the distance to the first surface.

        Emission reached by the rays is left out on purpose: the camera sees emitters and the
        input's direct light covers them at every diffuse hit; counting them again would double it.
        """
        hits = follow_specular(self.scene, self.key, self.scene.offset(p, n, d), d, ray_id, DIM_FRESNEL)
        L = np.zeros((len(p), 3))
        if len(hits):
            # One call for the whole batch: the input may be remote, so never per ray.
            np.add.at(L, hits.ray, hits.weight * self.inputs[0].compute(hits.bundle()))
        return L, hits.first_t

    # --- setup: the deterministic pre-pass ----------------------------------------------------

    def prepass_points(self) -> tuple[np.ndarray, np.ndarray]:
        """Diffuse camera hits of ``prepass_spp`` seeded jittered rays per pixel, in pixel order,
        through mirror/glass chains as the renderer follows them."""
        cam = self.scene.camera
        W, H, S = cam.width, cam.height, self.params["prepass_spp"]
        sid = np.arange(W * H * S, dtype=np.uint64)
        pix = sid // np.uint64(S)
        u = uniforms(self.key, sid, DIM_JITTER, 2)
        px = (pix % np.uint64(W)).astype(np.float64) + u[:, 0]
        py = (pix // np.uint64(W)).astype(np.float64) + u[:, 1]
        origin, direction = cam.generate_rays(px, py)
        hits = follow_specular(self.scene, self.key, origin, direction, sid, DIM_FRESNEL)
        in_pixel_order = np.argsort(hits.ray, kind="stable")
        return hits.position[in_pixel_order], hits.normal[in_pixel_order]

    def fill(self, p: np.ndarray, n: np.ndarray) -> None:
        """Insert records until every point (p, n) is covered, in batches.

        Each iteration picks, among the uncovered points in their given order, sites at least
        ``spacing`` apart (first point per grid cell, then dropping the later of any close pair),
        computes them as one batch and inserts them. The spacing starts at a * max_spacing and
        halves down to a * min_spacing, so open areas get sparse records first and corners fill in
        later; a site is always covered by its own record, so every iteration makes progress.
        """
        self._begin_fill(p, n)
        while len(self._sites):
            self._end_round(self.make_records(*self._round_args(slice(None))))

    # The fill in rounds: one round is one iteration's batch of sites. A round's sites depend on
    # the records of the rounds before, but its records do not depend on each other (each is a
    # pure function of its site and ray ids), so on a cluster a round's batch is cut into setup
    # tasks that the replicas share (setup_tasks / run_setup_task / finish_setup / more_setup);
    # every replica then inserts the same records in the same order, as ``fill`` does.

    def _begin_fill(self, p: np.ndarray, n: np.ndarray) -> None:
        self._fill_p, self._fill_n = p, n
        self._pending = np.arange(len(p))
        self._spacing = self.a * self.max_spacing
        self._it = 0
        self.stats["fill_iterations"] = 0
        self._next_round()

    def _next_round(self) -> None:
        """The next round's sites (indices into the pre-pass points), empty when the fill is done."""
        p, n, pending = self._fill_p, self._fill_n, self._pending
        self._sites = np.zeros(0, dtype=np.int64)
        if len(pending) and self._it < MAX_FILL_ITERATIONS:
            pending = self._pending = pending[~self.cache.covered(p[pending], n[pending])]
            if len(pending):
                self._sites = pending[select_sites(p[pending], n[pending], self._spacing, self.a)]

    def _round_args(self, part: slice) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position, normal, ray base) of the round's sites ``part``; record ids continue the cache's."""
        sites = self._sites
        rid = np.arange(len(self.cache), len(self.cache) + len(sites), dtype=np.uint64)[part]
        return (self._fill_p[sites[part]], self._fill_n[sites[part]], RECORD_BIT | (rid * np.uint64(self.M * self.N)))

    def _end_round(self, recs: Records) -> None:
        if self.params["neighbour_clamp"]:
            recs.R = neighbour_clamped(self.cache.records, recs)
        self.cache.insert(recs)
        self._spacing = max(self.a * self.min_spacing, 0.5 * self._spacing)
        self._it += 1
        self.stats["fill_iterations"] = self._it
        self._next_round()
        # progress (ctx.progress): pre-pass points covered by a record, monotone as records come in
        total = len(self._fill_p)
        self.report_setup(CACHE_STAGE, total if not len(self._sites) else total - len(self._pending), total)

    def _freeze(self, t0: float) -> None:
        self.stats["records"] = len(self.cache)
        # Build both lookup structures now, so the render phase never builds anything.
        if len(self.cache):
            self.cache.tree(self.a)
            self.cache.tree(RELAXED * self.a)
        self.stats["setup_seconds"] = time.perf_counter() - t0
        self._fill_p = self._fill_n = self._pending = None
        self._ready = True

    def _task_slices(self) -> list[slice]:
        # A fixed cut of the round (a function of its size only): enough tasks for many replicas,
        # each large enough that a record batch still makes full input bundles.
        m = len(self._sites)
        per = max(TASK_RECORDS, -(-m // MAX_ROUND_TASKS))
        return [slice(a, min(a + per, m)) for a in range(0, m, per)]

    def setup_tasks(self) -> int:
        """Tasks of the current fill round (the first call runs the pre-pass); 0 once it is done."""
        if self._ready:
            return 0
        if getattr(self, "_fill_p", None) is None:
            self._setup_t0 = time.perf_counter()
            if not self.uses_cache:
                self.setup()
                return 0
            p, n = self.prepass_points()
            self.stats["prepass_points"] = len(p)
            self._begin_fill(p, n)
            if not len(self._sites):
                self._freeze(self._setup_t0)
                return 0
        return len(self._task_slices())

    def run_setup_task(self, index: int) -> dict[str, np.ndarray]:
        """Records of task ``index`` of the current round, as arrays (Records.FIELDS)."""
        cut = self._task_slices()
        if not 0 <= index < len(cut):
            raise IndexError(f"setup task {index} out of range 0..{len(cut) - 1}")
        recs = self.make_records(*self._round_args(cut[index]))
        return {f: getattr(recs, f) for f in Records.FIELDS}

    def finish_setup(self, results: list[dict[str, np.ndarray]]) -> None:
        """Insert the round's records (every task's, in index order) and pick the next round."""
        if len(results) != len(self._task_slices()):
            raise ValueError(f"finish_setup: {len(results)} results for {len(self._task_slices())} tasks")
        self._end_round(Records.concat([Records(*(np.asarray(r[f], dtype=np.float64) for f in Records.FIELDS))
                                        for r in results]))
        if not len(self._sites):
            self._freeze(self._setup_t0)

    def more_setup(self) -> bool:
        """True while the fill has another round (``setup_tasks()`` counts its tasks)."""
        return not self._ready

    def setup(self) -> None:
        if self._ready:   # done already, by the setup tasks' rounds
            return
        t0 = time.perf_counter()
        if not self.uses_cache:
            self.stats["prepass_points"] = 0
            self._freeze(t0)
            return
        self.report_setup(PREPASS_STAGE, 0, 1)
        p, n = self.prepass_points()
        self.stats["prepass_points"] = len(p)
        self.report_setup(PREPASS_STAGE, 1, 1)
        self.report_setup(CACHE_STAGE, 0, len(p))
        self.fill(p, n)
        self._freeze(t0)

    def setup_stage(self) -> str:
        """"irradiance cache round k, n records" (k from 1; the records inserted before the round)
        while the fill runs in rounds."""
        return f"irradiance cache round {getattr(self, '_it', 0) + 1}, {len(self.cache):,} records"

    # --- render phase: read-only ----------------------------------------------------------------

    def irradiance(self, position: np.ndarray, normal: np.ndarray, sample_id: np.ndarray) -> np.ndarray:
        """E(P) from the frozen cache, with the deterministic fallbacks for uncovered points."""
        E, cov = self.cache.interpolate(position, normal)
        miss = np.nonzero(~cov)[0]
        if len(miss):
            E2, cov2 = self.cache.interpolate(position[miss], normal[miss], RELAXED * self.a)
            E[miss[cov2]] = E2[cov2]
            still = miss[~cov2]
            # Statistics only (unlocked, like the tracer's ray count): races may drop counts.
            self.stats["relaxed_lookups"] = self.stats.get("relaxed_lookups", 0) + int(cov2.sum())
            self.stats["fallback_records"] = self.stats.get("fallback_records", 0) + len(still)
            if len(still):
                h = mix64(sample_id[still].astype(np.uint64) ^ np.uint64(0x5DEECE66D)) & _FALLBACK_MASK
                base = RECORD_BIT | FALLBACK_BIT | (h * np.uint64(self.M * self.N))
                E[still] = self.make_records(position[still], normal[still], base).E
        return E

    def compute(self, requests: RequestBundle) -> np.ndarray:
        if not self._ready:
            with self._lock:  # a network calls setup() first; this only guards direct use
                if not self._ready:
                    self.setup()
        if not len(requests):
            return np.zeros((0, 3))
        if self.gather_k:
            # In pieces, so the inputs' bundles (and their memory) stay bounded whatever k; each
            # request's answer depends on it alone, so the cut changes nothing.
            per = max(1, GATHER_RAYS // self.gather_k)
            E = np.concatenate([self.gathered(requests.position[i:i + per], requests.normal[i:i + per],
                                              requests.sample_id[i:i + per])
                                for i in range(0, len(requests), per)])
        else:
            E = self.irradiance(requests.position, requests.normal, requests.sample_id)
        return self.scene.materials.albedo_at(requests.material, requests.uv) / np.pi * E

    def gathered(self, position: np.ndarray, normal: np.ndarray, sample_id: np.ndarray) -> np.ndarray:
        """E(P) by ``final_gather`` cosine rays per request (Jensen's final gather, one bounce
        before the cache): the radiance leaving each ray's diffuse hit Q is the direct light there
        (inputs 2, 3) plus albedo / pi * E_cache(Q), or input 1 where no record covers Q (Q unseen
        by the camera: under objects). Rays are keyed by the request's sample_id, so the result
        is a pure function of the request, and its noise averages out over the pixel's samples:
        the frozen cache's error enters only after a second diffuse bounce (issue 22)."""
        k = self.gather_k
        m = len(position)
        h = mix64(np.asarray(sample_id, dtype=np.uint64) ^ np.uint64(0x2545F4914F6CDD1D)) & _GATHER_MASK
        ray_id = (GATHER_BIT | ((h * np.uint64(k))[:, None] + np.arange(k, dtype=np.uint64)[None, :])).ravel()
        u = uniforms(self.key, ray_id, DIM_JITTER, 2)
        n_rep = np.repeat(normal, k, axis=0)
        d = to_world(cosine_hemisphere(u[:, 0], u[:, 1]), n_rep)
        hits = follow_specular(self.scene, self.key, self.scene.offset(np.repeat(position, k, axis=0), n_rep, d),
                               d, ray_id, DIM_FRESNEL)
        L = np.zeros((m * k, 3))
        if len(hits):
            L[hits.ray] = hits.weight * self.hit_radiance(hits.bundle())
        # Cosine-distributed rays: E = pi / k * sum of the radiance they bring back.
        return np.pi / k * L.reshape(m, k, 3).sum(axis=1)

    def hit_radiance(self, b: RequestBundle) -> np.ndarray:
        """Radiance leaving the gather hits toward the request: one call per input for the bundle."""
        if not self.uses_cache:
            return self.inputs[0].compute(b)
        out = np.zeros((len(b), 3))
        E, cov = self.cache.interpolate(b.position, b.normal)
        # The relaxed lookup as in ``irradiance`` (no private records here: far too many rays).
        out_of_reach = np.nonzero(~cov)[0]
        if len(out_of_reach):
            E_r, cov_r = self.cache.interpolate(b.position[out_of_reach], b.normal[out_of_reach], RELAXED * self.a)
            E[out_of_reach] = np.where(cov_r[:, None], E_r, E[out_of_reach])
            cov[out_of_reach] = cov_r
        hit = np.nonzero(cov)[0]
        if len(hit):
            sub = b.subset(hit)
            L = self.scene.materials.albedo_at(sub.material, sub.uv) / np.pi * E[hit]
            for op in self.inputs[1:]:
                L = L + op.compute(sub)
            out[hit] = L
        rest = np.nonzero(~cov)[0]
        if len(rest):
            out[rest] = self.inputs[0].compute(b.subset(rest))
        return out

    # --- sizing ---------------------------------------------------------------------------------

    @classmethod
    def memory_estimate(cls, params, scene, rows, threads):
        """The prepass points (records at most as many), and the hemisphere batches in flight."""
        p = params
        cam = getattr(scene, "camera", None)
        pixels = cam.width * cam.height if cam is not None else 1 << 20
        t = p["setup_threads"] or threads
        batch = max(p["batch_rays"], p["M"] * p["N"])
        out = [("prepass_spp", pixels * p["prepass_spp"] * RECORD_BYTES,
                f"{p['prepass_spp']} prepass points per pixel"),
               ("batch_rays", batch * HEMISPHERE_RAY_BYTES * t, f"{t} batch(es) of {batch} hemisphere rays")]
        if p["final_gather"]:
            # In the render, each of ``threads`` bundles makes k gather rays a row, GATHER_RAYS at a time.
            g = min(rows * p["final_gather"], GATHER_RAYS)
            out.append(("final_gather", g * HEMISPHERE_RAY_BYTES * threads, f"{threads} piece(s) of {g} gather rays"))
        return out

    @classmethod
    def input_rows(cls, params, bundle_rows):
        """Its own bundles: one per batch of records, ``batch_rays`` rays (a whole record at least),
        and in the render ``final_gather`` rays per request, at most GATHER_RAYS at a time."""
        gather = min(bundle_rows * params["final_gather"], GATHER_RAYS)
        return max(bundle_rows, gather, params["batch_rays"], params["M"] * params["N"])


def neighbour_clamped(old: Records, new: Records) -> np.ndarray:
    """New records' R clamped by the triangle inequality against every record inserted before
    them: R_i <= R_j + |P_i - P_j| (Krivanek et al. 2006), so radii cannot jump between neighbours."""
    from scipy.spatial import cKDTree

    P = np.concatenate([old.position, new.position])
    R = np.concatenate([old.R, new.R])
    m = len(old)
    out = new.R.copy()
    if len(P) < 2:
        return out
    tree = cKDTree(P)
    # In insertion order, each against the clamped radii before it: then R_i <= R_j + |P_i - P_j|
    # holds for every j inserted before i. (A loop over one round's new records, a few hundred.)
    for i, (pi, ri) in enumerate(zip(new.position, new.R)):
        js = np.array(tree.query_ball_point(pi, ri), dtype=np.int64)
        js = js[js < m + i]
        if len(js):
            out[i] = min(ri, float((R[js] + np.linalg.norm(P[js] - pi, axis=1)).min()))
            R[m + i] = out[i]
    return out


def select_sites(p: np.ndarray, n: np.ndarray, spacing: float, a: float) -> np.ndarray:
    """Indices (increasing) of points no two of which lie within ``spacing`` with similar normals.

    Deterministic for a given order: first point per (grid cell, normal octant), then of every
    conflicting pair among those the later one is dropped. Points whose normals differ by more
    than the threshold never conflict, since a record at one would not cover the other.
    """
    if not len(p):
        return np.zeros(0, dtype=np.int64)
    cell = np.floor((p - p.min(axis=0)) / spacing).astype(np.int64)
    span = cell.max(axis=0) + 1
    octant = (n > 0).astype(np.int64) @ np.array([1, 2, 4])
    # One integer per (cell, octant): a 1-D unique is much faster than np.unique(axis=0).
    key = ((cell[:, 0] * span[1] + cell[:, 1]) * span[2] + cell[:, 2]) * 8 + octant
    _, first = np.unique(key, return_index=True)
    first = np.sort(first)
    if len(first) < 2:
        return first
    # scipy loads here, not at import: a render whose network has no irradiance cache never pays
    # for it (~0.2 s of a 1-spp render's whole process, docs/performance.md).
    from scipy.spatial import cKDTree

    pairs = cKDTree(p[first]).query_pairs(spacing, output_type="ndarray")
    if len(pairs):
        i, j = pairs.min(axis=1), pairs.max(axis=1)
        similar = np.sqrt(np.maximum(0.0, 1.0 - np.einsum("ij,ij->i", n[first[i]], n[first[j]]))) < a
        drop = np.zeros(len(first), dtype=bool)
        drop[j[similar]] = True
        first = first[~drop]
    return first


register("irradiance_gradients")(IrradianceGradients)
