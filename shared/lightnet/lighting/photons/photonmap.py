"""`photonmap`: caustic and global photon maps (Jensen 1996), shot in fixed chunks.

setup() shoots ``photons`` photons from the lights and builds a kd-tree over the stored ones;
compute() is the density estimate of reflected radiance at each request. Shooting follows the
facade's setup protocol: chunk i traces photons [i * chunk_size, (i + 1) * chunk_size), every
random number keyed by the photon's global index, so one thread, a thread pool or a cluster of
replicas merging chunks in index order all build the identical map. With ``precompute``,
irradiance is also estimated at every n-th stored photon (Christensen 1999) and compute() reads
the nearest such site instead of gathering k photons; those estimates are a second setup round
(more_setup()): tasks of fixed 8192-site slices, assembled in index order by its finish_setup(). A caustic map in a scene
with no mirror or glass is empty whatever is traced, so it declares no setup tasks at all; in
other scenes its photons are aimed at the mirrors and glass (projection maps,
projection.py). Radii are lengths relative to the scene (lengths.py); an empty map or a
radius unfit for the photon density or the scene is reported once per setup (diagnostics.py).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..bundle import RequestBundle
from ..facade import LightOp, Param, at_least, in_range, one_of
from ..diagnostics import OpWarnings
from .kdtree_estimate import _SLICE as SITE_SLICE, FILTERS, PhotonMap, PrecomputedIrradiance
from ..lengths import LENGTH_TYPES, density_factor, describe_length, length_check, resolve_length, scene_length
from .projection import specular_bounds
from .shards import ShardedPhotonMap, Sharding
from .tracing import CAUSTIC, GLOBAL, can_store, empty_result, result_keys, trace_photons
from ..registry import register
from ...cpuclock import counted

MAPS = (CAUSTIC, GLOBAL)
# Memory estimate (network/memory.py): bytes per photon and per neighbour, calibrated on the
# Cornell box with bench/memory_estimate.py.
PHOTON_STORED_BYTES = 160   # per stored photon: map arrays, kd-tree, the merge's copies
PHOTON_TRACED_BYTES = 512   # per photon in flight in a setup chunk
NEIGHBOUR_BYTES = 64        # per (row, neighbour) pair of a kd-tree query batch
QUERY_BATCH = 8192          # kd-tree queries run in batches of this many rows (kdtree_estimate)
SPARSE_FRACTION = 0.5   # warn when more than this share of lookups holds fewer than k/4 photons
WIDE_FRACTION = 0.1     # warn when max_radius exceeds this share of the scene's diagonal


class PhotonMapOp(LightOp):
    """Reflected radiance from a photon map: the caustic map (L S+ D) or the global map (every
    diffuse hit, or only indirect ones with ``exclude_direct``), estimated from the k nearest photons."""

    PARAMS = {
        "map": Param(str, GLOBAL, "`caustic`: photons at the first diffuse hit after one or more specular bounces "
                     "(L S+ D); `global`: at every diffuse hit", one_of(MAPS)),
        "exclude_direct": Param(bool, False, "global map only: skip each photon's first diffuse hit (L S* D), so the "
                                "map holds paths with two or more diffuse vertices and sums with `direct` + a "
                                "caustic map without double counting"),
        "photons": Param(int, 200_000, "photons shot (not stored)", in_range(1, 1 << 32)),
        "k": Param(int, 100, "nearest photons per estimate", in_range(1, 10_000)),
        "max_radius": Param(LENGTH_TYPES, scene_length(0.03), "search radius bound: `{scene: f}` (fraction of the "
                            "scene's bounding-box diagonal), `{photons: c}` (c times the median radius holding k "
                            "photons around the stored photons), `{world: x}` or a bare number (world units); with "
                            "fewer than k photons inside, r = max_radius", length_check(allow_photons=True)),
        "filter": Param(str, "cone", "density kernel, each normalized over the disc", one_of(FILTERS)),
        "cone_k": Param(float, 1.1, "cone filter constant (Jensen's k)", at_least(1.0)),
        "chunk_size": Param(int, 65_536, "photons per setup task; the map does not depend on it",
                            in_range(1, 1 << 22)),
        "max_bounces": Param(int, 64, "hard cap on surface hits per photon (roulette ends paths long before)",
                             in_range(1, 4096)),
        "setup_threads": Param(int, 0, "threads shooting chunks in `setup()` and precomputing irradiance in "
                               "`finish_setup()` (0: all cores)", in_range(0, 256)),
        "precompute": Param(bool, False, "precompute irradiance at a subset of the stored photons; lookups read "
                            "the nearest agreeing site (Christensen 1999)"),
        "precompute_stride": Param(int, 4, "with `precompute`: every n-th stored photon is a site (estimated "
                                   "from the others)", in_range(2, 1 << 20)),
        "projection": Param(bool, True, "caustic map: shoot only toward mirror and glass objects (Jensen's "
                            "projection maps; power scaled so the map stays unbiased); ignored by the global map"),
    }

    READS = ("position", "normal", "material")
    LIBRARY_MATERIALS = False   # diffuse, mirror and glass only (docs/materials.md)

    @classmethod
    def reads_for(cls, scene) -> tuple[str, ...]:
        """READS, and ``uv`` where the scene has textures (drawn at the request point)."""
        return cls.READS + ("uv",) if getattr(scene, "has_textures", False) else cls.READS

    def __init__(self, scene, params, inputs, ctx):
        super().__init__(scene, params, inputs, ctx)
        if self.params["exclude_direct"] and self.params["map"] == CAUSTIC:
            raise ValueError("exclude_direct applies to the global map only (a caustic map has no direct photons)")
        # Lengths in world units, resolved once against this scene; {photons: c} once the map exists.
        radius = self.params["max_radius"]
        self.radius_factor = density_factor(radius)
        self.max_radius = (WIDE_FRACTION * scene.extent if self.radius_factor is not None
                           else resolve_length(radius, scene))
        # Caustic photons aimed at the specular objects' bounding spheres (projection.py).
        self.toward = specular_bounds(scene) if self.params["map"] == CAUSTIC and self.params["projection"] else None
        self.map: PhotonMap | ShardedPhotonMap | None = None
        self.sharding = Sharding()   # one shard: the plain map (use_shards)
        self.precomputed: PrecomputedIrradiance | None = None
        self._pending: PrecomputedIrradiance | None = None   # between the two setup rounds
        self.warnings = OpWarnings("photonmap", self.name)
        self.stats: dict[str, float] = {}

    def _threads(self, n: int) -> int:
        return max(1, min(self.params["setup_threads"] or os.cpu_count() or 1, n))

    def use_shards(self, sharding: Sharding) -> None:
        """Hold the map as ``sharding.count`` shards (shards.py), before setup: the shooting is
        unchanged, ``finish_setup`` splits the stored photons and keeps this process's shards; every
        lookup gives the unsharded map's bits. Not with ``precompute`` (not built for shards)."""
        if sharding.count > 1 and self.params["precompute"]:
            raise ValueError(f"photonmap {self.name!r}: shards {sharding.count} with precompute: true is not "
                             "supported (the precomputed sites are not sharded yet)")
        self.sharding = sharding

    def streams_setup(self) -> bool:
        """Whether ``finish_setup`` reads its shooting results one at a time (any sequence will do,
        read twice): a map keeping one shard of several (``Sharding.build``), so a cluster's fan-out
        hands it results decoded as they are read, never all at once (distribution/fanout.py)."""
        return self.sharding.count > 1 and self.sharding.mine is not None and self._pending is None

    # Setup protocol ---------------------------------------------------------------------------

    def setup_tasks(self) -> int:
        """ceil(photons / chunk_size); 0 when the map is empty whatever is traced (a caustic map in
        a scene with no mirror or glass), so nothing is shot at all. In the precomputation's round
        (after the shooting's finish_setup, while ``more_setup()``): its slices of sites."""
        if self._pending is not None:
            return self._pending.slices()
        return self._chunks()

    def _chunks(self) -> int:
        if not can_store(self.scene, self.params["map"]):
            return 0
        n, c = self.params["photons"], self.params["chunk_size"]
        return -(-n // c)

    def run_setup_task(self, index: int) -> dict[str, np.ndarray]:
        """Trace chunk ``index``: photons [index * chunk_size, ...) of the whole map; in the
        precomputation's round, the values of slice ``index`` of the sites."""
        if self._pending is not None:
            return {"flux": self._pending.estimate(index)}
        n, c = self.params["photons"], self.params["chunk_size"]
        if not 0 <= index < self.setup_tasks():
            raise IndexError(f"setup task {index} out of range 0..{self.setup_tasks() - 1}")
        first = index * c
        return trace_photons(self.scene, self.key, first, min(c, n - first), n, self.params["map"],
                             self.params["exclude_direct"], self.params["max_bounces"],
                             with_normal=self.params["precompute"], toward=self.toward)

    def finish_setup(self, results: list[dict[str, np.ndarray]]) -> None:
        """Concatenate chunk results in index order and build the map (with ``precompute``: cut
        the sites and build the tree of the rest; their values are the next round, ``more_setup``);
        in the precomputation's round, take every slice's values in index order."""
        if len(results) != self.setup_tasks():
            raise ValueError(f"finish_setup: {len(results)} results for {self.setup_tasks()} tasks")
        if self._pending is not None:
            pre, self._pending = self._pending, None
            pre.finish([np.asarray(r["flux"]) for r in results])
            self.precomputed = pre
            self._diagnose(None)
            return
        p = self.params
        parts = results or [empty_result(p["precompute"])]
        cat = {}
        if self.sharding.count > 1:
            # this process's shard gathered from the chunks: the whole map is never concatenated
            self.map = self.sharding.build(parts)
        else:
            cat = {k: np.concatenate([np.asarray(r[k], dtype=np.float32).reshape(-1, 3) for r in parts])
                   for k in result_keys(p["precompute"])}
            self.map = PhotonMap(cat["position"], cat["direction"], cat["power"])
        probe = None
        if self.radius_factor is not None and len(self.map) > 1:
            # The radius that holds k photons at the median stored photon (deterministic probes).
            probe = self.map.probe_distances(p["k"])
            r_k = probe[:, p["k"] - 1]
            r_k = r_k[np.isfinite(r_k)]
            if len(r_k):
                self.max_radius = self.radius_factor * float(np.median(r_k))
        self.precomputed = None
        if p["precompute"] and len(self.map):
            self._pending = PrecomputedIrradiance.begun(self.map, cat["normal"], p["precompute_stride"], p["k"],
                                                        self.max_radius, p["filter"], p["cone_k"])
        else:
            self._diagnose(probe)

    def more_setup(self) -> bool:
        """After the shooting's ``finish_setup`` with ``precompute``: True, the sites' values follow
        as a round of tasks (``setup_tasks()`` counts its slices)."""
        return self._pending is not None

    def _diagnose(self, probe: np.ndarray | None) -> None:
        """Stats of the map (shot, stored, photons per lookup) and the warnings of the module doc
        of diagnostics.py: an empty map, a radius too small for the photon density, or one wider
        than a tenth of the scene. Said once per setup. ``probe``: the map's probe distances, when
        sizing the radius already searched them on the map the lookups search."""
        p, sc = self.params, self.scene
        self.warnings.reset()
        shot = p["photons"] if self._chunks() else 0
        stored = len(self.map)
        self.stats = {"photons_shot": shot, "photons_stored": stored,
                      "stored_per_shot": stored / shot if shot else 0.0}
        what = "caustic map (L S+ D)" if p["map"] == CAUSTIC else "global map"
        mats = getattr(sc, "materials", None)
        if p["map"] != CAUSTIC and getattr(mats, "has_textures", False):
            named = [n for n, t in zip(mats.names, mats.texture) if t >= 0]
            self.warnings.warn("texture", f"photons of the global map scatter off textured materials "
                               f"({', '.join(repr(n) for n in named[:4])}) with each texture's mean colour; the "
                               "request point draws the texture (docs/materials.md)")
        if getattr(sc, "has_shading_normals", False) and shot:
            self.warnings.warn("shading-normals", f"the {what}'s photons scatter and are gathered with face "
                               "normals; the scene's shading normals are not used by this op (docs/materials.md)")
        if not shot:
            self.warnings.warn("empty", f"the {what} is empty: the scene has no mirror or glass material, so "
                               "no light reaches a diffuse surface through one; the node adds nothing")
        elif not stored:
            self.warnings.warn("empty", f"the {what} is empty: none of the {shot} photons shot was stored; "
                               "the node adds nothing")
        self.stats["max_radius"] = self.max_radius
        if self.max_radius > WIDE_FRACTION * sc.extent:
            self.warnings.warn("wide", f"max_radius {describe_length(self.max_radius, sc)} is wider than a "
                               "tenth of the scene: where photons are sparse, estimates blur light across "
                               "surfaces; give it relative to the scene, e.g. {scene: 0.02}")
        if stored:
            # The map the lookups search: with precomputed irradiance, the photons that are not sites.
            m = self.precomputed.rest if self.precomputed is not None else self.map
            inside, r_k = m.probe_density(p["k"], self.max_radius, distances=probe)
            sparse = float(np.mean(inside < p["k"] / 4)) if len(inside) else 1.0
            self.stats.update(probe_sparse_fraction=sparse,
                              probe_median_photons=float(np.median(inside)) if len(inside) else 0.0,
                              probe_median_radius_k=float(np.median(r_k)) if len(r_k) else float("inf"))
            if sparse > SPARSE_FRACTION:
                med = np.median(r_k)
                hint = (f"; {{scene: {float(f'{1.5 * med / sc.extent:.2g}')}}} would hold about k at most of them"
                        if np.isfinite(med) else f"; the map holds fewer than k = {p['k']} photons")
                self.warnings.warn("sparse", f"max_radius {describe_length(self.max_radius, sc)} holds fewer than "
                                   f"k/4 = {p['k'] / 4:g} photons at {100 * sparse:.0f} % of the stored photons "
                                   f"(median {np.median(inside):.0f}): estimates there are noisy, fixed-radius "
                                   f"ones; raise max_radius or photons{hint}")

    def setup(self) -> None:
        """Shoot all chunks on a thread pool (Embree and numpy release the GIL), merged in order;
        with ``precompute`` then the sites' slices, on a pool too."""
        self._pending = None
        while True:
            n, shooting = self.setup_tasks(), self._pending is None
            stage = self.setup_stage()
            # progress (ctx.progress): photons shot in the shooting round, sites in the precompute's
            total = self.params["photons"] if shooting else len(self._pending.position)
            per = self.params["chunk_size"] if shooting else SITE_SLICE
            if n:   # nothing to shoot (a caustic map with no mirror or glass): nothing to report
                self.report_setup(stage, 0, total)
            results = []
            with ThreadPoolExecutor(self._threads(n), thread_name_prefix=f"photons-{self.name}") as pool:
                for i, part in enumerate(pool.map(counted(self.run_setup_task), range(n))):   # in index order
                    results.append(part)
                    self.report_setup(stage, min((i + 1) * per, total), total)
            if shooting and n:
                self.report_setup(f"{self.params['map']} map kd-tree", 0, 1)
            self.finish_setup(results)
            if shooting and n:
                self.report_setup(f"{self.params['map']} map kd-tree", 1, 1)
            if not self.more_setup():
                return

    def setup_stage(self) -> str:
        """"global photons" / "caustic photons" while shooting; "global map irradiance" in the
        precomputation's round."""
        return f"{self.params['map']} " + ("map irradiance" if self._pending is not None else "photons")

    # Serving ----------------------------------------------------------------------------------

    def compute(self, requests: RequestBundle) -> np.ndarray:
        if self.map is None:
            raise RuntimeError(f"photonmap {self.name!r}: compute() before setup()")
        p = self.params
        if not len(self.map):
            return np.zeros((len(requests), 3))
        pos, nrm = requests.position, requests.normal
        if self.precomputed is None:
            flux = self.map.flux_density(pos, nrm, p["k"], self.max_radius, p["filter"], p["cone_k"])
        else:
            flux, ok = self.precomputed.lookup(pos, nrm)
            miss = np.nonzero(~ok)[0]
            if len(miss):   # no site nearby faces the same way: the sites' estimator, here
                flux[miss] = self.precomputed.rest.flux_density(pos[miss], nrm[miss], p["k"], self.max_radius,
                                                                p["filter"], p["cone_k"])
        return self.scene.materials.albedo_at(requests.material, requests.uv) / np.pi * flux

    # Sizing ------------------------------------------------------------------------------------

    @classmethod
    def memory_estimate(cls, params, scene, rows, threads):
        """The stored map, the chunks being traced at once, and each thread's neighbour lists."""
        p = params
        if p.get("map") == "caustic":
            stored = 1.0  # a caustic path ends at its first diffuse hit
        else:
            # Russian roulette by albedo: a photon makes about 1 / (1 - albedo) diffuse hits.
            albedo = float(np.max(scene.materials.albedo, initial=0.0)) if hasattr(scene, "materials") else 0.9
            stored = min(float(p["max_bounces"]), 1.0 / (1.0 - min(albedo, 0.95)))
        chunk = min(p["chunk_size"], p["photons"])
        t = min(threads if not p["setup_threads"] else p["setup_threads"], -(-p["photons"] // chunk))
        return [("photons", p["photons"] * stored * PHOTON_STORED_BYTES, f"{p['photons']:.3g} photons"),
                ("chunk_size", chunk * PHOTON_TRACED_BYTES * t, f"{t} chunk(s) of {chunk} photons in flight"),
                ("k", min(rows, QUERY_BATCH) * p["k"] * NEIGHBOUR_BYTES * threads,
                 f"k = {p['k']} neighbours per row")]


register("photonmap")(PhotonMapOp)
