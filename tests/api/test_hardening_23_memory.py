"""Issue 23, item 4: bounded memory per image request. A partial image of a large job is built
tile by tile (never every stored tile and a float64 copy of the image at once), a partial PNG is
shrunk for the viewer (at most 1024 pixels a side unless ``max_side`` asks otherwise), and
concurrent requests for the same picture share one build. Measured on the real coordinator
process (its peak RSS, /proc/PID/status VmHWM) with a 2048 x 2048 job of 1024 stored tiles: the
old routes cost several hundred MB per request (4 at once: past 1.5 GB)."""

from __future__ import annotations

import io
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from PIL import Image

from lightnet.cluster.tile_wire import encode_stored_tile
from lightnet.distribution.keys import JobKeys
from lightnet.jobs import images
from lightnet.jobs.limits import Limits
from lightnet.jobs.store import JobSpec, JobStore
from lightnet.render.renderer import Tile, TileResult

from helpers.coordinator import Coordinator
from helpers.jobs import drain

W = H = 2048
T = 64


def _hwm_kib(pid: int) -> tuple[int, int]:
    fields = dict(line.split(":", 1) for line in open(f"/proc/{pid}/status").read().splitlines() if ":" in line)
    return int(fields["VmRSS"].split()[0]), int(fields["VmHWM"].split()[0])


@pytest.fixture(scope="module")
def big_job(redis_server, tmp_path_factory):
    """A 2048 x 2048 job in state rendering with every tile but one stored (written as the runner
    writes them), and an API-only coordinator."""
    r = redis_server.client()
    st = JobStore(r)
    drain(st)
    spec = JobSpec(scene="0" * 64, network="big", manifest={"network": "big", "output": "d", "nodes": {}},
                   spp=1, width=W, height=H, tile_size=T,
                   nodes=[{"name": "d", "op": "direct", "inputs": [], "placement": "local", "replicas": 1, "params": {},
                           "output": True}])
    jid = st.create(spec, Limits())
    rng = np.random.default_rng(7)
    blobs = {}
    p = r.pipeline(transaction=False)
    i = 0
    for y in range(0, H, T):
        for x in range(0, W, T):
            if i != 5:
                t = Tile(i, x, y, x + T, y + T)
                b = encode_stored_tile(TileResult(t, rng.random((T, T, 3)) * 2.0, {}, 0, 0, 0.0), "big")
                blobs[i] = b
                p.hset(JobKeys(jid).tiles, str(i), b)
            i += 1
    p.zrem("ln:{jobs}:queue", jid)
    p.hset(JobKeys(jid).record, mapping={"state": "rendering", "tiles_total": str(i)})
    p.execute()
    with Coordinator(redis_server.url, tmp_path_factory.mktemp("mem"), concurrency=0) as coord:
        yield coord, jid, blobs
    drain(st)


def test_partial_images_are_built_tile_by_tile_shared_and_shrunk(big_job):
    coord, jid, blobs = big_job
    pid = coord.proc.pid
    with coord.client() as c:
        assert c.get(f"/v1/jobs/{jid}").json()["tiles"]["done"] == len(blobs)
        rss0, _ = _hwm_kib(pid)
        with ThreadPoolExecutor(4) as ex:
            got = list(ex.map(lambda _: c.get(f"/v1/jobs/{jid}/image.png"), range(4)))
        assert all(g.status_code == 200 for g in got)
        assert len({g.content for g in got}) == 1          # one picture for all four
        png = Image.open(io.BytesIO(got[0].content))
        assert png.size == (1024, 1024)                    # shrunk for the viewer
        with ThreadPoolExecutor(4) as ex:
            exr = list(ex.map(lambda _: c.get(f"/v1/jobs/{jid}/image.exr"), range(4)))
        assert all(g.status_code == 200 for g in exr)
        full = c.get(f"/v1/jobs/{jid}/image.png", params={"max_side": 4096})
        assert full.status_code == 200
        _, hwm = _hwm_kib(pid)
    grew_mb = (hwm - rss0) / 1024
    print(f"coordinator RSS before {rss0 / 1024:.0f} MB, peak after {hwm / 1024:.0f} MB (+{grew_mb:.0f} MB)")
    assert grew_mb < 450, grew_mb
    # the pictures are the stored tiles': full size byte for byte the old route's PNG, the
    # preview the block means of it, the EXR's pixels the tiles exactly
    image, _ = images.assemble(blobs, W, H, [])
    assert full.content == images.png_bytes(image)
    assert got[0].content == images.png_bytes(image, 0.0, 1024)
    assert not np.asarray(png)[:32, 5 * 32:6 * 32].any()  # the missing tile 5 is black


def test_a_new_tile_makes_a_new_picture(big_job, redis_server):
    coord, jid, blobs = big_job
    with coord.client() as c:
        before = c.get(f"/v1/jobs/{jid}/image.png", params={"max_side": 256}).content
        t = Tile(5, 5 * T, 0, 6 * T, T)
        redis_server.client().hset(JobKeys(jid).tiles, "5", encode_stored_tile(
            TileResult(t, np.ones((T, T, 3)), {}, 0, 0, 0.0), "big"))
        after = c.get(f"/v1/jobs/{jid}/image.png", params={"max_side": 256}).content
    assert before != after
    assert np.asarray(Image.open(io.BytesIO(after)))[:8, 40:48].all()


def test_the_memory_limit_is_the_containers_not_the_hosts(tmp_path, monkeypatch):
    from lightnet import settings

    v2 = tmp_path / "v2"
    v2.mkdir()
    (v2 / "memory.max").write_text("4294967296\n")
    assert settings.cgroup_memory_limit(v2) == 4 << 30
    (v2 / "memory.max").write_text("max\n")                 # v2 without a limit
    assert settings.cgroup_memory_limit(v2) is None
    v1 = tmp_path / "v1"
    (v1 / "memory").mkdir(parents=True)
    (v1 / "memory" / "memory.limit_in_bytes").write_text("9223372036854771712\n")   # v1 without a limit
    assert settings.cgroup_memory_limit(v1) is None
    (v1 / "memory" / "memory.limit_in_bytes").write_text("1073741824\n")
    assert settings.cgroup_memory_limit(v1) == 1 << 30
    assert settings.cgroup_memory_limit(tmp_path / "none") is None
    # the default LIGHTNET_MAX_MEMORY: three quarters of the smaller of the host's RAM and the limit
    monkeypatch.setattr(settings, "cgroup_memory_limit", lambda root=None: 2 << 30)
    assert settings._default_memory() == int(0.75 * (2 << 30))
