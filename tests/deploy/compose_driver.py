"""The compose cluster, exercised for real (run by scripts/ci-compose.sh; not a pytest module).

Against a running `docker-compose up` (images built, every container healthy), over HTTP:

  readme       the README's example, `lightnet submit` of the Cornell box with the `gi` preset:
               the saved EXR against the embedded render of the same job
  scale        `--scale lightop=4`, then a job whose node asks for 4 replicas: it can only finish
               when the 4 workers (one replica each) serve it; image against embedded
  kill-lightop `docker kill` of the lightop container holding a replica, mid-job: the job still
               finishes, image against embedded
  restart-coordinator  `docker restart` of the coordinator mid-job: a new coordinator process
               takes the job over and finishes it, image against embedded

Images agree with the embedded render within the distribution tests' tolerance (max relative
difference 1e-5). Each phase prints its time. Exit 0 when every check passes, 1 otherwise.
Usage: PYTHONPATH=tests python tests/deploy/compose_driver.py --project NAME --port PORT [--token TOKEN]
(tests/ on the path: the test helpers, tests/helpers/)
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from helpers.cluster import embedded_result, max_rel_diff
from helpers.jobs import TERMINAL
from helpers.scene_docs import CORNELL, scene_file

TOLERANCE = 1e-5          # tests/distribution: max_rel_diff(cluster, embedded) <= 1e-5
JOB_TIMEOUT = 180.0

# One pathtrace job, rendered with different replica counts: placement and replicas do not change
# the image, so one embedded render is the reference for all of them. 64 tiles: long enough to
# kill something while most tiles are still to do.
PT_JOB = dict(spp=64, width=128, height=128, tile_size=16, seed=7)
README_JOB = dict(network="gi", spp=8, width=96, height=96, seed=3)


def pt_manifest(name: str, replicas: int) -> dict:
    return {"network": name, "output": "pathtrace",
            "nodes": {"pathtrace": {"op": "pathtrace", "params": {"rr_depth": 5},
                                    "placement": "cluster", "replicas": replicas}}}


class Failed(Exception):
    pass


def check(ok: bool, what: str) -> None:
    if not ok:
        raise Failed(what)
    print(f"  ok: {what}", flush=True)


def sh(*cmd: str) -> str:
    return subprocess.run(cmd, check=True, capture_output=True, text=True).stdout


class Cluster:
    """The compose project: HTTP to the coordinator, docker for its containers."""

    def __init__(self, project: str, port: int, token: str | None):
        self.project = project
        self.base = f"http://127.0.0.1:{port}"
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.http = httpx.Client(base_url=self.base, headers=headers, timeout=30)
        self.token = token

    # -- docker ------------------------------------------------------------------------------------

    def compose(self, *args: str) -> str:
        return sh("docker-compose", "-p", self.project, *args)

    def containers(self, service: str) -> list[str]:
        return self.compose("ps", "-q", service).split()

    def wait_healthy(self, timeout: float = 180) -> None:
        deadline = time.monotonic() + timeout
        while True:
            ids = self.compose("ps", "-q").split()
            states = {i: sh("docker", "inspect", "-f", "{{.State.Status}} {{if .State.Health}}{{.State.Health.Status}}{{end}}", i).strip()
                      for i in ids}
            bad = {i: s for i, s in states.items() if s != "running healthy"}
            if ids and not bad:
                return
            if time.monotonic() > deadline:
                raise Failed(f"containers not healthy after {timeout:.0f}s: {bad}")
            time.sleep(1)

    def redis_cli(self, *args: str) -> str:
        # REDISCLI_AUTH is set in the redis container's environment.
        return sh("docker", "exec", self.containers("redis")[0], "redis-cli", *args)

    def slot_holders(self, session: str) -> list[str]:
        from lightnet.distribution.keys import SessionKeys
        keys = self.redis_cli("--scan", "--pattern", SessionKeys(session).slot("*", "*")).split()
        return [self.redis_cli("get", k).strip() for k in keys]

    def container_of_worker(self, worker_id: str, service: str) -> str:
        # A worker id is {kind}-{hostname}-{pid}-{random}; a container's hostname is its short id.
        host = worker_id.split("-")[1]
        for cid in self.containers(service):
            if cid.startswith(host):
                return cid
        raise Failed(f"no {service} container runs worker {worker_id}")

    # -- HTTP --------------------------------------------------------------------------------------

    def get(self, path: str, **kw) -> httpx.Response:
        """GET, riding out a coordinator that is restarting."""
        deadline = time.monotonic() + 90
        while True:
            try:
                r = self.http.get(path, **kw)
                if r.status_code < 500:
                    return r
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                raise Failed(f"GET {path}: no answer for 90s")
            time.sleep(0.5)

    def upload(self, scene: Path) -> str:
        r = self.http.post("/v1/scenes", content=scene.read_bytes(), headers={"Content-Type": "application/yaml"})
        check(r.status_code == 201, f"POST /v1/scenes -> 201 (got {r.status_code} {r.text[:200]})")
        return r.json()["id"]

    def submit(self, body: dict) -> str:
        r = self.http.post("/v1/jobs", json=body)
        if r.status_code != 202:
            raise Failed(f"POST /v1/jobs -> {r.status_code}: {r.text[:500]}")
        return r.json()["id"]

    def job(self, jid: str) -> dict:
        r = self.get(f"/v1/jobs/{jid}")
        if r.status_code != 200:
            raise Failed(f"GET /v1/jobs/{jid} -> {r.status_code}: {r.text[:300]}")
        return r.json()

    def wait(self, jid: str, until, poll: float = 0.2, timeout: float = JOB_TIMEOUT) -> dict:
        deadline = time.monotonic() + timeout
        while True:
            j = self.job(jid)
            if j["state"] in TERMINAL and j["state"] != "done":
                raise Failed(f"job {jid} {j['state']}: {j.get('reason')}")
            if until(j):
                return j
            if time.monotonic() > deadline:
                raise Failed(f"job {jid}: still {j['state']} ({j['tiles']}) after {timeout:.0f}s")
            time.sleep(poll)

    def wait_done(self, jid: str) -> dict:
        return self.wait(jid, lambda j: j["state"] == "done", poll=0.5)

    def image(self, jid: str) -> np.ndarray:
        from lightnet.io import read_exr
        r = self.get(f"/v1/jobs/{jid}/image.exr")
        check(r.status_code == 200, f"GET image.exr of {jid} -> 200 (got {r.status_code})")
        with tempfile.NamedTemporaryFile(suffix=".exr") as f:
            f.write(r.content)
            f.flush()
            return read_exr(f.name)[0]


def embedded(scene: Path, network, spp: int, width: int, height: int, seed: int, tile_size: int = 32) -> np.ndarray:
    """The same job rendered in this process, through the EXR writer and reader like the API's image."""
    from lightnet.io import read_exr, write_exr
    from lightnet.network import load_manifest, parse_manifest
    from lightnet.render import RenderSettings

    with tempfile.TemporaryDirectory() as tmp:
        m = load_manifest(network) if isinstance(network, str) else parse_manifest(network, source="job")
        img = embedded_result(scene_file(Path(tmp), width, height=height, src=scene), m,
                              RenderSettings(spp=spp, seed=seed, tile_size=tile_size)).image
        write_exr(Path(tmp) / "ref.exr", img)
        return read_exr(Path(tmp) / "ref.exr")[0]


def compare(got: np.ndarray, ref: np.ndarray, what: str) -> None:
    check(got.shape == ref.shape, f"{what}: image shape {got.shape} == {ref.shape}")
    d = max_rel_diff(got, ref)
    check(got.mean() > 0 and d <= TOLERANCE, f"{what}: max relative difference to embedded {d:.2e} <= {TOLERANCE:g}")


def phase(name: str):
    class _P:
        def __enter__(self):
            self.t = time.perf_counter()
            print(f"[compose-test] {name} ...", flush=True)

        def __exit__(self, *exc):
            print(f"[compose-test] {name}: {time.perf_counter() - self.t:.1f}s"
                  f"{' FAILED' if exc[0] else ''}", flush=True)
    return _P()


def mid_job(c: Cluster, jid: str) -> dict:
    """Wait until the job renders with a few tiles done and most still to do."""
    j = c.wait(jid, lambda j: j["state"] == "rendering" and j["tiles"]["done"] >= 2, poll=0.1)
    check(j["tiles"]["done"] < j["tiles"]["total"],
          f"job {jid} caught mid-frame ({j['tiles']['done']}/{j['tiles']['total']} tiles)")
    return j


def run(c: Cluster, scale_to: int, coordinator_stop: str = "restart") -> None:
    with phase("auth"):
        if c.token:
            r = httpx.post(f"{c.base}/v1/jobs", json={"scene": "x"}, timeout=30)
            check(r.status_code == 401, f"POST /v1/jobs without the token -> 401 (got {r.status_code})")
        r = httpx.get(f"{c.base}/readyz", timeout=30)
        check(r.status_code == 200, "GET /readyz without a token -> 200")

    scene_id = c.upload(CORNELL)

    with phase("readme example: lightnet submit ... --network gi, and its embedded render"):
        out = Path(tempfile.mkdtemp()) / "cb.exr"
        j = README_JOB
        cmd = [sys.executable, "-m", "lightnet.cli", "submit", str(CORNELL), "--network", j["network"],
               "--server", c.base, "--spp", str(j["spp"]), "--width", str(j["width"]), "--height", str(j["height"]),
               "--seed", str(j["seed"]), "-q", "-o", str(out)] + (["--token", c.token] if c.token else [])
        submit = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        ref = embedded(CORNELL, j["network"], j["spp"], j["width"], j["height"], j["seed"])
        log, _ = submit.communicate(timeout=JOB_TIMEOUT)
        check(submit.returncode == 0, f"lightnet submit exited {submit.returncode}: {log[-500:]}")
        from lightnet.io import read_exr
        compare(read_exr(out)[0], ref, "gi job (lightnet submit)")

    with phase("pathtrace embedded reference"):
        pt_ref = embedded(CORNELL, pt_manifest("pt", 1), **PT_JOB)

    with phase(f"scale lightop={scale_to}"):
        c.compose("up", "-d", "--no-recreate", "--scale", f"lightop={scale_to}")
        c.wait_healthy()
        check(len(c.containers("lightop")) == scale_to, f"{scale_to} lightop containers")
        jid = c.submit({"scene": scene_id, "network": pt_manifest("pt-scaled", scale_to), **PT_JOB})
        alive, deadline = 0, time.monotonic() + JOB_TIMEOUT
        while (j := c.job(jid))["state"] != "done" and time.monotonic() < deadline:
            if j["state"] in TERMINAL and j["state"] != "done":
                raise Failed(f"job {jid} {j['state']}: {j.get('reason')}")
            for s in c.get("/v1/cluster").json()["sessions"]:  # the live view: every replica alive
                if s.get("job") == jid:
                    alive = max([alive] + [n["replicas_alive"] for n in s["nodes"] if n["name"] == "pathtrace"])
            time.sleep(0.3)
        check(j["state"] == "done", f"job {jid} done")
        check(alive == scale_to, f"cluster view: {alive} of {scale_to} replicas alive during the job")
        node = next(n for n in j["nodes"] if n["name"] == "pathtrace")
        check(node["replicas"] == scale_to and node["requests"] > 0,
              f"job served by {node['replicas']} cluster replicas ({node['requests']} requests)")
        compare(c.image(jid), pt_ref, f"job on {scale_to} replicas")

    with phase("docker kill a lightop mid-job"):
        jid = c.submit({"scene": scene_id, "network": pt_manifest("pt-kill", 2), **PT_JOB})
        j = mid_job(c, jid)
        holders = [w for w in c.slot_holders(j["session"]) if w.startswith("lightop-")]
        check(bool(holders), f"replica holders of session {j['session']}: {holders}")
        victim = c.container_of_worker(holders[0], "lightop")
        sh("docker", "kill", victim)
        print(f"  killed lightop container {victim[:12]} (worker {holders[0]}) at "
              f"{j['tiles']['done']}/{j['tiles']['total']} tiles", flush=True)
        c.wait_done(jid)
        compare(c.image(jid), pt_ref, "job whose lightop was killed")

    with phase(f"docker {coordinator_stop} the coordinator mid-job"):
        jid = c.submit({"scene": scene_id, "network": pt_manifest("pt-restart", 2), **PT_JOB})
        j = mid_job(c, jid)
        coord = c.containers("coordinator")[0]
        if coordinator_stop == "restart":  # SIGTERM, then SIGKILL after 1 s, then start again
            sh("docker", "restart", "-t", "1", coord)
        else:  # SIGKILL, then start again
            sh("docker", "kill", coord)
            sh("docker", "start", coord)
        print(f"  {coordinator_stop}: coordinator container {coord[:12]} at {j['tiles']['done']}/{j['tiles']['total']} tiles",
              flush=True)
        j = c.wait_done(jid)
        check(len(j["attempts"]) >= 2, f"job driven by {len(j['attempts'])} coordinator processes "
              f"(tiles to do on takeover: {[a.get('tiles_todo') for a in j['attempts']]})")
        compare(c.image(jid), pt_ref, "job whose coordinator restarted")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--project", required=True)
    p.add_argument("--port", type=int, required=True)
    p.add_argument("--token", default=None)
    p.add_argument("--scale", type=int, default=4)
    p.add_argument("--coordinator-stop", choices=["restart", "kill"], default="restart",
                   help="how the coordinator is stopped mid-job: docker restart (SIGTERM) or docker kill")
    a = p.parse_args()
    c = Cluster(a.project, a.port, a.token)
    try:
        with phase("wait until every container is healthy"):
            c.wait_healthy()
        run(c, a.scale, a.coordinator_stop)
    except (Failed, subprocess.CalledProcessError) as exc:
        detail = f"{exc}\n{exc.stderr}" if isinstance(exc, subprocess.CalledProcessError) else str(exc)
        print(f"[compose-test] FAILED: {detail}", file=sys.stderr, flush=True)
        return 1
    print("[compose-test] all checks passed", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
