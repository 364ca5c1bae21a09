"""A stored photon map and its density estimate (the k nearest photons, by the jitted kd-tree of
knn.py), and irradiance precomputed at a subset of its photons (Christensen 1999)."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ...cpuclock import counted
from .knn import BOX, CONE, EPANECHNIKOV, PhotonTree

FILTER_CODES = {"box": BOX, "cone": CONE, "epanechnikov": EPANECHNIKOV}   # the op's param checks the name
FILTERS = tuple(FILTER_CODES)


class PhotonMap:
    """Photons (position, travel direction, RGB power) and a kd-tree over their positions."""

    def __init__(self, position: np.ndarray, direction: np.ndarray, power: np.ndarray):
        self.position = np.ascontiguousarray(np.asarray(position, dtype=np.float64).reshape(-1, 3))
        # Direction and power side by side: a lookup reads each neighbour's 6 floats in one go.
        self._dir_pow = np.hstack([np.asarray(direction, dtype=np.float32).reshape(-1, 3),
                                   np.asarray(power, dtype=np.float32).reshape(-1, 3)])
        self.direction = self._dir_pow[:, :3]
        self.power = self._dir_pow[:, 3:]
        self._tree: PhotonTree | None = None
        self._lock = threading.Lock()

    @property
    def tree(self) -> PhotonTree | None:
        """The kd-tree (photons copied into tree order), built on first use: a map whose lookups
        are all answered from precomputed irradiance needs it only for ``probe_distances`` (which
        sizes a ``{photons: c}`` radius) and ``nbytes``. Deterministic for the same input order."""
        if self._tree is None and len(self.position):
            with self._lock:
                if self._tree is None:
                    self._tree = PhotonTree(self.position, self._dir_pow)
        return self._tree

    def __len__(self) -> int:
        return len(self.position)

    def nbytes(self) -> int:
        """Bytes held per map: points, directions, powers and the tree (its copy of them in tree
        order, the permutation and the node table); builds the tree."""
        n = self.position.nbytes + self._dir_pow.nbytes
        if self.tree is not None:
            n += self.tree.nbytes()
        return n

    def probe_distances(self, k: int, probes: int = 2048) -> np.ndarray:
        """(n, k): at up to ``probes`` stored photons (evenly spaced in the canonical order, so the
        same every time), the distances to their k nearest other photons, unbounded (inf where the
        map has fewer). The photons are where the map's light is, so these are the lookups that
        matter. Builds the tree."""
        m = len(self)
        if m < 2:
            return np.full((m, k), np.inf)
        at = np.unique(np.linspace(0, m - 1, min(probes, m)).astype(np.int64))
        return self.tree.kth_distance(self.position[at], k, skip_zero=True)[0]

    def probe_density(self, k: int, max_radius: float, probes: int = 2048,
                      distances: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """At the probes of ``probe_distances`` (or its result, passed as ``distances``, which do
        not depend on ``max_radius``): how many other photons lie within ``max_radius``, and the
        distance that holds k of them."""
        dist = self.probe_distances(k, probes) if distances is None else distances
        return (dist <= max_radius).sum(axis=1), dist[:, k - 1]

    def flux_density(self, p: np.ndarray, n: np.ndarray, k: int, max_radius: float,
                     filter: str = "cone", cone_k: float = 1.1, counts: bool = False):
        """Filtered incident flux per unit area, (len(p), 3): sum of w_i * power_i / (pi r^2).

        r is the distance of the k-th nearest photon, or ``max_radius`` when fewer than k lie
        within it (a fixed-radius estimate where photons are sparse, as in Jensen's code).
        Only photons whose travel direction points into the side ``n`` faces count, so light on
        the far side of a thin wall does not leak through. Kernels are normalized to integrate
        to pi r^2 over the disc: box w = 1; cone w = (1 - d / (cone_k r)) / (1 - 2 / (3 cone_k));
        Epanechnikov w = 2 (1 - d^2 / r^2). With ``counts`` also the photons found per row.
        """
        if self.tree is None:
            out, found = np.zeros((len(p), 3)), np.zeros(len(p), dtype=np.int64)
        else:
            out, found = self.tree.flux_density(p, n, k, max_radius, FILTER_CODES[filter], cone_k)
        return (out, found) if counts else out


_SLICE = 8192  # precomputation work item: a fixed slice of sites, whatever the thread count


class PrecomputedIrradiance:
    """Flux density precomputed at a subset of a map's photons (Christensen 1999).

    Sites are every ``stride``-th stored photon (photon order is canonical, so the subset is too),
    each with the surface normal on the side its photon arrived from. The value at a site is the
    k-nearest estimate (same kernel and side test as ``PhotonMap.flux_density``) from the *other*
    photons only, their power scaled by stride / (stride - 1). Leaving every site out keeps the
    sites independent of the photons estimated from: counting a site's own photon (distance 0)
    biases its value high by about (k - 1 + w(0)) / (k - 1), +7 % at k = 30 with the cone
    filter on the Cornell box; leaving out only its own biases it low, since the nearest site to
    a request is one around which the request sees no other site (-2 % to -5 %, measured).

    ``lookup`` answers a request with the value of the nearest site whose normal agrees with the
    request's (dot > ``min_dot``), among the ``candidates`` nearest sites within ``max_radius``;
    rows with no such site are reported, for the caller to estimate them with ``rest`` (the same
    estimator the sites use: the map without the sites).
    """

    def __init__(self, pmap: PhotonMap, normal: np.ndarray, stride: int, k: int, max_radius: float,
                 filter: str, cone_k: float, threads: int = 1, candidates: int = 4, min_dot: float = 0.9):
        self._begin(pmap, normal, stride, k, max_radius, filter, cone_k, candidates, min_dot)
        with ThreadPoolExecutor(max(1, min(threads, self.slices())), thread_name_prefix="photon-irradiance") as pool:
            self.finish(list(pool.map(counted(self.estimate), range(self.slices()))))

    # The construction in three steps, so a cluster can share the estimates out (photonmap.py's
    # second setup round): ``begun`` cuts the sites and builds the tree of the rest; ``estimate(i)``
    # is slice i's values, a pure function of the map; ``finish`` takes every slice in order. Any
    # split over threads or replicas gives the values the constructor computes.

    @classmethod
    def begun(cls, pmap: PhotonMap, normal: np.ndarray, stride: int, k: int, max_radius: float, filter: str,
              cone_k: float, candidates: int = 4, min_dot: float = 0.9) -> "PrecomputedIrradiance":
        """Sites cut and ``rest``'s kd-tree built; no value estimated yet (``estimate``, ``finish``)."""
        self = cls.__new__(cls)
        self._begin(pmap, normal, stride, k, max_radius, filter, cone_k, candidates, min_dot)
        return self

    def _begin(self, pmap, normal, stride, k, max_radius, filter, cone_k, candidates, min_dot) -> None:
        if stride < 2:
            raise ValueError("precomputed irradiance needs stride >= 2 (sites are left out of the estimates)")
        self._split(pmap, np.asarray(normal, dtype=np.float32).reshape(-1, 3), stride, max_radius, candidates,
                    min_dot)
        self._estimator = (int(k), str(filter), float(cone_k))
        self._n64 = self.normal.astype(np.float64)
        self.rest.tree   # built here, once, not by whichever slice runs first

    def slices(self) -> int:
        """How many fixed slices of ``_SLICE`` sites the values are estimated in."""
        return -(-len(self.position) // _SLICE)

    def estimate(self, index: int) -> np.ndarray:
        """(sites in slice ``index``, 3): the values of sites [index * _SLICE, ...)."""
        if not 0 <= index < self.slices():
            raise IndexError(f"precomputation slice {index} out of range 0..{self.slices() - 1}")
        a = index * _SLICE
        b = min(len(self.position), a + _SLICE)
        k, filter, cone_k = self._estimator
        return self.rest.flux_density(self.position[a:b], self._n64[a:b], k, self.max_radius, filter, cone_k)

    def finish(self, values: list[np.ndarray]) -> None:
        """Take every slice's values, in index order, and build the sites' tree."""
        m = len(self.position)
        if len(values) != self.slices():
            raise ValueError(f"precomputed irradiance: {len(values)} slices for {self.slices()}")
        flux = (np.concatenate([np.asarray(v, dtype=np.float64).reshape(-1, 3) for v in values]) if values
                else np.zeros((0, 3)))
        if len(flux) != m:
            raise ValueError(f"precomputed irradiance: {len(flux)} values for {m} sites")
        self.flux = np.ascontiguousarray(flux)
        del self._n64, self._estimator
        # The sites' tree carries their normals as payload and their values in tree order.
        self.tree = PhotonTree(self.position, self.normal) if m else None
        self._flux_tree_order = np.ascontiguousarray(self.flux[self.tree.perm]) if m else None

    def _split(self, pmap: PhotonMap, normal: np.ndarray, stride: int, max_radius: float, candidates: int,
               min_dot: float) -> None:
        """Sites and ``rest`` of ``pmap`` (``normal``: per photon)."""
        site = np.zeros(len(pmap), dtype=bool)
        site[::stride] = True
        self.stride = int(stride)
        self.position = np.ascontiguousarray(pmap.position[site], dtype=np.float64)
        self.normal = np.ascontiguousarray(normal[site])
        self.max_radius, self.candidates, self.min_dot = float(max_radius), int(candidates), float(min_dot)
        scale = np.float32(stride / (stride - 1))
        # the estimator of the sites, for requests no site answers
        self.rest = PhotonMap(pmap.position[~site], pmap.direction[~site], pmap.power[~site] * scale)

    def __len__(self) -> int:
        return len(self.position)

    def nbytes(self) -> int:
        """Sites (points, normals, values, their kd-tree) and the map less the sites (``rest``)."""
        n = self.position.nbytes + self.normal.nbytes + self.flux.nbytes + self.rest.nbytes()
        if self.tree is not None:
            n += self.tree.nbytes() + self._flux_tree_order.nbytes
        return n

    def lookup(self, p: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(flux density (len(p), 3), found (len(p),) bool); rows not found hold zeros."""
        if self.tree is None:
            return np.zeros((len(p), 3)), np.zeros(len(p), dtype=bool)
        return self.tree.nearest_agreeing(p, n, self._flux_tree_order, self.candidates, self.max_radius,
                                          self.min_dot)
