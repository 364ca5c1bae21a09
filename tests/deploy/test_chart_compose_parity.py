"""The Helm chart and docker-compose.yml run each service the same way: the same command (also the
one its image's Dockerfile names), the same environment (values from the Secret on Kubernetes, from
the shell on compose), the same health check, the same mounts, and Redis with the same options."""

from __future__ import annotations

import json
import re

import pytest

from .chart import REPO, RELEASE, ROLES, by_kind, compose, container, need_helm, render, secret_value

ENV = {"REDIS_PASSWORD": "pw-from-env", "LIGHTNET_API_TOKEN": "token-from-env"}
SECRET = f"{RELEASE}-lightnet-secrets"
# Values that come from a secret: compose takes them from the shell, the chart from the Secret.
FROM_SECRET = {"LIGHTNET_API_TOKEN": "api-token", "LIGHTNET_REDIS": "redis-url",
               "LIGHTNET_REDIS_PASSWORD": "redis-password"}
# What the value is in compose (from the shell), for the ones compose takes as they are.
SHELL_VALUE = {"LIGHTNET_API_TOKEN": ENV["LIGHTNET_API_TOKEN"], "LIGHTNET_REDIS_PASSWORD": ENV["REDIS_PASSWORD"]}
# The chart's writable scratch folders of a read-only root filesystem (/tmp, the kernel cache):
# compose keeps the containers' root filesystem writable, so it needs no mounts for them.
SCRATCH_MOUNTS = {"/tmp", "/opt/lightnet/numba-cache"}


@pytest.fixture(scope="module")
def docs():
    need_helm()
    return render()


@pytest.fixture(scope="module")
def services():
    return compose(ENV)["services"]


def redis_url_shape(url: str) -> str:
    """redis://HOST:6379/0 whatever the host; the password is never in it (LIGHTNET_REDIS_PASSWORD)."""
    m = re.fullmatch(r"redis://([^:/@]+):(\d+)/(\d+)", url)
    assert m, f"not a redis URL without a password: {url}"
    return f"redis://HOST:{m.group(2)}/{m.group(3)}"


def dockerfile_instruction(role: str, instruction: str) -> list[str]:
    """The JSON command of an instruction (CMD, or HEALTHCHECK ... CMD [...]) of the role's Dockerfile."""
    text = (REPO / "services" / role / "Dockerfile").read_text().replace("\\\n", " ")
    (line,) = [ln for ln in text.splitlines() if ln.split(" ", 1)[0] == instruction]
    return json.loads(line[line.index("["):])


def chart_env(docs, role: str) -> dict[str, str]:
    out = {}
    for e in container(docs, role)["env"]:
        if "valueFrom" in e:
            ref = e["valueFrom"]["secretKeyRef"]
            assert ref["name"] == SECRET
            out[e["name"]] = ("secret", ref["key"], secret_value(docs, SECRET, ref["key"]))
        else:
            out[e["name"]] = e["value"]
    return out


@pytest.mark.parametrize("role", ROLES)
def test_same_command_in_compose_chart_and_image(docs, services, role):
    """Compose runs the image's CMD (it does not repeat it), and the chart runs the same command."""
    assert "command" not in services[role], f"{role}: compose repeats (or overrides) the image's CMD"
    cmd = dockerfile_instruction(role, "CMD")
    assert cmd[:3] == ["lightnet", "serve", role]
    assert container(docs, role)["command"] == cmd


@pytest.mark.parametrize("role", ROLES)
def test_same_environment(docs, services, role):
    ce = {k: str(v) for k, v in services[role]["environment"].items()}
    ke = chart_env(docs, role)
    assert set(ce) == set(ke), f"{role}: compose {sorted(ce)} != chart {sorted(ke)}"
    for name, value in ce.items():
        if name in FROM_SECRET:
            kind, key, secret = ke[name]
            assert key == FROM_SECRET[name], name
            if name == "LIGHTNET_REDIS":
                assert ENV["REDIS_PASSWORD"] not in value
                assert redis_url_shape(value) == redis_url_shape(secret)
            else:
                assert value == SHELL_VALUE[name] and secret
        else:
            assert ke[name] == value, f"{role}: {name} is {value!r} in compose, {ke[name]!r} in the chart"


@pytest.mark.parametrize("role", ROLES)
def test_same_health_check(docs, services, role):
    """Compose uses the image's health check (it does not repeat it), and the chart's readiness
    probe checks the same."""
    assert "healthcheck" not in services[role], f"{role}: compose repeats (or overrides) the image's HEALTHCHECK"
    test = ["CMD", *dockerfile_instruction(role, "HEALTHCHECK")]
    assert test[1:3] == ["python", "/opt/lightnet/bin/healthcheck.py"]
    probe = container(docs, role)["readinessProbe"]
    if role == "coordinator":
        assert test[1:] == ["python", "/opt/lightnet/bin/healthcheck.py", "coordinator"]  # GET /readyz
        assert probe["httpGet"]["path"] == "/readyz"
    else:
        assert probe["exec"]["command"] == test[1:]


@pytest.mark.parametrize("role", ROLES)
def test_same_mounts(docs, services, role):
    compose_targets = {v.split(":")[1] for v in services[role].get("volumes", [])}
    chart_targets = {m["mountPath"] for m in container(docs, role)["volumeMounts"]}
    assert SCRATCH_MOUNTS <= chart_targets
    assert compose_targets == chart_targets - SCRATCH_MOUNTS


def test_redis_runs_with_the_same_options(docs, services):
    """The same start script: the password on redis-server's stdin (never its command line), the
    same options (tests/deploy/test_chart_hardening.py runs it against a real redis-server)."""
    compose_cmd = services["redis"]["command"]
    assert not any(ENV["REDIS_PASSWORD"] in part for part in compose_cmd)
    (rc,) = by_kind(docs, "StatefulSet")[f"{RELEASE}-lightnet-redis"]["spec"]["template"]["spec"]["containers"]
    assert rc["command"] == compose_cmd
    assert compose_cmd[:2] == ["sh", "-c"] and "--appendonly yes" in compose_cmd[2]


def test_compose_needs_the_redis_password():
    with pytest.raises(KeyError, match="REDIS_PASSWORD"):
        compose({})


def test_compose_services_wait_for_redis_health(services):
    assert services["redis"]["healthcheck"]["test"]
    for role in ROLES:
        assert services[role]["depends_on"] == {"redis": {"condition": "service_healthy"}}
        assert dockerfile_instruction(role, "HEALTHCHECK")   # compose_driver waits for "healthy"
    assert services["coordinator"]["ports"] == ["127.0.0.1:8000:8000"]
