"""Issue 23, item 8: each path that stops the work of a cancelled job or a lost lease, tested on its
own. Cancel and lease loss each have several (the session ends, the runner sees the state, a
refused tile store, a failed lease renewal); the end-to-end tests pass while any one of them
works, so none of five mutations to them was caught. Here the other paths are held off:

* the tile store's lease check, at the store alone (no runner);
* a lost lease seen by the runner's renewal, while the job is in setup (no tile is stored, so the
  refused store cannot stop it) and its state stays active (so the state check cannot);
* cancel ending the session, at the store alone (no runner);
* the runner seeing 'cancelled' in the record, set in Redis without ending the session;
* the stored tile's shape check, at the decoder alone.

Each is named in scripts/mutate.py with the mutation it catches."""

from __future__ import annotations

import time

import numpy as np
import pytest

import lightnet.cluster.scenestore as scenestore
from lightnet.cluster.tile_wire import decode_stored_tile, encode_stored_tile
from lightnet.distribution import integrity, keys
from lightnet.distribution.codec import Header, encode
from lightnet.distribution.keys import JobKeys, SessionKeys
from lightnet.jobs.images import assemble
from lightnet.jobs.limits import Limits
from lightnet.jobs.runner import JobRunner
from lightnet.jobs.store import JobSpec, JobStore
from lightnet.render.renderer import Tile, TileResult

from helpers.jobs import drain
from helpers.scene_docs import scene_file

# a cluster node no worker serves: the job stays in setup (wait_ready) for no_worker_timeout (10 s)
STUCK = {"network": "stuck23", "output": "d", "nodes": {"d": {"op": "direct", "placement": "cluster"}}}


@pytest.fixture
def store(redis_server, monkeypatch):
    monkeypatch.delenv(integrity.ENV_KEY, raising=False)
    monkeypatch.delenv(integrity.ENV_KEY_FILE, raising=False)
    st = JobStore(redis_server.client())
    drain(st)
    yield st
    drain(st)


def _spec(r, tmp_path, manifest=STUCK) -> JobSpec:
    sp = scene_file(tmp_path, 16)
    d = scenestore.put_files(r, {"scene.yaml": sp.read_bytes()}, "scene.yaml")
    return JobSpec(scene=d, network=manifest["network"], manifest=manifest, spp=1, tile_size=16,
                   nodes=[{"name": "d"}])


def _tile_blob(index=0, x0=0, y0=0, n=8) -> bytes:
    t = Tile(index, x0, y0, x0 + n, y0 + n)
    return encode_stored_tile(TileResult(t, np.full((n, n, 3), 0.5), {}, 0, 0, 0.0), "n")


def _wait(pred, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = pred()
        if got:
            return got
        time.sleep(0.02)
    raise AssertionError(f"not within {timeout}s: {what}")


# -- the tile store's lease check ----------------------------------------------------------------

def test_a_tile_from_a_coordinator_without_the_lease_is_refused(store, tmp_path):
    jid = store.create(_spec(store.r, tmp_path), Limits())
    assert store.claim("owner-a", 60000) == jid
    assert store.set_state(jid, "rendering", owner="owner-a") == 1
    assert store.store_tile(jid, "owner-b", 0, _tile_blob(), {"index": 0}) == -2
    assert store.r.hlen(JobKeys(jid).tiles) == 0
    assert store.store_tile(jid, "owner-a", 0, _tile_blob(), {"index": 0}) == 1
    store.r.set(JobKeys(jid).lease, "owner-b", px=60000)   # taken over: a's tiles are refused now
    assert store.store_tile(jid, "owner-a", 1, _tile_blob(1, 8), {"index": 1}) == -2
    assert store.tile_indices(jid) == {0}


# -- cancel ends the session (the store alone) ---------------------------------------------------

def test_cancel_ends_the_jobs_session_without_any_runner(store, tmp_path):
    jid = store.create(_spec(store.r, tmp_path), Limits())
    sid = "stuck23-0123456789"
    sk = SessionKeys(sid)
    store.r.set(sk.record, b"{}", px=60000)
    store.r.hset(keys.SESSIONS, sid, "stuck23")
    store.r.xadd(sk.tiles, {b"t": b"x"})
    store.r.hset(keys.SESSION_JOBS, sid, jid)
    store.update(jid, session=sid)
    assert store.cancel(jid)
    assert not store.r.exists(sk.record) and not store.r.exists(sk.tiles)
    assert not store.r.hexists(keys.SESSIONS, sid) and not store.r.hexists(keys.SESSION_JOBS, sid)
    assert store.get(jid)["state"] == "cancelled"


# -- the runner: lease renewal, and the cancelled state --------------------------------------------

@pytest.fixture
def stuck(redis_server, store, tmp_path):
    """A runner driving one job that waits in setup (no worker serves its cluster node)."""
    jid = store.create(_spec(store.r, tmp_path), Limits())
    jr = JobRunner(redis_server.url, tmp_path / "data", concurrency=1, lease_ms=1000, render_threads=1,
                   limits=Limits()).start()
    try:
        a = _wait(lambda: jr.active.get(jid) if jr.active.get(jid) and jr.active[jid].session else None,
                  30, "the runner drives the job")
        _wait(lambda: store.get(jid)["state"] == "setup", 30, "the job in setup")
        yield jr, jid, a.session.sid
    finally:
        jr.stop()


def test_the_runner_stops_a_job_whose_lease_it_cannot_renew(stuck, store):
    jr, jid, sid = stuck
    store.r.set(JobKeys(jid).lease, "another-coordinator", px=60000)   # renewal fails from now on
    t0 = time.monotonic()
    _wait(lambda: jid not in jr.active, 4, "the runner let go of the job")
    assert time.monotonic() - t0 < 4
    # it did not fail the job it no longer holds; its session is gone
    assert store.get(jid)["state"] == "setup"
    _wait(lambda: not store.r.exists(SessionKeys(sid).record), 5, "the session ended")


def test_the_runner_stops_a_job_cancelled_in_its_record(stuck, store):
    jr, jid, sid = stuck
    # only the record says so: the session is not ended, the lease is still the runner's
    store.r.hset(JobKeys(jid).record, "state", "cancelled")
    _wait(lambda: jid not in jr.active, 4, "the runner stopped the cancelled job")
    _wait(lambda: not store.r.exists(SessionKeys(sid).record), 5, "the session ended")
    assert store.get(jid)["state"] == "cancelled"


# -- the stored tile's shape check -----------------------------------------------------------------

@pytest.mark.parametrize("arrays", [{"rgb": np.zeros((4, 4, 3), np.float32)},
                                    {"rgb": np.zeros((8, 8, 3), np.float32), "aov:d": np.zeros((8, 4, 3), np.float32)},
                                    {"rgb": np.zeros((8, 8), np.float32)}],
                         ids=["rgb-small", "aov-narrow", "rgb-2d"])
def test_a_stored_tile_of_the_wrong_shape_is_refused(arrays):
    meta = {"index": 0, "x0": 0, "y0": 0, "x1": 8, "y1": 8, "camera_rays": 0, "requests": 0}
    blob = encode(Header("data", "n", "renderer", "tile:0"), arrays, meta)
    assert decode_stored_tile(blob, 16, 16) is None
    image, aovs = assemble({0: blob, 1: _tile_blob(1, 8)}, 16, 16, ["d"])   # skipped, not a crash
    assert not image[:8, :8].any() and (image[:8, 8:] == 0.5).all()
    assert decode_stored_tile(_tile_blob(), 16, 16) is not None


# -- closed forms: a sphere light's pdf ------------------------------------------------------------

def test_sphere_lights_sampled_by_area_give_the_closed_form_irradiance():
    """Irradiance at a point (normal +z) from spheres of radiance L fully above its horizon is
    pi L sin^2(alpha) cos(beta) each (sin alpha = r / d, beta the centre's angle from the normal).
    Estimated from ``AreaLights.sample`` (the sampler next-event estimation inlines): its pdf per
    unit area, selection included, must be the density the points are really drawn with."""
    from lightnet.scene.lights import AreaLights

    centres = np.array([[0.0, 0.0, 3.0], [2.0, 0.0, 2.0]])
    radii = np.array([0.5, 0.3])
    L = np.array([[2.0, 2.0, 2.0], [5.0, 5.0, 5.0]])
    lights = AreaLights(np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), centres, radii, L)
    n = 400_000
    rng = np.random.default_rng(23)
    pos, nrm, rad, pdf = lights.sample(rng.random(n), rng.random(n), rng.random(n))
    # one sphere alone: uniform by area
    one = AreaLights(np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), centres[:1], radii[:1], L[:1])
    assert np.allclose(one.sample(rng.random(8), rng.random(8), rng.random(8))[3], 1 / (4 * np.pi * 0.25))
    d2 = (pos ** 2).sum(axis=1)
    w = -pos / np.sqrt(d2)[:, None]                       # from the light point toward the origin
    cos_p = np.maximum(pos[:, 2] / np.sqrt(d2), 0.0)
    cos_l = np.maximum((nrm * w).sum(axis=1), 0.0)        # the far side of a sphere sends nothing here
    est = (rad[:, 0] * cos_p * cos_l / d2 / pdf).mean()
    dist = np.linalg.norm(centres, axis=1)
    want = (np.pi * L[:, 0] * (radii / dist) ** 2 * centres[:, 2] / dist).sum()
    assert abs(est / want - 1) < 0.015, (est, want)


# -- closed forms: an irradiance record's radius ---------------------------------------------------

def test_a_records_radius_is_the_harmonic_mean_distance_of_its_hemisphere():
    """Under a ceiling at height h, a hemisphere ray at angle theta travels h / cos(theta): the
    harmonic mean distance R is h / mean(cos theta) over the record's stratified rays; with every
    ray at distance D, R is D."""
    from lightnet.lighting.irradiance.records import record_estimates, stratified_directions

    rng = np.random.default_rng(5)
    B, M, N, h = 3, 8, 16, 0.7
    normal = np.tile([0.0, 0.0, 1.0], (B, 1))
    d, cos_t, sin_t = stratified_directions(normal, rng.random((B, M, N)), rng.random((B, M, N)), M, N)
    L = np.ones((B, M, N, 3))
    _, R, _, _ = record_estimates(normal, d, cos_t, sin_t, L, h / cos_t)
    np.testing.assert_allclose(R, h / cos_t.mean(axis=(1, 2)), rtol=1e-12)
    assert np.all((R > 1.4 * h) & (R < 1.6 * h))          # mean cos of cosine-weighted rays: 2/3
    _, R, _, _ = record_estimates(normal, d, cos_t, sin_t, L, np.full((B, M, N), 2.5))
    np.testing.assert_allclose(R, 2.5, rtol=1e-12)


def test_a_record_counts_exactly_within_a_times_its_radius():
    """Ward's weight 1 / (|P - Pi| / Ri + sqrt(1 - N.Ni)) exceeds 1/a exactly within a Ri of a
    record with the same normal; inside, the interpolated irradiance is the record's (no gradients)."""
    from lightnet.lighting.irradiance.records import RecordIndex, Records

    a, R = 0.3, 2.0
    idx = RecordIndex(a)
    idx.insert(Records(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 2.0, 3.0]]), np.array([R]),
                       np.zeros((1, 3, 3)), np.zeros((1, 3, 3))))
    r = np.array([0.0, 0.3, 0.55, 0.59, 0.61, 0.7, 1.2])
    p = np.stack([r, np.zeros_like(r), np.zeros_like(r)], axis=1)
    n = np.tile([0.0, 0.0, 1.0], (len(r), 1))
    E, covered = idx.interpolate(p, n)
    assert covered.tolist() == (r < a * R).tolist()
    np.testing.assert_allclose(E[covered], np.tile([1.0, 2.0, 3.0], (int(covered.sum()), 1)))
    assert idx.covered(p, n).tolist() == (r < a * R).tolist()
