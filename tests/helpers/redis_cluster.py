"""A real Redis Cluster on loopback ports for the tests: 3 masters and 3 replicas.

Six ``redis-server --cluster-enabled yes`` processes (no persistence, each in its own folder), joined
by ``redis-cli --cluster create ... --cluster-replicas 1 --cluster-yes``, ready once every node says
``cluster_state:ok``. ``cluster-node-timeout`` is short (1 s) so that a killed master fails over within
a few seconds (the failover tests). ``url`` is the ``redis+cluster://`` URL lightnet accepts.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest
import redis

from lightnet.distribution.link import connect
from lightnet.cluster.local import RedisServer, free_port, tail, wait_until
from lightnet.errors import ClusterError

NODE_TIMEOUT_MS = 1000


class ClusterNode(RedisServer):
    """One node of the cluster: a RedisServer with cluster mode on (its nodes file in its folder)."""

    def __init__(self, workdir: Path, password: str | None = None, tls: tuple[Path, Path, Path] | None = None):
        workdir.mkdir(parents=True, exist_ok=True)
        super().__init__(workdir, password=password, tls=tls)
        self.bus_port = free_port()
        self.args += ["--cluster-enabled", "yes", "--cluster-config-file", f"nodes-{self.port}.conf",
                      "--cluster-node-timeout", str(NODE_TIMEOUT_MS),
                      # the bus port of its own: port + 10000 may be taken, or past 65535
                      "--cluster-port", str(self.bus_port),
                      # a replica takes over whatever its replication offset: the failover tests
                      # kill a master mid-frame and want a new one, not a cluster that waits forever
                      "--cluster-replica-validity-factor", "0",
                      "--cluster-allow-reads-when-down", "no",
                      # a replica syncs at once (not 5 s later): writes made just after the start
                      # are on a replica before a test kills their master
                      "--repl-diskless-sync-delay", "0"]
        if password is not None:   # replicas authenticate to their master with it
            self.args += ["--masterauth", password]
        if tls is not None:        # the cluster bus and replication over TLS as well
            self.args += ["--tls-cluster", "yes", "--tls-replication", "yes"]

    def info(self) -> dict[str, str]:
        raw = self.client(socket_timeout=2).execute_command("CLUSTER", "INFO")
        text = raw.decode() if isinstance(raw, bytes) else raw
        return dict(line.split(":", 1) for line in text.strip().splitlines() if ":" in line)

    def role(self) -> str:
        return self.client(socket_timeout=2).info("replication")["role"]


class RedisClusterHarness:
    """``masters`` masters with ``replicas`` replicas each, on free loopback ports under ``workdir``;
    ``password`` required of clients, ``tls`` = (CA, certificate, key): TLS only (``url`` is then
    ``rediss+cluster://...?ssl_ca_certs=CA``, without the password)."""

    def __init__(self, workdir: Path | str, masters: int = 3, replicas: int = 1, password: str | None = None,
                 tls: tuple[Path, Path, Path] | None = None):
        self.workdir = Path(workdir)
        self.masters, self.replicas = masters, replicas
        self.password, self.tls = password, tls
        self.nodes = [ClusterNode(self.workdir / f"node{i}", password, tls) for i in range(masters * (1 + replicas))]
        seeds = ",".join(f"127.0.0.1:{n.port}" for n in self.nodes)
        self.url = f"rediss+cluster://{seeds}?ssl_ca_certs={tls[0]}" if tls else f"redis+cluster://{seeds}"

    def start(self, timeout: float = 60) -> "RedisClusterHarness":
        cli = shutil.which("redis-cli")
        if cli is None:
            raise ClusterError("redis-cli is not on PATH (it comes with redis-server)")
        try:
            for n in self.nodes:
                n.start()
            if self.masters >= 3:
                args = [cli, "--cluster", "create", *(f"127.0.0.1:{n.port}" for n in self.nodes),
                        "--cluster-replicas", str(self.replicas), "--cluster-yes"]
                if self.password is not None:
                    args += ["-a", self.password, "--no-auth-warning"]
                if self.tls is not None:
                    args += ["--tls", "--cacert", str(self.tls[0])]
                out = subprocess.run(args, capture_output=True, text=True, timeout=timeout)
                if out.returncode != 0:
                    raise ClusterError(f"redis-cli --cluster create failed: {out.stdout[-2000:]}{out.stderr[-2000:]}")
            else:
                self._assign_slots()
            self.wait_ok(timeout)
        except BaseException:
            self.stop()
            raise
        return self

    def _assign_slots(self) -> None:
        """Fewer than 3 masters (the 1-master bench; redis-cli refuses to create those): the slots
        split by hand, the nodes introduced to each other. No replicas."""
        if self.replicas:
            raise ClusterError("replicas need at least 3 masters (redis-cli --cluster create)")
        step = 16384 // self.masters
        for i, n in enumerate(self.nodes):
            hi = 16383 if i == self.masters - 1 else (i + 1) * step - 1
            n.client().execute_command("CLUSTER", "ADDSLOTSRANGE", i * step, hi)
            if i:
                self.nodes[0].client().execute_command("CLUSTER", "MEET", "127.0.0.1", n.port, n.bus_port)

    def live(self) -> list[ClusterNode]:
        return [n for n in self.nodes if n.proc is not None and n.proc.poll() is None]

    def wait_ok(self, timeout: float = 60) -> None:
        """Until every live node reports ``cluster_state:ok`` and sees the same number of masters
        serving slots (after a failover: the promoted replica counted)."""
        def ok() -> bool:
            try:
                infos = [n.info() for n in self.live()]
            except (redis.ConnectionError, redis.TimeoutError, redis.ResponseError):
                return False
            if not all(i.get("cluster_state") == "ok" and i.get("cluster_size") == str(self.masters)
                       for i in infos):
                return False
            # and every replica has its master's data (a failover loses nothing written before this)
            try:
                reps = [n.client(socket_timeout=2).info("replication") for n in self.live()]
            except (redis.ConnectionError, redis.TimeoutError):
                return False
            return all(i.get("master_link_status") == "up" and not i.get("master_sync_in_progress")
                       for i in reps if i["role"] == "slave")
        wait_until(ok, timeout, "cluster_state:ok on every node, every replica in sync", poll=0.1,
                   logs=[n.log for n in self.nodes])

    def master_of(self, key: str) -> ClusterNode:
        """The live node that is master for ``key``'s hash slot now."""
        probe = self.live()[0].client(socket_timeout=2)
        slot = int(probe.execute_command("CLUSTER", "KEYSLOT", key))
        for start, end, master, *_ in probe.execute_command("CLUSTER", "SLOTS"):
            if int(start) <= slot <= int(end):
                port = int(master[1])
                return next(n for n in self.nodes if n.port == port)
        raise ClusterError(f"no master serves slot {slot} of {key!r}")

    def wait_failover(self, dead: ClusterNode, timeout: float = 30) -> ClusterNode:
        """After ``dead`` (a master) was killed: until a replica took its slots and the cluster is ok
        again; returns the new master."""
        def promoted():
            for n in self.live():
                try:
                    if n.role() == "master" and n.port not in self._masters_before:
                        return n
                except (redis.ConnectionError, redis.TimeoutError):
                    continue
            return None
        new = wait_until(promoted, timeout, f"a replica of {dead.port} to take over", poll=0.1,
                         logs=[n.log for n in self.live()])
        self.wait_ok(timeout)
        return new

    def note_masters(self) -> None:
        """Remember which nodes are masters now (wait_failover looks for a new one)."""
        self._masters_before = {n.port for n in self.live() if n.role() == "master"}

    def kill(self, node: ClusterNode) -> None:
        node.kill()

    def stop(self) -> None:
        for n in self.nodes:
            n.kill()

    def logs(self) -> str:
        return "".join(f"\n--- {n.log}:\n{tail(n.log, 800)}" for n in self.nodes)

    def __enter__(self) -> "RedisClusterHarness":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()



@pytest.fixture(scope="session")
def redis_cluster(tmp_path_factory):
    """A running 3-master, 3-replica Redis Cluster (RedisClusterHarness), one per test session
    (tests/distribution/conftest.py imports it for that folder)."""
    with RedisClusterHarness(tmp_path_factory.mktemp("redis-cluster")) as c:
        yield c


class ClusterAsServer:
    """What the single-Redis tests use of their ``redis_server`` (``url``, ``client()``), for a
    cluster: the client is a RedisCluster (the same single-key commands, routed by slot). A module
    that overrides ``redis_server`` with one runs its imported single-Redis tests on the cluster."""

    def __init__(self, harness: RedisClusterHarness):
        self.harness = harness
        self.url = harness.url

    def client(self, socket_timeout: float = 5):
        return connect(self.url)


# What a command naming keys of two slots meets: redis-py's own refusals, or Redis's CROSSSLOT.
CROSS_SLOT = re.compile(r"CROSSSLOT|must map to the same key slot|don't hash to the same slot|"
                        r"only one key is accepted|non local key|RedisClusterException")


def assert_no_cross_slot(harness: RedisClusterHarness, logs: Path) -> None:
    """No node counted a CROSSSLOT error, and no process logged a cross-slot refusal in any ``*.log``
    under ``logs`` (workers, coordinators; redis-server logs skipped)."""
    for node in harness.live():
        stats = node.client().info("errorstats")
        assert not any("CROSSSLOT" in k for k in stats), (node.port, stats)
    bad = []
    for log in Path(logs).rglob("*.log"):
        if log.name.startswith("redis-"):
            continue
        bad += [f"{log}: {line}" for line in log.read_text(errors="replace").splitlines() if CROSS_SLOT.search(line)]
    assert bad == []
