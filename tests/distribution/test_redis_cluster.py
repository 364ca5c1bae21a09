"""lightnet on a Redis Cluster (issue 20): the URL, the key layout over hash slots, a gi frame and an
HTTP job on a real 3-master, 3-replica cluster with images identical to embedded, and kill -9 of the
master that holds a busy work stream mid-frame (the frame finishes with the identical image).
The other paths run against the cluster in test_redis_cluster_paths.py."""

from __future__ import annotations

import shutil
import threading

import numpy as np
import pytest
import redis
from redis.crc import key_slot

from lightnet.distribution.keys import JOB_PREFIX, JOBS_QUEUE, JOBS_RUNNING, SESSION_JOBS, JobKeys, SessionKeys
from lightnet.distribution.link import cluster_seeds, connect, is_cluster, redact
from lightnet.distribution.options import ClusterOptions
from lightnet.errors import ClusterError
from lightnet.cluster.frames import FrameDispatcher
from lightnet.cluster.local import wait_until

from helpers.cluster import FAST, REPO, cluster, embedded, left_behind, manifest, pathtrace_net, plugin_workers, settings
from helpers.coordinator import Coordinator, exr_from
from helpers.coordinator import embedded as embedded_job
from helpers.jobs import wait_job
from helpers.redis_cluster import RedisClusterHarness   # the session's cluster: fixture redis_cluster (conftest.py)
from helpers.scene_docs import scene_file

from distribution.test_groups import grouped_gi


SECURITY = REPO / "docs" / "security.md"


def slot(key: str) -> int:
    return key_slot(key.encode())


# -- the URL -------------------------------------------------------------------------------------

def test_a_cluster_url_names_its_seed_nodes_user_password_and_tls():
    seeds, kw = cluster_seeds("redis+cluster://app:s%40cret@10.0.0.1:7000,10.0.0.2:7001,[::1]:7002")
    assert seeds == [("10.0.0.1", 7000), ("10.0.0.2", 7001), ("::1", 7002)]
    assert kw["username"] == "app" and kw["password"] == "s@cret" and "ssl" not in kw
    seeds, kw = cluster_seeds("rediss+cluster://h:6380/0?ssl_ca_certs=/ca.pem")
    assert seeds == [("h", 6380)] and kw["ssl"] is True and kw["ssl_ca_certs"] == "/ca.pem"
    assert redact("redis+cluster://u:pw@h:1,h:2") == "redis+cluster://u:***@h:1,h:2"
    with pytest.raises(ClusterError, match="seed node 'h' is not host:port"):
        cluster_seeds("redis+cluster://h")
    with pytest.raises(ClusterError, match="only database 0"):
        cluster_seeds("redis+cluster://h:1/3")
    with pytest.raises(ClusterError, match=r"redis\+cluster://"):
        connect("http://h:1")


# -- the key layout ------------------------------------------------------------------------------

def test_control_keys_share_one_slot_and_data_keys_spread():
    k = SessionKeys("gi-0123456789")
    control = [k.record, k.dead, k.tiles, k.tile_results, k.ready, k.state, k.stats, k.slot("pt", 0),
               k.slot("pt", "mux"), k.group_slot("g", 1), k.setup_next("pm"), k.setup_claims("pm"),
               k.setup_results("pm"), k.setup_round("pm", 2, "next"), k.setup_build("pm"), k.setup_state("pm")]
    assert {slot(x) for x in control} == {slot(k.record)}     # Lua scripts and MGET touch these together
    data = [k.replica("pt", i) for i in range(8)] + [k.shared("pt"), k.mux_in("pt"), k.reply("c1"), k.reply("c2")]
    assert len({slot(x) for x in data}) == len(data)           # (these names happen to hash apart)
    assert slot(k.record) not in {slot(x) for x in data}
    # one caller's blobs share a slot (its batch UNLINK); the host's prefix checks still hold
    assert slot(k.blobs("c1") + "0") == slot(k.blobs("c1") + "7")
    assert k.reply("c1").startswith(k.replies) and (k.blobs("c1") + "0").startswith(k.all_blobs)
    # the job store's scripts move a job between queue, running set, record and lease: one slot
    j = JobKeys("j-1")
    assert {slot(x) for x in (JOBS_QUEUE, JOBS_RUNNING, SESSION_JOBS, j.record, j.tiles, j.events, j.lease,
                              JOB_PREFIX + "j-2")} == {slot(JOBS_QUEUE)}


def test_the_session_pattern_finds_every_key_of_the_session_and_no_other(redis_cluster):
    r = connect(redis_cluster.url)
    assert is_cluster(r)
    k, other = SessionKeys("pat-0123456789"), SessionKeys("pat-0123456789-x-aaaaaaaaaa")
    mine = [k.record, k.stats, k.replica("pt", 0), k.reply("c"), k.blobs("c") + "0"]
    for key in mine + [other.record, other.replica("pt", 0)]:
        r.set(key, b"1", px=60000)
    try:
        assert sorted(x.decode() for x in r.scan_iter(match=k.pattern)) == sorted(mine)
    finally:
        r.unlink(*mine, other.record, other.replica("pt", 0))   # several slots: the client splits it


# -- frames and jobs on the cluster --------------------------------------------------------------

@pytest.fixture(scope="module")
def cluster_workers(redis_cluster, tmp_path_factory):
    w = plugin_workers(redis_cluster.url, tmp_path_factory.mktemp("rc-workers"))
    names = [w.start("lightop").name for _ in range(2)]
    w.wait_alive(connect(redis_cluster.url), "lightop", names)
    yield w
    w.stop_all()


def test_a_gi_frame_on_a_redis_cluster_equals_embedded(redis_cluster, cluster_workers, tmp_path):
    m = grouped_gi("gicluster", replicas=2, group=None)   # direct, caustics, global, gather, indirect remote
    sp = scene_file(tmp_path, 24)
    st = settings(spp=1)
    ref = embedded(sp, m, st)
    coord = FrameDispatcher(redis_cluster.url, ClusterOptions(**FAST), local_renderer=True)
    res = coord.render(sp, m, st)
    assert np.array_equal(res.image, ref) and res.image.mean() > 0
    r = connect(redis_cluster.url)
    assert r.xlen(SessionKeys(coord.last_session).dead) == 0
    assert left_behind(r, coord.last_session) == []
    # the streams really were spread: the session's work streams live on more than one master
    masters = {redis_cluster.master_of(SessionKeys(coord.last_session).replica(n, i)).port
               for n in ("direct", "caustics", "indirect") for i in range(2)}
    assert len(masters) > 1


def test_an_http_job_on_a_redis_cluster_equals_embedded(redis_cluster, cluster_workers, tmp_path):
    with Coordinator(redis_cluster.url, tmp_path) as c, c.client() as http:
        sp = scene_file(tmp_path, 32)
        scene = http.post("/v1/scenes", content=sp.read_bytes(), headers={"Content-Type": "application/yaml"})
        assert scene.status_code == 201, scene.text
        j = http.post("/v1/jobs", json={"scene": scene.json()["id"], "network": "pathtrace", "spp": 2, "seed": 4,
                                        "tile_size": 16, "placement": "cluster"}).json()
        done = wait_job(http, j["id"], timeout=240)
        assert done["state"] == "done", done
        from helpers.coordinator import preset, sse
        manifest = {**preset("pathtrace"), "nodes": {n: {**nd, "placement": "cluster"}
                                                      for n, nd in preset("pathtrace")["nodes"].items()}}
        want, _ = embedded_job(sp, manifest, 2, 4, tile=16)
        got, _ = exr_from(http.get(f"/v1/jobs/{j['id']}/image.exr").content, tmp_path)
        assert np.array_equal(got, want) and got.mean() > 0
        events = sse(http, j["id"])            # the SSE stream, read by the async cluster client
        assert [d["state"] for _, k, d in events if k == "state"][-1] == "done"
        assert sum(1 for _, k, _ in events if k == "tile") == 4
        assert left_behind(connect(redis_cluster.url), done["session"]) == []


# -- failover ------------------------------------------------------------------------------------

def _lose_then_fail_over(rc, key: str) -> None:
    """What a failover that lost writes leaves: ``key`` gone (with its entries and group), then a
    graceful failover (CLUSTER FAILOVER on a replica: the epoch rises, nothing else is lost)."""
    connect(rc.url).delete(key)
    replica = next(n for n in rc.live() if n.role() == "slave")
    replica.client().execute_command("CLUSTER", "FAILOVER")


def test_a_work_stream_lost_in_a_failover_is_recreated_and_its_bundles_sent_again(
        redis_cluster, cluster_workers, tmp_path):
    m = pathtrace_net("lostwork", replicas=2)
    sp = scene_file(tmp_path, 32)
    st = settings(spp=2, tile=8)
    ref = embedded(sp, m, st)
    coord = FrameDispatcher(redis_cluster.url, ClusterOptions(**FAST), local_renderer=True)
    s = coord.open(sp, m, st)
    lost: list = []

    def progress(res, done, total):
        if not lost and done >= total // 4:
            lost.append(s.keys.replica("pt", 0))
            _lose_then_fail_over(redis_cluster, lost[0])
            # hold the frame until the coordinator saw the failover: the rest of it then depends on
            # the repair (the stream recreated, the bundles lost with it sent again)
            wait_until(lambda: s.beat.failovers, 20, "the coordinator to see the failover")
    try:
        s.wait_ready()
        res = s.render_frame(progress)
        assert lost and s.beat.failovers >= 1
    finally:
        s.close()
    redis_cluster.wait_ok()
    assert np.array_equal(res.image, ref) and res.image.mean() > 0


def test_a_tile_stream_lost_in_a_failover_fails_the_frame_saying_so(redis_cluster, cluster_workers, tmp_path):
    m = pathtrace_net("losttiles", replicas=1)
    sp = scene_file(tmp_path, 32)
    st = settings(spp=2, tile=8)
    coord = FrameDispatcher(redis_cluster.url, ClusterOptions(**FAST), local_renderer=True)
    s = coord.open(sp, m, st)
    lost: list = []

    def progress(res, done, total):
        if not lost:
            lost.append(s.keys.tiles)
            _lose_then_fail_over(redis_cluster, lost[0])
    try:
        s.wait_ready()
        with pytest.raises(ClusterError, match=r"failover lost writes Redis had acknowledged \(.*tiles gone\)"):
            s.render_frame(progress)
    finally:
        s.close()
    redis_cluster.wait_ok()


def test_kill_9_of_the_master_holding_a_busy_work_stream_mid_frame(tmp_path):
    """The frame goes on after the failover and gives the identical image; or, had Redis lost writes
    the channel could not send again, it fails saying so. Never a wrong image."""
    with RedisClusterHarness(tmp_path / "rc") as rc:
        w = plugin_workers(rc.url, tmp_path)
        procs = [w.start("lightop") for _ in range(2)]
        try:
            w.wait_alive(connect(rc.url), "lightop", [p.name for p in procs])
            m = pathtrace_net("failover", replicas=2)
            sp = scene_file(tmp_path, 40)
            st = settings(spp=4, tile=8)
            ref = embedded(sp, m, st)
            coord = FrameDispatcher(rc.url, ClusterOptions(**{**FAST, "reply_timeout": 60}), local_renderer=True)
            killed: list = []
            lock = threading.Lock()

            def progress(res, done, total):
                with lock:
                    if killed or done < total // 4:
                        return
                    rc.note_masters()
                    stream = SessionKeys(coord.last_session).replica("pt", 0)
                    node = rc.master_of(stream)
                    killed.append(node)
                    rc.kill(node)      # kill -9: the master of a stream bundles are flowing through
            s = coord.open(sp, m, st)
            try:
                s.wait_ready()
                try:
                    res = s.render_frame(progress)
                except ClusterError as exc:   # allowed only with a message that says Redis lost writes
                    assert killed and "lost" in str(exc), exc
                    return
                assert killed, "the frame ended before the kill"
                # The coordinator's heartbeat sees the failover (it polls the epoch about once a
                # second, so a frame that the callers' re-sends finished first may end before it).
                wait_until(lambda: s.beat.failovers >= 1, 30, "the coordinator to see the failover")
            finally:
                s.close()
            rc.wait_failover(killed[0])
            assert np.array_equal(res.image, ref) and res.image.mean() > 0
            r = connect(rc.url)
            assert r.xlen(s.keys.dead) == 0 and left_behind(r, s.sid) == []
        finally:
            w.stop_all()


# -- ACL users, as docs/security.md gives them, on every node ----------------------------------

def test_the_acl_users_of_docs_security_render_a_frame_on_a_cluster(workers_factory, tmp_path, monkeypatch):
    """The role users of docs/security.md, applied to every node of a 3-master cluster (ACLs are per
    node), each service as its own user with its password from the environment; no refused command."""
    rules = [line.split() for line in SECURITY.read_text().splitlines() if line.startswith("ACL SETUSER ")]
    roles = [r[2] for r in rules if r[2] != "default"]
    with RedisClusterHarness(tmp_path / "rc", masters=3, replicas=0) as rc:
        for node in rc.nodes:
            admin = node.client()
            for rule in rules:   # the default user goes off last
                admin.execute_command(*[w.replace("CHANGE-ME-", "test-pw-") for w in rule])
        seeds = ",".join(f"127.0.0.1:{n.port}" for n in rc.nodes)
        url = {role: f"redis+cluster://{role}@{seeds}" for role in roles}

        def start(role, kind, *args):
            monkeypatch.setenv("LIGHTNET_REDIS_PASSWORD", f"test-pw-{role}")
            return workers_factory(url[role]).start(kind, *args)
        procs = [start("lightop", "lightop") for _ in range(2)] + [start("renderer", "renderer"), start("mux", "mux")]
        monkeypatch.setenv("LIGHTNET_REDIS_PASSWORD", "test-pw-coordinator")
        watch = connect(url["coordinator"])
        waiter = workers_factory(url["coordinator"])
        waiter.wait_alive(watch, "lightop", [p.name for p in procs[:2]])
        waiter.wait_alive(watch, "renderer", [procs[2].name])
        waiter.wait_alive(watch, "mux", [procs[3].name])
        m = manifest("aclrc", {"pm": {"op": "photonmap", "placement": "cluster", "replicas": 2,
                                      "params": {"map": "global", "photons": 20000, "chunk_size": 4000, "k": 20}}},
                     "pm")
        sp, st = scene_file(tmp_path, 16), settings()
        res, coord = cluster(url["coordinator"], sp, m, st, local_renderer=False, mux="service")
        assert np.array_equal(res.image, embedded(sp, m, st))
        assert coord.last_report["renderers"] and "pm:mux" in coord.last_report["lighting"]
        for p in procs:
            assert p.poll() is None
            log = p.log.read_text()
            assert "NOPERM" not in log and "no permissions" not in log, log[-3000:]


def test_tls_and_a_password_on_a_cluster(workers_factory, tmp_path, monkeypatch):
    """rediss+cluster:// with a self-signed CA (the cluster bus and replication over TLS too) and the
    password from the environment: a frame renders; no CA or no password is refused."""
    from distribution.test_secrets import PW, _certificates
    if shutil.which("openssl") is None:
        pytest.fail("needs openssl (scripts/test.sh installs it)")
    with RedisClusterHarness(tmp_path / "rc", masters=3, replicas=0, password=PW,
                             tls=_certificates(tmp_path)) as rc:
        assert rc.url.startswith("rediss+cluster://") and PW not in rc.url
        seeds = rc.url.split("://", 1)[1].split("?")[0]
        monkeypatch.delenv("LIGHTNET_REDIS_PASSWORD", raising=False)
        with pytest.raises((redis.AuthenticationError, redis.ResponseError, redis.RedisClusterException)):
            connect(rc.url).ping()                                        # no password
        monkeypatch.setenv("LIGHTNET_REDIS_PASSWORD", PW)
        with pytest.raises((redis.ConnectionError, redis.RedisClusterException)):
            connect(f"rediss+cluster://{seeds}").ping()                   # the CA not trusted
        w = workers_factory(rc.url)
        p = w.start("lightop", "--network", "tlsrc")
        w.wait_alive(connect(rc.url), "lightop", [p.name])
        m = manifest("tlsrc", {"d": {"op": "direct", "placement": "cluster", "replicas": 1}}, "d")
        sp, st = scene_file(tmp_path, 16), settings()
        res, _ = cluster(rc.url, sp, m, st)
        assert np.array_equal(res.image, embedded(sp, m, st)) and res.image.mean() > 0
        assert PW not in p.log.read_text()
