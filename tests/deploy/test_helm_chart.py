"""The Helm chart, checked offline: lint, render with default values and with KEDA on, validate every
manifest against the Kubernetes schemas (kubernetes-validate, strict) and the ScaledObjects against
KEDA's CRD schema (tests/deploy/data). Skipped where helm is not installed (scripts/ci-helm.sh
builds it)."""

from __future__ import annotations

import copy

import jsonschema
import pytest
import yaml

from .chart import CHART, DATA, RELEASE, by_kind, container, helm, need_helm, render, secret_value

K8S_VERSION = "1.30.0"
WORKERS = ("renderer", "lightop", "mux")


def k8s_validate(doc: dict) -> None:
    import kubernetes_validate
    kubernetes_validate.validate(doc, K8S_VERSION, strict=True)


def strict(schema):
    """KEDA's schema as the API server applies it with strict field validation: no unknown fields."""
    if isinstance(schema, list):
        return [strict(v) for v in schema]
    if not isinstance(schema, dict):
        return schema
    out = {k: ({name: strict(sub) for name, sub in v.items()} if k == "properties" else strict(v))
           for k, v in schema.items()}
    if schema.get("type") == "object" and "properties" in schema and "additionalProperties" not in schema:
        out["additionalProperties"] = False
    return out


KEDA_SCHEMA = strict(yaml.safe_load((DATA / "keda-scaledobject-v1alpha1.schema.yaml").read_text()))


@pytest.fixture(scope="module")
def default_docs():
    need_helm()
    return render()


@pytest.fixture(scope="module")
def keda_docs():
    need_helm()
    return render("autoscaling.keda.enabled=true")


@pytest.mark.parametrize("sets", [[], ["autoscaling.keda.enabled=true"], ["redis.enabled=false",
                                  "redis.external.url=redis://:pw@redis.example:6379/0"]])
def test_helm_lint(sets):
    need_helm()
    args = ["lint", "--strict", str(CHART)]
    for s in sets:
        args += ["--set", s]
    p = helm(*args)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "0 chart(s) failed" in p.stdout


def test_default_manifests_are_valid_kubernetes(default_docs):
    kinds = sorted(d["kind"] for d in default_docs)
    assert kinds.count("Deployment") == 4 and kinds.count("PodDisruptionBudget") == 4
    assert kinds.count("HorizontalPodAutoscaler") == 3 and "ScaledObject" not in kinds
    for kind in ("StatefulSet", "Secret", "ConfigMap", "PersistentVolumeClaim"):
        assert kind in kinds
    for d in default_docs:
        k8s_validate(d)


def test_every_container_has_probes_requests_and_limits(default_docs):
    pods = [d["spec"]["template"]["spec"] for d in default_docs if d["kind"] in ("Deployment", "StatefulSet")]
    assert len(pods) == 5
    for spec in pods:
        for c in spec["containers"]:
            assert c["readinessProbe"] and c["livenessProbe"], c["name"]
            assert c["resources"]["requests"]["memory"] and c["resources"]["limits"]["memory"], c["name"]
    for role in ("coordinator", *WORKERS):
        spec = by_kind(default_docs, "Deployment")[f"{RELEASE}-lightnet-{role}"]["spec"]["template"]["spec"]
        assert spec["securityContext"]["runAsNonRoot"] is True


def test_keda_scaled_objects_match_the_crd_schema(keda_docs):
    scaled = by_kind(keda_docs, "ScaledObject")
    deployments = by_kind(keda_docs, "Deployment")
    assert sorted(scaled) == sorted(f"{RELEASE}-lightnet-{r}" for r in WORKERS)
    assert not by_kind(keda_docs, "HorizontalPodAutoscaler")
    for name, so in scaled.items():
        assert so["apiVersion"] == "keda.sh/v1alpha1"
        jsonschema.validate(so, KEDA_SCHEMA)
        assert so["spec"]["scaleTargetRef"]["name"] in deployments
        assert "replicas" not in deployments[so["spec"]["scaleTargetRef"]["name"]]["spec"]
    for role in ("lightop", "mux"):
        triggers = {t["name"]: t for t in scaled[f"{RELEASE}-lightnet-{role}"]["spec"]["triggers"]}
        # Lag alone reads zero while every bundle is in flight: pending must be a trigger too.
        # and the work waiting in measured CPU seconds (the cost model's, docs/deploy.md)
        assert set(triggers) == {"stream-lag", "stream-pending", "pending-cpu-seconds"}
        assert "lightnet_node_pending_cpu_seconds" in triggers["pending-cpu-seconds"]["metadata"]["query"]
        assert "lightnet_node_pending" in triggers["stream-pending"]["metadata"]["query"]
        assert "lightnet_node_stream_length" in triggers["stream-lag"]["metadata"]["query"]
    for d in keda_docs:
        if d["kind"] != "ScaledObject":
            k8s_validate(d)


def test_the_crd_check_rejects_a_broken_scaled_object(keda_docs):
    so = copy.deepcopy(next(iter(by_kind(keda_docs, "ScaledObject").values())))
    so["spec"]["minReplicas"] = so["spec"].pop("minReplicaCount")  # the HPA's name, not KEDA's
    with pytest.raises(jsonschema.ValidationError, match="minReplicas"):
        jsonschema.validate(so, KEDA_SCHEMA)
    del so["spec"]["scaleTargetRef"]
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(so, KEDA_SCHEMA)


def test_autoscaling_off_gives_fixed_replicas():
    docs = render("autoscaling.enabled=false", "lightop.replicas=5")
    assert not by_kind(docs, "HorizontalPodAutoscaler") and not by_kind(docs, "ScaledObject")
    assert by_kind(docs, "Deployment")[f"{RELEASE}-lightnet-lightop"]["spec"]["replicas"] == 5


def test_redis_password_reaches_redis_and_every_service(default_docs):
    secret = f"{RELEASE}-lightnet-secrets"
    pw = secret_value(default_docs, secret, "redis-password")
    assert len(pw) >= 16
    # the URL holds no password: the services read it from LIGHTNET_REDIS_PASSWORD, Redis from stdin
    assert secret_value(default_docs, secret, "redis-url") == f"redis://{RELEASE}-lightnet-redis:6379/0"
    redis = by_kind(default_docs, "StatefulSet")[f"{RELEASE}-lightnet-redis"]["spec"]
    (rc,) = redis["template"]["spec"]["containers"]
    assert "--requirepass" not in " ".join(rc["command"]) and "--appendonly yes" in rc["command"][2]
    assert {"name": "REDISCLI_AUTH", "valueFrom": {"secretKeyRef": {"name": secret, "key": "redis-password"}}} in rc["env"]
    assert redis["volumeClaimTemplates"][0]["spec"]["resources"]["requests"]["storage"] == "8Gi"
    for role in ("coordinator", *WORKERS):
        env = {e["name"]: e for e in container(default_docs, role)["env"]}
        assert env["LIGHTNET_REDIS"]["valueFrom"]["secretKeyRef"] == {"name": secret, "key": "redis-url"}
        assert env["LIGHTNET_REDIS_PASSWORD"]["valueFrom"]["secretKeyRef"] == {"name": secret, "key": "redis-password"}


def test_external_redis_by_url():
    docs = render("redis.enabled=false", "redis.external.url=redis://:pw@redis.example:6379/2")
    assert not by_kind(docs, "StatefulSet")
    assert secret_value(docs, f"{RELEASE}-lightnet-secrets", "redis-url") == "redis://:pw@redis.example:6379/2"
    p = helm("template", RELEASE, str(CHART), "--set", "redis.enabled=false")
    assert p.returncode != 0 and "redis.external.url is required" in p.stderr


def test_existing_secret_replaces_the_generated_one():
    docs = render("auth.existingSecret=mine")
    assert not by_kind(docs, "Secret")
    env = {e["name"]: e for e in container(docs, "coordinator")["env"]}
    assert env["LIGHTNET_API_TOKEN"]["valueFrom"]["secretKeyRef"]["name"] == "mine"


@pytest.mark.parametrize("bad, field", [("lightop.replicas=-1", "/lightop/replicas"),
                                        ("redis.maxmemory=lots", "/redis/maxmemory"),
                                        ("image.pullPolicy=Sometimes", "/image/pullPolicy"),
                                        ("coordinator.typo=1", "typo")])
def test_values_schema_names_the_bad_field(bad, field):
    p = helm("template", RELEASE, str(CHART), "--set", bad)
    assert p.returncode != 0
    assert field in p.stderr, p.stderr


def test_presets_config_map_holds_the_package_presets_and_extras(tmp_path):
    from lightnet.network.presets import PRESET_DIR
    extra = {"network": "mine", "output": "direct", "nodes": {"direct": {"op": "direct"}}}
    docs = render(values={"presets": {"extra": {"mine": extra}}}, tmp_path=tmp_path)
    data = by_kind(docs, "ConfigMap")[f"{RELEASE}-lightnet-presets"]["data"]
    shipped = {p.name: p.read_text() for p in PRESET_DIR.glob("*.yaml")}
    assert len(shipped) >= 5
    for name, text in shipped.items():
        assert yaml.safe_load(data[name]) == yaml.safe_load(text), name
    assert yaml.safe_load(data["mine.yaml"]) == extra
    # What the pods read: LIGHTNET_PRESETS points at the mounted ConfigMap.
    c = container(docs, "lightop")
    assert {"name": "LIGHTNET_PRESETS", "value": "/etc/lightnet/presets"} in c["env"]
    assert any(m["mountPath"] == "/etc/lightnet/presets" for m in c["volumeMounts"])


def test_presets_from_the_config_map_load(tmp_path, monkeypatch):
    """A preset added through the ConfigMap is found by name (LIGHTNET_PRESETS) and validates."""
    from lightnet.network import load_manifest
    extra = {"network": "mine", "output": "direct", "nodes": {"direct": {"op": "direct"}}}
    docs = render(values={"presets": {"extra": {"mine": extra}}}, tmp_path=tmp_path)
    mounted = tmp_path / "presets"
    mounted.mkdir()
    for name, text in by_kind(docs, "ConfigMap")[f"{RELEASE}-lightnet-presets"]["data"].items():
        (mounted / name).write_text(text)
    monkeypatch.setenv("LIGHTNET_PRESETS", str(mounted))
    from lightnet.network.presets import preset_path
    assert load_manifest("mine").name == "mine"
    assert preset_path("gi") == mounted / "gi.yaml" and load_manifest("gi").name == "gi"
