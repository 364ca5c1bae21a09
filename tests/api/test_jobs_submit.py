"""``lightnet.jobs.submit``: a job from a request in one library call, without the HTTP app, against a
real redis-server (``redis_server``, tests/conftest.py); and scene intake parsing an upload once."""

from __future__ import annotations

import asyncio
import json

import pytest

from lightnet import documents, jobs
from lightnet.distribution import keys
from lightnet.jobs import intake
from lightnet.jobs.intake import SceneCache
from lightnet.jobs.limits import LimitError, Limits
from lightnet.jobs.store import JobSpec, JobStore
from lightnet.network.manifest import load_manifest
from lightnet.network.presets import preset_path

from helpers.scene_docs import scene_doc

LIMITS = Limits()


@pytest.fixture(scope="module")
def r(redis_server):
    return redis_server.client()


@pytest.fixture()
def store(r):
    return JobStore(r)


@pytest.fixture()
def scenes(r, tmp_path):
    return SceneCache(r, tmp_path / "scenes")


@pytest.fixture(scope="module")
def small():
    return scene_doc(width=16)


def _queued(r) -> int:
    return r.zcard(keys.JOBS_QUEUE)


def test_a_preset_by_name_queues_its_network(store, scenes, small):
    jid = jobs.submit(store, scenes, LIMITS, scene=small, network="caustics", spp=2, seed=7)
    job = store.get(jid)
    want = load_manifest(preset_path("caustics"))
    assert job["state"] == "queued" and job["network"] == "caustics"
    assert [n["name"] for n in job["nodes"]] == want.order()
    assert job["output"] == want.output
    assert (job["spp"], job["seed"], job["width"], job["height"]) == (2, 7, 16, 16)


def test_an_unknown_preset_names_the_field_and_the_presets(store, scenes, small, r):
    before = _queued(r)
    with pytest.raises(jobs.RequestError) as e:
        jobs.submit(store, scenes, LIMITS, scene=small, network="no-such-net")
    assert e.value.field == "network"
    assert str(e.value).startswith("network: unknown preset 'no-such-net'") and "direct" in str(e.value)
    assert _queued(r) == before


def test_an_inline_manifest_problem_is_relative_to_network(store, scenes, small):
    bad = {"name": "x", "output": "a", "nodes": {"a": {"op": "no-such-op"}}}
    with pytest.raises(jobs.RequestError) as e:
        jobs.submit(store, scenes, LIMITS, scene=small, network=bad)
    assert e.value.field == "network"
    assert any(p.startswith("nodes.a") for p in e.value.problems), e.value.problems


def test_the_cluster_placement_override_reaches_every_node(store, scenes, small):
    placed = store.get(jobs.submit(store, scenes, LIMITS, scene=small, network="gi", placement="cluster"))
    own = store.get(jobs.submit(store, scenes, LIMITS, scene=small, network="gi"))
    assert len(placed["nodes"]) == 6
    assert {n["placement"] for n in placed["nodes"]} == {"cluster"}
    assert {n["placement"] for n in own["nodes"]} == {"local"}  # the manifest's own, untouched
    # the record the runner reads (store.raw's spec) runs the same placement
    spec = JobSpec(**json.loads(store.raw(placed["id"])["spec"]))
    assert spec.placement == "cluster"
    assert {s.placement for s in spec.parsed_manifest().nodes.values()} == {"cluster"}


def test_a_network_over_the_memory_limit_is_refused_naming_the_parameter(store, scenes, small, r):
    before = _queued(r)
    with pytest.raises(jobs.RequestError) as e:
        jobs.submit(store, scenes, LIMITS, scene=small, network="caustics", memory_limit=1 << 10)
    assert e.value.field == "network" and "LIGHTNET_MAX_MEMORY" in str(e.value)
    assert str(e.value).startswith("network: the network would need about")
    assert _queued(r) == before
    # the same request within a generous limit is queued
    assert jobs.submit(store, scenes, LIMITS, scene=small, network="caustics", memory_limit=1 << 40)


def test_a_stored_scene_is_derived_at_the_asked_resolution(store, scenes, small):
    info = scenes.intake({"scene.json": json.dumps(small).encode()}, "scene.json", LIMITS)
    job = store.get(jobs.submit(store, scenes, LIMITS, scene=info["id"], width=8, height=4))
    assert (job["width"], job["height"]) == (8, 4) and job["scene"] != info["id"]
    with pytest.raises(jobs.RequestError) as e:
        jobs.submit(store, scenes, LIMITS, scene="0" * 64)
    assert e.value.field == "scene" and "no stored scene" in str(e.value)


def test_limits_and_ranges_are_checked_before_anything_is_stored(store, scenes, small, r):
    before = _queued(r)
    with pytest.raises(LimitError) as e:
        jobs.submit(store, scenes, Limits(max_spp=4), scene=small, spp=5)
    assert (e.value.limit, e.value.field) == ("max_spp", "spp")
    with pytest.raises(jobs.RequestError) as e:
        jobs.submit(store, scenes, LIMITS, scene=small, placement="everywhere")
    assert e.value.field == "placement"
    with pytest.raises(jobs.RequestError) as e:
        jobs.submit(store, scenes, LIMITS, scene=small, tile_size=2)
    assert e.value.field == "tile_size"
    assert _queued(r) == before


def test_the_app_answers_a_request_error_under_its_field():
    """The HTTP mapping of a RequestError: the same 422 body the routes gave before submit moved."""
    from lightnet_coordinator.errors import lightnet_error_handler
    exc = jobs.RequestError("network", ["nodes.pm.params.photons: about 9 GiB"], "network: about 9 GiB")
    body = json.loads(asyncio.run(lightnet_error_handler(None, exc)).body)
    assert body["message"] == "network: about 9 GiB"
    assert body["problems"] == [{"path": "network.nodes.pm.params.photons", "message": "about 9 GiB"}]


def test_an_upload_is_parsed_once(r, small, monkeypatch):
    calls = []
    real = documents.parse_document

    def counting(*a, **kw):
        calls.append(a[1])
        return real(*a, **kw)

    monkeypatch.setattr(documents, "parse_document", counting)
    doc = {**small, "camera": {**small["camera"], "width": 12}}  # content no other test stored
    info = intake.intake(r, {"scene.json": json.dumps(doc).encode()}, "scene.json", LIMITS)
    assert info["camera"] == {"width": 12, "height": 16}
    assert len(calls) == 1, calls
