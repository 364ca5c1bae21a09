#!/usr/bin/env python3
"""Break the code on purpose, one small patch at a time, and check that the named tests notice.

Each mutation is a textual patch (``old`` -> ``new``, which must match exactly once) to one module.
The script applies it, runs the tests said to catch it, and restores the file, always (``finally``),
then prints the table of docs/testing.md. A mutation is *caught* when those tests fail.

Run it on a copy of the repository, never on a tree others are working in: the files really are
changed while their tests run.

    cp -r . /tmp/mut/main && ln -s "$PWD/../shared" /tmp/mut/shared   # references beside the copy
    .venv/bin/python scripts/mutate.py --repo /tmp/mut/main            # all mutations
    .venv/bin/python scripts/mutate.py --repo /tmp/mut/main --only mux-first-live reclaim-off

Tests run with this interpreter and ``PYTHONPATH=<repo>/shared``, so the copy's library is the one
under test (the venv's editable install points at the original checkout).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Mutation:
    id: str
    module: str          # path from the repository root
    old: str
    new: str
    tests: list[str]     # pytest node ids (or -k expressions after "-k ")
    what: str
    jit: bool = False    # the patch is inside a numba kernel: drop the compiled cache first
    extra: list[str] = field(default_factory=list)


D = "shared/lightnet/distribution/"
L = "shared/lightnet/lighting/"
BL = "tests/distribution/test_bundling_local.py"
TF = "tests/distribution/test_failures.py"
IG = "tests/test_irradiance_gradients.py"
PM = "tests/test_photonmap.py"
J = "shared/lightnet/jobs/"
MP = "tests/test_mutation_paths_23.py"

MUTATIONS = [
    # -- routing -----------------------------------------------------------------------------------
    Mutation("mux-replica-0", D + "proxy.py",
             "        return min(live, key=lambda t: (t.inflight >= t.window, t.depth() + t.inflight, t.sent))",
             "        return self.targets[0]",
             [BL + "::test_mux_least_depth_routes_to_the_shallow_queue"],
             "least-depth always picks replica 0"),
    Mutation("mux-first-live", D + "proxy.py",
             "        return min(live, key=lambda t: (t.inflight >= t.window, t.depth() + t.inflight, t.sent))",
             "        return live[0]",
             [BL + "::test_mux_least_depth_routes_to_the_shallow_queue"],
             "least-depth picks the first live replica"),
    Mutation("mux-round-robin", D + "proxy.py",
             '        if self.strategy == "round-robin":',
             '        if self.strategy in ("round-robin", "least-depth"):',
             [BL + "::test_mux_least_depth_routes_to_the_shallow_queue"],
             "least-depth behaves as round-robin"),
    Mutation("mux-ignores-inflight", D + "proxy.py",
             "t.depth() + t.inflight, t.sent))",
             "t.depth(), t.sent))",
             [BL + "::test_mux_least_depth_counts_the_callers_own_bundles_in_flight"],
             "least-depth ignores the caller's own bundles in flight (piles a burst onto one replica)"),
    Mutation("mux-dead-replica", D + "proxy.py",
             "        live = [t for t in self.targets if t.alive()] or self.targets",
             "        live = self.targets",
             [BL + "::test_mux_least_depth_skips_a_dead_replica_even_with_the_shortest_queue"],
             "the mux routes to replicas whose slot expired"),
    Mutation("batcher-unbounded", D + "batcher.py",
             "            while self._queued >= self.max_queued and not self._closed:",
             "            while False:",
             [BL + "::test_backpressure_bounds_the_queue"],
             "the batcher's queue has no bound (no backpressure)"),
    # -- recovery ----------------------------------------------------------------------------------
    Mutation("reclaim-off", D + "worker.py",
             "    def _reclaim(self) -> None:\n",
             "    def _reclaim(self) -> None:\n        return\n",
             [TF + "::test_a_dead_consumers_pending_bundles_are_reclaimed"],
             "XAUTOCLAIM reclaim disabled"),
    Mutation("adoption-off", "shared/lightnet/cluster/lightop_worker.py",
             "            return [mine, shared] + orphans",
             "            return [mine, shared]",
             [TF + "::test_a_free_replicas_undelivered_bundles_are_adopted"],
             "siblings never adopt an orphaned replica stream"),
    Mutation("dead-letter-never", D + "worker.py",
             "        if d.delivered >= self.max_deliveries:",
             "        if False:",
             [TF + "::test_poison_bundles_go_to_the_dead_letter_stream_and_the_worker_keeps_serving"],
             "a bundle that always fails is retried forever"),
    Mutation("duplicate-reply-kept", D + "channel.py",
             "            item = self._pending.pop(msg.header.bundle_id, None)",
             "            item = self._pending.get(msg.header.bundle_id)",
             ["tests/distribution/test_transport.py::test_a_reply_that_arrives_twice_is_dropped"],
             "a reply does not retire its bundle, so a redone bundle's second reply is not seen as a duplicate"),
    Mutation("codec-no-size-limit", D + "codec.py",
             "    if len(raw) > max_bytes:\n",
             "    if False:\n",
             ["tests/distribution/test_codec.py"],
             "the decoder accepts messages over the size limit"),
    # -- irradiance cache --------------------------------------------------------------------------
    Mutation("ic-private-record-doubled", L + "irradiance/gradients.py",
             "                E[still] = self.make_records(position[still], normal[still], base).E",
             "                E[still] = 2 * self.make_records(position[still], normal[still], base).E",
             [IG + "::test_private_fallback_record_is_the_exact_estimate_at_the_request"],
             "the private fallback record's irradiance doubled"),
    Mutation("ic-relaxed-doubled", L + "irradiance/gradients.py",
             "            E[miss[cov2]] = E2[cov2]",
             "            E[miss[cov2]] = 2 * E2[cov2]",
             [IG + "::test_relaxed_lookup_is_wards_interpolation_at_twice_the_threshold"],
             "the relaxed lookup's irradiance doubled"),
    Mutation("ic-relaxed-threshold", L + "irradiance/gradients.py",
             "RELAXED = 2.0 ",
             "RELAXED = 3.0 ",
             [IG + "::test_relaxed_lookup_is_wards_interpolation_at_twice_the_threshold"],
             "the relaxed lookup uses 3a instead of 2a"),
    # -- photon map --------------------------------------------------------------------------------
    Mutation("pm-normalisation-2pct", L + "photons/knn.py",
             "        area = math.pi * r * r\n",
             "        area = math.pi * r * r / 1.02\n",
             [PM + "::test_density_estimate_of_uniform_photons", PM + "::test_photon_gi_matches_full_reference",
              PM + "::test_global_map_alone_gives_full_illumination"],
             "photon density estimate 2 % high (each test alone must fail)", jit=True, extra=["--each"]),
    Mutation("pm-both-sides", L + "photons/knn.py",
             "            if facing >= 0:\n                continue",
             "            if False:\n                continue",
             [PM + "::test_density_estimate_of_uniform_photons"],
             "photons arriving from behind the surface are counted (light leaks through thin walls)", jit=True),
    Mutation("ic-behind-counts", "shared/lightnet/lighting/irradiance/records.py",
             "    BEHIND_TOLERANCE = 0.05 ",
             "    BEHIND_TOLERANCE = 1e9 ",
             [IG + "::test_record_behind_point_does_not_count"],
             "a record in front of the request (the request lies behind its surface) still counts"),
    Mutation("pm-cone-normalisation", L + "photons/knn.py",
             "    norm_cone = 1.0 / (1.0 - 2.0 / (3.0 * cone_k))",
             "    norm_cone = 0.98 / (1.0 - 2.0 / (3.0 * cone_k))",
             [PM + "::test_density_estimate_of_uniform_photons"],
             "cone filter normalised 2 % low", jit=True),
    Mutation("direct-0.95", L + "direct.py",
             "        return self.scene.materials.albedo[requests.material] / np.pi * e",
             "        return 0.95 * self.scene.materials.albedo[requests.material] / np.pi * e",
             [PM + "::test_photon_gi_matches_full_reference", PM + "::test_caustics_match_pathtrace_image_mean"],
             "`direct` 5 % low (each photon image test alone must fail)", extra=["--each"]),
    Mutation("point-light-no-offset", L + "light_sampling.py",
             "        o = scene.offset(p[idx], n[idx], w[idx])",
             "        o = p[idx]",
             ["tests/test_real_meshes.py::test_bunny_direct_light_matches_the_closed_form"],
             "point-light shadow rays start on the surface (shadow acne on the scan)"),
    # -- the paths that stop a cancelled job or one whose lease was lost (issue 23, item 8): each
    # -- caught by a test that holds the other paths off --------------------------------------------
    Mutation("store-tile-no-lease", J + "store.py",
             "if redis.call('GET', KEYS[4]) ~= ARGV[1] then return -2 end\n",
             "",
             [MP + "::test_a_tile_from_a_coordinator_without_the_lease_is_refused"],
             "a tile is stored without the lease check"),
    Mutation("runner-ignores-lost-lease", J + "runner.py",
             "                        self._abort(a, lost=True, reason=\"lost the job's lease\")",
             "                        pass",
             [MP + "::test_the_runner_stops_a_job_whose_lease_it_cannot_renew"],
             "the runner goes on with a job whose lease it could not renew"),
    Mutation("cancel-keeps-session", J + "store.py",
             "            end_session(self.r, sid.decode())",
             "            pass",
             [MP + "::test_cancel_ends_the_jobs_session_without_any_runner"],
             "cancel does not end the job's session"),
    Mutation("runner-ignores-cancel", J + "runner.py",
             "                        self._abort(a, cancelled=True, reason=\"cancelled\")",
             "                        pass",
             [MP + "::test_the_runner_stops_a_job_cancelled_in_its_record"],
             "the runner ignores a cancelled state in the job's record"),
    Mutation("stored-tile-no-shape-check", "shared/lightnet/cluster/tile_wire.py",
             '    if "rgb" not in msg.arrays or any(a.shape != want for a in msg.arrays.values()):',
             '    if "rgb" not in msg.arrays:',
             [MP + "::test_a_stored_tile_of_the_wrong_shape_is_refused"],
             "a stored tile's arrays are not checked against its rectangle"),
    Mutation("sphere-light-pdf-doubled", "shared/lightnet/scene/lights.py",
             "        return k, px, py, pz, nx, ny, nz, pmf[k] / area[k]",
             "        return k, px, py, pz, nx, ny, nz, 2.0 * pmf[k] / area[k]",
             [MP + "::test_sphere_lights_sampled_by_area_give_the_closed_form_irradiance"],
             "a sphere light's pdf per unit area doubled", jit=True),
    Mutation("ic-record-radius-doubled", L + "irradiance/records.py",
             "    R = np.where(s_inv > 0, (M * N) / np.maximum(s_inv, 1e-300), np.inf)",
             "    R = np.where(s_inv > 0, 2 * (M * N) / np.maximum(s_inv, 1e-300), np.inf)",
             [MP + "::test_a_records_radius_is_the_harmonic_mean_distance_of_its_hemisphere"],
             "an irradiance record's radius (harmonic mean distance) doubled"),
    Mutation("ic-weight-radius-doubled", L + "irradiance/octree.py",
             "e = math.sqrt(dx * dx + dy * dy + dz * dz) / rR[r]",
             "e = math.sqrt(dx * dx + dy * dy + dz * dz) / (2.0 * rR[r])",
             [MP + "::test_a_record_counts_exactly_within_a_times_its_radius"],
             "a record counts within twice its validity radius", jit=True),
    Mutation("mesh-normals-flipped", "shared/lightnet/scene/scene.py",
             "        self.tri_normal, self.tri_area = triangle_normals(self.triangles)",
             "        self.tri_normal, self.tri_area = triangle_normals(self.triangles)\n"
             "        self.tri_normal = np.where((self.tri_shape == len(desc.shapes) - 1)[:, None], -1, 1) * self.tri_normal",
             ["tests/test_real_meshes.py::test_bunny_direct_light_matches_the_closed_form"],
             "the last shape's (the mesh's) geometric normals flipped"),
]


def run_tests(repo: Path, tests: list[str], timeout: float) -> tuple[int, float]:
    env = dict(os.environ, PYTHONPATH=str(repo / "shared"))
    t0 = time.monotonic()
    try:
        p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", *tests],
                           cwd=repo, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           timeout=timeout)
        rc = p.returncode
    except subprocess.TimeoutExpired:
        rc = -1
    return rc, time.monotonic() - t0


def clear_jit(repo: Path) -> None:
    subprocess.run(["bash", "scripts/clear-jit-cache.sh"], cwd=repo, check=False)


def apply(repo: Path, m: Mutation, timeout: float) -> list[tuple[str, str]]:
    path = repo / m.module
    original = path.read_text()
    if original.count(m.old) != 1:
        return [(" ".join(m.tests), f"PATCH DOES NOT APPLY ({original.count(m.old)} matches)")]
    results = []
    try:
        path.write_text(original.replace(m.old, m.new))
        if m.jit:
            clear_jit(repo)
        groups = [[t] for t in m.tests] if "--each" in m.extra else [m.tests]
        for g in groups:
            rc, secs = run_tests(repo, g, timeout)
            verdict = {0: "SURVIVED", 1: "caught", -1: "caught (timeout)"}.get(rc, f"error rc={rc}")
            results.append((" ".join(g), f"{verdict} ({secs:.0f}s)"))
    finally:
        path.write_text(original)
        if m.jit:
            clear_jit(repo)
    return results


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repo", type=Path, required=True, help="a copy of the repository to mutate")
    ap.add_argument("--only", nargs="*", help="mutation ids to run (default: all)")
    ap.add_argument("--list", action="store_true", help="print the mutations and exit")
    ap.add_argument("--timeout", type=float, default=600, help="seconds per test run")
    ap.add_argument("--baseline", action="store_true", help="first run every catching test unmutated")
    a = ap.parse_args(argv)
    repo = a.repo.resolve()
    chosen = [m for m in MUTATIONS if not a.only or m.id in a.only]
    if a.list:
        for m in chosen:
            print(f"{m.id:28} {m.module}: {m.what}")
        return 0
    if a.only and len(chosen) != len(a.only):
        print(f"unknown mutation id(s): {sorted(set(a.only) - {m.id for m in MUTATIONS})}", file=sys.stderr)
        return 2
    if repo == Path(__file__).resolve().parents[1] and not os.environ.get("MUTATE_IN_PLACE"):
        print("refusing to mutate this script's own checkout; use a copy (set MUTATE_IN_PLACE=1 to insist)",
              file=sys.stderr)
        return 2
    if a.baseline:
        tests = sorted({t for m in chosen for t in m.tests})
        rc, secs = run_tests(repo, tests, a.timeout)
        print(f"baseline (unmutated): {'pass' if rc == 0 else f'FAIL rc={rc}'} ({secs:.0f}s)")
        if rc != 0:
            return 1
    rows, survived = [], 0
    for m in chosen:
        for test, verdict in apply(repo, m, a.timeout):
            rows.append((m.id, f"`{m.module.removeprefix('shared/lightnet/')}`", m.what, test, verdict))
            survived += not verdict.startswith("caught")
            print(f"{m.id}: {verdict}", file=sys.stderr, flush=True)
    print("| mutation | module | what | catching test | result |")
    print("|---|---|---|---|---|")
    for r in rows:
        print("| " + " | ".join(r[:3]) + f" | `{r[3]}` | {r[4]} |")
    print(f"\n{len(rows) - survived} of {len(rows)} caught")
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
