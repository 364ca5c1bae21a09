"""Issue 24, item 7: the Helm chart hardened. Every pod runs as the release's ServiceAccount without
its token, under the RuntimeDefault seccomp profile, non-root, every container with a read-only
root filesystem, no privilege escalation and no capabilities (lightnet's containers write only to
their /tmp and kernel-cache emptyDirs, the coordinator also to its data volume, Redis to /data);
an optional ServiceMonitor checked against prometheus-operator's CRD schema (tests/deploy/data);
`helm test`'s Pod, whose command is run here against a real coordinator; and the Redis password on
no command line, in the chart and in compose: redis-server gets it on stdin (the chart's own start
script is run here with a real redis-server), the services from LIGHTNET_REDIS_PASSWORD."""

from __future__ import annotations

import copy
import os
import shutil
import subprocess
import sys
import time

import jsonschema
import pytest
import redis
import yaml
from redis.backoff import NoBackoff
from redis.retry import Retry

from lightnet.cluster.local import free_port

from .chart import CHART, DATA, RELEASE, REPO, by_kind, compose, container, helm, need_helm, render, secret_value
from .test_helm_chart import k8s_validate, strict

FULL = f"{RELEASE}-lightnet"
SA = FULL
SERVICE_ROLES = ("coordinator", "renderer", "lightop", "mux")
SCRATCH = {"/tmp": "tmp", "/opt/lightnet/numba-cache": "numba-cache"}
SERVICE_MONITOR_SCHEMA = strict(yaml.safe_load((DATA / "prometheus-operator-servicemonitor-v1.schema.yaml").read_text()))
# a password that Redis's config parser and the shell would both mangle unless quoted right
TRICKY_PW = 'pa"ss\\wo rd$HOME`x`'


@pytest.fixture(scope="module")
def docs():
    need_helm()
    return render("metrics.serviceMonitor.enabled=true")


@pytest.fixture(scope="module")
def cluster_docs():
    need_helm()
    return render("redis.cluster.enabled=true")


def pods(docs: list[dict]) -> dict[str, dict]:
    """Every pod spec the chart makes: of Deployments, StatefulSets, Jobs and (helm test) Pods."""
    out = {}
    for d in docs:
        if d["kind"] in ("Deployment", "StatefulSet", "Job"):
            out[f'{d["kind"]}/{d["metadata"]["name"]}'] = d["spec"]["template"]["spec"]
        elif d["kind"] == "Pod":
            out[f'Pod/{d["metadata"]["name"]}'] = d["spec"]
    return out


def all_containers(spec: dict) -> list[dict]:
    return spec.get("initContainers", []) + spec["containers"]


def client(port: int, password: str | None = None) -> redis.Redis:
    """A plain client that does not retry (redis-py retries a refused AUTH for seconds otherwise)."""
    return redis.Redis(port=port, password=password, socket_timeout=2, retry=Retry(NoBackoff(), 0))


def redis_script(docs: list[dict], statefulset: str) -> list[str]:
    (c,) = by_kind(docs, "StatefulSet")[statefulset]["spec"]["template"]["spec"]["containers"]
    return c["command"]


# -- ServiceAccount and security contexts ---------------------------------------------------------

@pytest.mark.parametrize("which", ["docs", "cluster_docs"])
def test_every_pod_runs_as_the_release_service_account_without_its_token(which, request):
    d = request.getfixturevalue(which)
    (sa,) = by_kind(d, "ServiceAccount").values()
    assert sa["metadata"]["name"] == SA and sa["automountServiceAccountToken"] is False
    k8s_validate(sa)
    specs = pods(d)
    assert len(specs) == (6 if which == "docs" else 7)   # 4 Deployments, Redis, the test Pod (+ the create Job)
    for name, spec in specs.items():
        assert spec["serviceAccountName"] == SA, name
        assert spec["automountServiceAccountToken"] is False, name
    # no Role or RoleBinding: the account may do nothing
    assert not {x["kind"] for x in d} & {"Role", "RoleBinding", "ClusterRole", "ClusterRoleBinding"}


def test_an_existing_service_account_instead():
    docs = render("serviceAccount.create=false", "serviceAccount.name=mine")
    assert not by_kind(docs, "ServiceAccount")
    assert {s["serviceAccountName"] for s in pods(docs).values()} == {"mine"}
    assert all(s["automountServiceAccountToken"] is False for s in pods(docs).values())


@pytest.mark.parametrize("which", ["docs", "cluster_docs"])
def test_every_pod_and_container_is_hardened(which, request):
    for name, spec in pods(request.getfixturevalue(which)).items():
        sc = spec["securityContext"]
        assert sc["seccompProfile"] == {"type": "RuntimeDefault"}, name
        assert sc["runAsNonRoot"] is True and sc["runAsUser"] > 0, name
        for c in all_containers(spec):
            csc = c["securityContext"]
            where = f'{name} {c["name"]}'
            assert csc["readOnlyRootFilesystem"] is True, where
            assert csc["allowPrivilegeEscalation"] is False, where
            assert csc["capabilities"] == {"drop": ["ALL"]}, where
            assert c["resources"]["limits"]["memory"], where


def test_lightnet_containers_write_only_to_their_scratch_volumes(docs):
    """The writable places: /tmp and the kernel cache as emptyDirs (the cache first filled from the
    image by the init container, so kernels load, not compile), and the coordinator's /data."""
    env = (REPO / "Dockerfile").read_text()
    assert "NUMBA_CACHE_DIR=/opt/lightnet/numba-cache" in env   # the image's cache is where the chart mounts it
    for role in SERVICE_ROLES:
        spec = by_kind(docs, "Deployment")[f"{FULL}-{role}"]["spec"]["template"]["spec"]
        volumes = {v["name"]: v for v in spec["volumes"]}
        mounts = {m["mountPath"]: m["name"] for m in container(docs, role)["volumeMounts"]}
        for path, vol in SCRATCH.items():
            assert mounts[path] == vol and volumes[vol]["emptyDir"] == {}, (role, path)
        writable = {p for p, v in mounts.items() if "emptyDir" in volumes[v] or "persistentVolumeClaim" in volumes[v]}
        assert writable == set(SCRATCH) | ({"/data"} if role == "coordinator" else set()), role
        (init,) = spec["initContainers"]
        assert init["image"] == container(docs, role)["image"]
        assert init["command"] == ["cp", "-a", "/opt/lightnet/numba-cache/.", "/seed/"]
        assert init["volumeMounts"] == [{"name": "numba-cache", "mountPath": "/seed"}]


def test_the_hardened_manifests_are_valid_kubernetes(docs, cluster_docs):
    for d in docs + cluster_docs:
        if d["kind"] != "ServiceMonitor":
            k8s_validate(d)


@pytest.mark.parametrize("sets", [["metrics.serviceMonitor.enabled=true"],
                                  ["serviceAccount.create=false"]])
def test_helm_lint(sets):
    need_helm()
    args = ["lint", "--strict", str(CHART)]
    for s in sets:
        args += ["--set", s]
    p = helm(*args)
    assert p.returncode == 0 and "0 chart(s) failed" in p.stdout, p.stdout + p.stderr


# -- ServiceMonitor -------------------------------------------------------------------------------

def test_no_service_monitor_by_default():
    assert not by_kind(render(), "ServiceMonitor")


def test_the_service_monitor_matches_the_crd_schema_and_the_coordinator_service(docs):
    (sm,) = by_kind(docs, "ServiceMonitor").values()
    assert sm["apiVersion"] == "monitoring.coreos.com/v1"
    jsonschema.validate(sm["spec"], SERVICE_MONITOR_SCHEMA["properties"]["spec"])
    jsonschema.validate(sm, SERVICE_MONITOR_SCHEMA)
    svc = by_kind(docs, "Service")[f"{FULL}-coordinator"]
    # it selects the coordinator's Service (and no other) and scrapes a port that Service names
    for k, v in sm["spec"]["selector"]["matchLabels"].items():
        assert svc["metadata"]["labels"][k] == v
    others = [s for n, s in by_kind(docs, "Service").items() if n != svc["metadata"]["name"]]
    assert all(any(s["metadata"]["labels"].get(k) != v for k, v in sm["spec"]["selector"]["matchLabels"].items())
               for s in others)
    (ep,) = sm["spec"]["endpoints"]
    assert ep["port"] in {p["name"] for p in svc["spec"]["ports"]} and ep["path"] == "/metrics"


def test_the_crd_check_rejects_a_broken_service_monitor(docs):
    sm = copy.deepcopy(next(iter(by_kind(docs, "ServiceMonitor").values())))
    sm["spec"]["endpoints"][0]["interval"] = "30 seconds"       # not a Prometheus duration
    with pytest.raises(jsonschema.ValidationError, match="30 seconds"):
        jsonschema.validate(sm, SERVICE_MONITOR_SCHEMA)
    sm["spec"]["endpoints"][0]["interval"] = "30s"
    sm["spec"]["endpoints"][0]["scrapeInterval"] = "30s"         # Prometheus's config name, not the CRD's
    with pytest.raises(jsonschema.ValidationError, match="scrapeInterval"):
        jsonschema.validate(sm, SERVICE_MONITOR_SCHEMA)


def test_service_monitor_values_are_checked():
    p = helm("template", RELEASE, str(CHART), "--set", "metrics.serviceMonitor.enabled=true",
             "--set", "metrics.serviceMonitor.interval=soon")
    assert p.returncode != 0 and "interval" in p.stderr, p.stderr
    docs = render("metrics.serviceMonitor.enabled=true", "metrics.serviceMonitor.labels.release=prom")
    (sm,) = by_kind(docs, "ServiceMonitor").values()
    assert sm["metadata"]["labels"]["release"] == "prom"


# -- helm test ------------------------------------------------------------------------------------

def helm_test_pod(docs) -> dict:
    (pod,) = by_kind(docs, "Pod").values()
    return pod


def run_test_pod(pod: dict, url: str, wait_s: str) -> subprocess.CompletedProcess:
    """The test Pod's command as Kubernetes runs it (its env, its command), ``url`` for the Service."""
    (c,) = pod["spec"]["containers"]
    env = {e["name"]: e["value"] for e in c["env"]}
    env.update(COORDINATOR_URL=url, WAIT_S=wait_s)
    assert c["command"][0] == "python"
    return subprocess.run([sys.executable, *c["command"][1:]], env={**os.environ, **env},
                          capture_output=True, text=True, timeout=120)


def test_helm_test_pod_uses_the_chart_image_and_the_coordinator_service(docs):
    pod = helm_test_pod(docs)
    assert pod["metadata"]["annotations"]["helm.sh/hook"] == "test"
    assert pod["spec"]["restartPolicy"] == "Never"
    (c,) = pod["spec"]["containers"]
    assert c["image"] == container(docs, "coordinator")["image"]     # the chart's own image, not a public one
    env = {e["name"]: e["value"] for e in c["env"]}
    svc = by_kind(docs, "Service")[f"{FULL}-coordinator"]
    assert env["COORDINATOR_URL"] == f'http://{svc["metadata"]["name"]}:{svc["spec"]["ports"][0]["port"]}'


def test_helm_test_pod_passes_against_a_live_coordinator_and_fails_without_one(docs, redis_server, tmp_path):
    from helpers.coordinator import Coordinator
    pod = helm_test_pod(docs)
    with Coordinator(redis_server.url, tmp_path) as coord:
        ok = run_test_pod(pod, coord.url, "30")
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert "/healthz: 200" in ok.stdout and "/readyz: 200" in ok.stdout
    t0 = time.monotonic()
    bad = run_test_pod(pod, f"http://127.0.0.1:{free_port()}", "2")
    assert bad.returncode != 0 and "/healthz" in bad.stderr
    assert time.monotonic() - t0 < 30


# -- the Redis password on no command line ----------------------------------------------------------

def no_secret_on_a_command_line(docs: list[dict], password: str) -> None:
    for name, spec in pods(docs).items():
        for c in all_containers(spec):
            argv = " ".join(c.get("command", []) + c.get("args", []))
            assert password not in argv, name
            assert "--requirepass" not in argv and "--masterauth" not in argv, name
            # no $(VAR) of a variable from a Secret: Kubernetes would expand it into the argv
            secret_vars = {e["name"] for e in c.get("env", []) if "secretKeyRef" in e.get("valueFrom", {})}
            assert not any(f"$({v})" in argv for v in secret_vars), name


def test_no_password_on_a_command_line_in_the_chart(tmp_path):
    pw = "chart-pw-0123456789"
    for sets in ((), ("redis.cluster.enabled=true",)):
        d = render(*sets, "metrics.serviceMonitor.enabled=true", values={"redis": {"password": pw}}, tmp_path=tmp_path)
        assert secret_value(d, f"{FULL}-secrets", "redis-password") == pw
        assert pw not in secret_value(d, f"{FULL}-secrets", "redis-url")
        no_secret_on_a_command_line(d, pw)


def test_no_password_on_a_command_line_in_compose():
    pw = "compose-pw-0123456789"
    services = compose({"REDIS_PASSWORD": pw, "LIGHTNET_API_TOKEN": "tok"})["services"]
    for name, s in services.items():
        cmd = s.get("command", [])
        assert pw not in (cmd if isinstance(cmd, str) else " ".join(cmd)), name
        assert pw not in s["environment"].get("LIGHTNET_REDIS", ""), name
    for role in SERVICE_ROLES:
        assert services[role]["environment"]["LIGHTNET_REDIS_PASSWORD"] == pw
    # the redis image's entrypoint drops root only for a command starting with redis-server: the
    # start script's shell is run as the image's redis user instead
    for name in ("redis", "redis-c1", "redis-c2", "redis-c3"):
        assert services[name]["user"] == "redis" and services[name]["command"][:2] == ["sh", "-c"], name


@pytest.mark.skipif(shutil.which("redis-server") is None, reason="redis-server not installed")
@pytest.mark.parametrize("which, statefulset", [("docs", f"{FULL}-redis"),
                                                ("cluster_docs", f"{FULL}-redis-cluster")])
def test_the_chart_redis_start_script_sets_the_password_off_the_command_line(which, statefulset, request, tmp_path,
                                                                             monkeypatch):
    """The chart's start script, run by sh with a real redis-server (the data dir and a port swapped
    in): Redis needs the password, takes it (quotes, backslash, space, $ and backquotes intact),
    and neither its command line nor a shell left behind shows it; the services' own connect
    reaches it with the URL that has no password and LIGHTNET_REDIS_PASSWORD."""
    cmd = redis_script(request.getfixturevalue(which), statefulset)
    assert cmd[:2] == ["sh", "-c"]
    port = free_port()
    # (a cluster node's bus port is port + 10000 unless set: set it, a free port may be above 55535)
    script = cmd[2].replace("--dir /data", f"--dir {tmp_path} --port {port} --cluster-port {free_port()}"
                            if which == "cluster_docs" else f"--dir {tmp_path} --port {port}")
    script = script.replace("/data/nodes.conf", str(tmp_path / "nodes.conf"))
    assert f"--port {port}" in script
    env = {"PATH": os.environ["PATH"], "REDISCLI_AUTH": TRICKY_PW, "POD_NAME": "node-0"}
    proc = subprocess.Popen(["sh", "-c", script], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 20
        while True:
            try:
                client(port, TRICKY_PW).ping()
                break
            except redis.ConnectionError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise AssertionError(f"redis did not start: {proc.stdout.read().decode()}")
                time.sleep(0.1)
        with pytest.raises(redis.AuthenticationError):
            client(port).ping()
        with pytest.raises(redis.AuthenticationError):
            client(port, "wrong").ping()
        # sh exec'd redis-server: the process started is the server, its argv holds no password
        with open(f"/proc/{proc.pid}/comm") as f:
            assert f.read().strip().startswith("redis-server")
        with open(f"/proc/{proc.pid}/cmdline", "rb") as f:
            assert TRICKY_PW.encode() not in f.read()
        if which == "docs":
            from lightnet.distribution.link import connect
            monkeypatch.setenv("LIGHTNET_REDIS_PASSWORD", TRICKY_PW)
            assert connect(f"redis://127.0.0.1:{port}/0", retries=0).ping()
        else:
            r = client(port, TRICKY_PW)
            assert r.config_get("masterauth")["masterauth"] == TRICKY_PW
            assert r.info("cluster")["cluster_enabled"] == 1
    finally:
        proc.terminate()
        proc.wait(10)
