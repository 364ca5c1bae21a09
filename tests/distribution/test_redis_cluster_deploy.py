"""Deploying on a Redis Cluster (issue 20, item 3): the Helm chart's redis.cluster option (a
StatefulSet of cluster nodes and the Job that joins them) and an external cluster URL, the compose
profile redis-cluster; and item 6: without them, one Redis, rendered as before. Offline: helm
template and docker-compose.yml read as tests/deploy does."""

from __future__ import annotations

import pytest

from lightnet.distribution.link import cluster_seeds

from deploy.chart import RELEASE, by_kind, compose, container, helm, need_helm, render, secret_value
from deploy.test_helm_chart import k8s_validate

SECRET = f"{RELEASE}-lightnet-secrets"
NODES = f"{RELEASE}-lightnet-redis-cluster"


@pytest.fixture(scope="module")
def cluster_docs():
    need_helm()
    return render("redis.cluster.enabled=true", "redis.cluster.masters=3", "redis.cluster.replicasPerMaster=1")


def test_the_chart_runs_a_redis_cluster_and_every_service_gets_its_url(cluster_docs):
    for d in cluster_docs:
        k8s_validate(d)
    sets = by_kind(cluster_docs, "StatefulSet")
    assert list(sets) == [NODES]                 # the cluster's nodes, not the one Redis
    nodes = sets[NODES]["spec"]
    assert nodes["replicas"] == 6
    (redis_c,) = nodes["template"]["spec"]["containers"]
    script = redis_c["command"][-1]   # the password on stdin, not the command line (test_chart_hardening.py)
    assert "--cluster-enabled yes" in script and 'masterauth "$pw"' in script and "--requirepass" not in script
    assert redis_c["readinessProbe"] and redis_c["resources"]["limits"]["memory"]
    job = by_kind(cluster_docs, "Job")[f"{NODES}-create"]
    script = job["spec"]["template"]["spec"]["containers"][0]["command"][-1]
    assert "--cluster create" in script and "--cluster-replicas 1" in script
    url = secret_value(cluster_docs, SECRET, "redis-url")
    seeds, kw = cluster_seeds(url)
    assert seeds == [(f"{NODES}-{i}.{NODES}", 6379) for i in range(6)]
    assert kw.get("password") is None     # the services read it from LIGHTNET_REDIS_PASSWORD
    for role in ("coordinator", "renderer", "lightop", "mux"):
        env = {e["name"]: e for e in container(cluster_docs, role)["env"]}
        assert env["LIGHTNET_REDIS"]["valueFrom"]["secretKeyRef"]["key"] == "redis-url"
        assert env["LIGHTNET_REDIS_PASSWORD"]["valueFrom"]["secretKeyRef"]["key"] == "redis-password"


@pytest.mark.parametrize("sets", [["redis.cluster.enabled=true"],
                                  ["redis.enabled=false", r"redis.external.url=redis+cluster://:pw@a:6379\,b:6379"]])
def test_helm_lint_with_a_cluster(sets):
    need_helm()
    args = ["lint", "--strict", "helm/lightnet"]
    for s in sets:
        args += ["--set", s]
    p = helm(*args)
    assert p.returncode == 0 and "0 chart(s) failed" in p.stdout, p.stdout + p.stderr


def test_an_external_cluster_by_url_and_the_schema_refuses_two_masters():
    need_helm()
    docs = render("redis.enabled=false", r"redis.external.url=rediss+cluster://:pw@a:6379\,b:6379")   # --set: \, is a comma
    assert "StatefulSet" not in {d["kind"] for d in docs}
    assert secret_value(docs, SECRET, "redis-url") == "rediss+cluster://:pw@a:6379,b:6379"
    p = helm("template", RELEASE, "helm/lightnet", "--set", "redis.cluster.enabled=true",
             "--set", "redis.cluster.masters=2")
    assert p.returncode != 0 and "masters" in p.stderr


def test_without_the_cluster_options_one_redis_renders_as_before():
    need_helm()
    docs = render()
    assert list(by_kind(docs, "StatefulSet")) == [f"{RELEASE}-lightnet-redis"]
    assert "Job" not in {d["kind"] for d in docs}
    assert secret_value(docs, SECRET, "redis-url") == f"redis://{RELEASE}-lightnet-redis:6379/0"
    services = compose({"REDIS_PASSWORD": "pw"})["services"]
    assert services["lightop"]["environment"]["LIGHTNET_REDIS"] == "redis://redis:6379/0"
    assert services["lightop"]["environment"]["LIGHTNET_REDIS_PASSWORD"] == "pw"


def test_the_compose_profile_runs_three_cluster_nodes_and_the_services_may_use_them():
    env = {"REDIS_PASSWORD": "s3cr3t-pw", "LIGHTNET_REDIS_SCHEME": "redis+cluster",
           "LIGHTNET_REDIS_HOSTS": "redis-c1:6379,redis-c2:6379,redis-c3:6379"}
    services = compose(env)["services"]
    nodes = [n for n in services if n.startswith("redis-c") and n != "redis-cluster-init"]
    assert nodes == ["redis-c1", "redis-c2", "redis-c3"]
    for n in nodes + ["redis-cluster-init"]:
        assert services[n]["profiles"] == ["redis-cluster"]     # off unless asked for
    for n in nodes:
        cmd = services[n]["command"]   # the password on stdin, from REDISCLI_AUTH
        assert "--cluster-enabled yes" in cmd[-1] and 'masterauth "$pw"' in cmd[-1]
        assert not any("s3cr3t-pw" in part for part in cmd) and services[n]["environment"]["REDISCLI_AUTH"] == "s3cr3t-pw"
    assert "--cluster create redis-c1:6379 redis-c2:6379 redis-c3:6379" in services["redis-cluster-init"]["command"][-1]
    url = services["lightop"]["environment"]["LIGHTNET_REDIS"]
    seeds, kw = cluster_seeds(url)
    assert seeds == [("redis-c1", 6379), ("redis-c2", 6379), ("redis-c3", 6379)] and kw.get("password") is None
    assert services["lightop"]["environment"]["LIGHTNET_REDIS_PASSWORD"] == "s3cr3t-pw"
