"""Issue 23, item 4: a real coordinator (``lightnet serve coordinator``, with the env the Helm chart
sets that matters) inside a memory cgroup with the chart's limit, and the hostile cases run against
it, each measured by the kernel's own peak of the cgroup. Shared by bench/coordinator_memory.py
(full size) and tests/api/test_coordinator_memory.py (scaled down).

The cgroup is made by hand (this needs root and a writable cgroup filesystem): v2 where the
unified hierarchy has the memory controller, else v1's memory hierarchy. The coordinator is moved
into it by a shell that writes its own PID into ``cgroup.procs`` and then execs lightnet, so every
byte it ever allocates is charged there. Redis, the lightop workers and this client stay outside.
"""

from __future__ import annotations

import importlib.util

import io
import json
import os
import shutil
import subprocess
import sys
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from contextlib import suppress
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import yaml

from lightnet.cluster.local import RedisServer, Workers, free_port, stop, tail, wait_until

from .scene_docs import scene_doc

ROOT = Path("/sys/fs/cgroup")
TOKEN = "hostile-bench-token"
MIB = 1 << 20
GIB = 1 << 30


class Cgroup:
    """One memory cgroup made for a run: its limit, the kernel's peak (reset per case where the
    kernel allows), its current charge, its anonymous (non page cache) part and its OOM kills."""

    def __init__(self, name: str, limit: int):
        self.limit = limit
        unified = ROOT / "cgroup.controllers" if (ROOT / "cgroup.controllers").exists() else ROOT / "unified/cgroup.controllers"
        if unified.exists() and "memory" in unified.read_text().split():
            self.v2, base = True, unified.parent
            sub = (base / "cgroup.subtree_control")
            if "memory" not in sub.read_text().split():
                sub.write_text("+memory")
        elif (ROOT / "memory/memory.limit_in_bytes").exists():
            self.v2, base = False, ROOT / "memory"
        else:
            raise OSError("no memory cgroup controller (neither cgroup v2 with memory nor v1's memory hierarchy)")
        self.path = base / name
        self.path.mkdir()
        if self.v2:
            self._w("memory.max", limit)
            with suppress(OSError):
                self._w("memory.swap.max", 0)     # a container limit without swap, as the pod's
        else:
            self._w("memory.limit_in_bytes", limit)
            with suppress(OSError):
                self._w("memory.memsw.limit_in_bytes", limit)
        self.version = "v2" if self.v2 else "v1"

    def _w(self, name: str, value) -> None:
        (self.path / name).write_text(str(value))

    def _r(self, name: str) -> str:
        return (self.path / name).read_text()

    @property
    def procs(self) -> Path:
        return self.path / "cgroup.procs"

    def current(self) -> int:
        return int(self._r("memory.current" if self.v2 else "memory.usage_in_bytes"))

    def anon(self) -> int:
        """Memory that only the process's death gives back (v2 ``anon``, v1 ``rss``): the page
        cache of files it wrote is charged too (``current``) but is reclaimed before an OOM kill."""
        stat = dict(line.split() for line in self._r("memory.stat").splitlines())
        return int(stat["anon"] if self.v2 else stat["rss"])

    def reset_peak(self) -> bool:
        """Start a new peak; False where the kernel keeps one peak for the cgroup's life."""
        try:
            self._w("memory.peak" if self.v2 else "memory.max_usage_in_bytes", 0)
            return True
        except OSError:
            return False

    def peak(self) -> int:
        return int(self._r("memory.peak" if self.v2 else "memory.max_usage_in_bytes"))

    def oom_kills(self) -> int:
        text = self._r("memory.events" if self.v2 else "memory.oom_control")
        return int(dict(line.split() for line in text.splitlines()).get("oom_kill", 0))

    def remove(self) -> None:
        for _ in range(50):
            try:
                self.path.rmdir()
                return
            except OSError:
                time.sleep(0.1)


def cgroup_usable() -> str | None:
    """None where a memory cgroup can be made here, else why not."""
    try:
        g = Cgroup(f"lightnet-probe-{uuid.uuid4().hex[:8]}", 64 * MIB)
    except OSError as exc:
        return str(exc)
    g.remove()
    return None


def chart_coordinator_limit(values: Path) -> int:
    """The coordinator's ``resources.limits.memory`` of the chart's values.yaml, in bytes."""
    text = yaml.safe_load(values.read_text())["coordinator"]["resources"]["limits"]["memory"]
    units = {"Ki": 1 << 10, "Mi": MIB, "Gi": GIB, "K": 10**3, "M": 10**6, "G": 10**9}
    for u in sorted(units, key=len, reverse=True):
        if text.endswith(u):
            return int(float(text[: -len(u)]) * units[u])
    return int(text)


def hwm_kib(pid: int) -> tuple[int, int]:
    """VmRSS, VmHWM of a process, KiB (0, 0 once it is gone)."""
    try:
        fields = dict(line.split(":", 1) for line in open(f"/proc/{pid}/status").read().splitlines() if ":" in line)
    except OSError:
        return 0, 0
    return int(fields["VmRSS"].split()[0]), int(fields["VmHWM"].split()[0])


@dataclass
class CaseResult:
    case: str
    peak: int                     # the kernel's peak of the cgroup over the case (bytes)
    peak_anon: int                # the anonymous part, sampled at 20 Hz (bytes)
    peak_rss: int                 # the coordinator's VmRSS, sampled at 20 Hz (bytes)
    limit: int
    start: int                    # the cgroup's charge when the case began (bytes)
    hwm_mib: float                # the coordinator's VmHWM after the case (since its start)
    alive: bool
    healthz_max_s: float          # slowest /healthz during the case (probed every 0.25 s)
    healthz_failed: int
    oom_kills: int
    jobs_ok: bool                 # every earlier job still there (and the done ones done)
    notes: list[str] = field(default_factory=list)

    @property
    def spare(self) -> int:
        """The limit less the larger of the cgroup's peak and the process's resident peak: pages of
        the interpreter and libraries already in the host's page cache were charged to whoever read
        them first, not to this cgroup (in a pod the image's files are charged to the pod)."""
        return self.limit - max(self.peak, self.peak_rss)

    def row(self) -> str:
        return (f"| {self.case} | {self.start / MIB:.0f} | {self.peak / MIB:.0f} | {self.peak_anon / MIB:.0f} | {self.peak_rss / MIB:.0f} | "
                f"{self.limit / MIB:.0f} | "
                f"{self.spare / MIB:.0f} | {self.hwm_mib:.0f} | {'yes' if self.alive else 'NO'} | "
                f"{self.healthz_max_s * 1000:.0f} ms ({self.healthz_failed} failed) | {self.oom_kills} | "
                f"{'yes' if self.jobs_ok else 'NO'} | {'; '.join(self.notes)} |")


HEADER = ("| case | cgroup at start MiB | cgroup peak MiB | anon peak MiB | RSS peak MiB | limit MiB | spare MiB | coordinator VmHWM MiB "
          "| alive | slowest /healthz | OOM kills | jobs kept | notes |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|")


def write_obj(path: Path, target_bytes: int) -> None:
    """A bumpy terrain OBJ of about ``target_bytes`` (``v``/``vt``/``vn`` and ``f a/b/c`` lines,
    bench/obj_parse.py's generator): about 100 bytes per triangle."""
    # loaded from its file, not through sys.path (tests/test_test_helpers.py)
    spec = importlib.util.spec_from_file_location(
        "lightnet_bench_obj_parse", Path(__file__).resolve().parents[2] / "bench" / "obj_parse.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod._write_obj(path, max(2000, int(target_bytes / 105)))


class HostileRun:
    """Redis, ``workers`` lightop workers and one coordinator in cgroup ``limit``; ``run(case)``
    measures one case. ``big``: the big job's side; ``obj_bytes``: the OBJ upload's size."""

    def __init__(self, workdir: Path, limit: int, big: int = 4096, obj_bytes: int = 47 * MIB, jobs: int = 136,
                 body_bytes: int = 256 * MIB, image_seconds: float = 10.0, workers: int = 2, concurrency: int = 2,
                 big_spp: int = 1, settle_seconds: float = 2.0, probe_timeout: float = 1.0):
        """``big_spp``: enough samples that the big job is still rendering when case a ends;
        ``settle_seconds``: how long memory and /healthz are watched after a case's requests end
        (the server may still be working on a request its client gave up on); ``probe_timeout``:
        a /healthz slower than this counts as failed."""
        self.workdir, self.limit, self.big, self.obj_bytes = Path(workdir), limit, big, obj_bytes
        self.n_jobs, self.body_bytes, self.image_seconds, self.concurrency = jobs, body_bytes, image_seconds, concurrency
        self.n_workers, self.big_spp, self.settle_seconds = workers, big_spp, settle_seconds
        self.probe_timeout = probe_timeout
        self.kept: list[str] = []          # jobs every later case must leave in the store
        self.done: set[str] = set()        # and those of them that were done (stay done)
        self.results: list[CaseResult] = []
        self.peak_resets = True

    # -- processes ---------------------------------------------------------------------------------
    def __enter__(self) -> "HostileRun":
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.redis = RedisServer(self.workdir).start()
        self.cg = Cgroup(f"lightnet-coord-{uuid.uuid4().hex[:8]}", self.limit)
        try:
            self._start_coordinator()
            self.workers = Workers(self.redis.url, self.workdir, env={"LIGHTNET_CACHE": str(self.workdir / "wcache")})
            for _ in range(self.n_workers):
                self.workers.start("lightop")
        except BaseException:
            self.__exit__()
            raise
        return self

    def _start_coordinator(self) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        # The chart's env that matters: the token, the data dir, LIGHTNET_MAX_RUNNING = concurrency.
        # LIGHTNET_MAX_MEMORY as the pod derives it from its cgroup (3/4 of the limit): here the
        # cgroup filesystem is the host's (no cgroup namespace), so the process would read the
        # host's root limit instead of its container's.
        env = {**os.environ, "LIGHTNET_REDIS": self.redis.url, "LIGHTNET_API_TOKEN": TOKEN,
               "LIGHTNET_DATA_DIR": str(self.workdir / "data"), "LIGHTNET_MAX_RUNNING": str(self.concurrency),
               "LIGHTNET_CACHE": str(self.workdir / "ccache"), "LIGHTNET_MAX_MEMORY": str(int(0.75 * self.limit))}
        exe = [sys.executable, "-m", "lightnet.cli", "serve", "coordinator", "--host", "127.0.0.1",
               "--port", str(self.port), "--log-level", "INFO"]
        self.log = self.workdir / "coordinator.log"
        script = f'echo $$ > "{self.cg.procs}" && exec "$@"'     # in the cgroup before exec allocates
        with open(self.log, "wb") as out:
            self.proc = subprocess.Popen(["sh", "-c", script, "sh", *exe], stdout=out, stderr=subprocess.STDOUT,
                                         env=env, start_new_session=True)

        def ready() -> bool:
            if self.proc.poll() is not None:
                raise RuntimeError(f"coordinator exited ({self.proc.returncode}): {tail(self.log)}")
            try:
                return httpx.get(self.url + "/readyz", timeout=2).status_code == 200
            except httpx.HTTPError:
                return False
        wait_until(ready, 120, "coordinator ready", poll=0.1, logs=[self.log])
        assert str(self.proc.pid) in self.cg.procs.read_text().split(), "coordinator not in its cgroup"

    def __exit__(self, *exc) -> None:
        if getattr(self, "proc", None) is not None:
            stop([self.proc], grace=10)
        if getattr(self, "workers", None) is not None:
            self.workers.stop_all()
        self.cg.remove()
        self.redis.kill()

    def http(self, token: str | None = TOKEN) -> httpx.Client:
        return httpx.Client(base_url=self.url, headers={"Authorization": f"Bearer {token}"} if token else {},
                            timeout=120)

    # -- the cases -----------------------------------------------------------------------------------
    def submit(self, c: httpx.Client, width: int, spp: int = 1, placement: str = "cluster", priority: int = 0) -> str:
        r = c.post("/v1/jobs", json={"scene": scene_doc(), "network": "direct", "spp": spp, "width": width,
                                     "height": width, "placement": placement, "priority": priority})
        assert r.status_code == 202, r.text
        return r.json()["id"]

    def case_a(self) -> list[str]:
        """A big job rendering, 4 concurrent partial image.png GETs repeated for image_seconds."""
        notes = []
        with self.http() as c:
            jid = self.submit(c, self.big, spp=self.big_spp, priority=10)   # ahead of the small jobs
            wait_until(lambda: c.get(f"/v1/jobs/{jid}").json()["tiles"]["done"] >= 8, 300, "first tiles of the big job")
            end = time.monotonic() + self.image_seconds
            sizes: list[int] = []

            def poll(_):
                with self.http() as h:
                    while time.monotonic() < end:
                        r = h.get(f"/v1/jobs/{jid}/image.png")
                        assert r.status_code == 200, r.text[:300]
                        sizes.append(len(r.content))
            with ThreadPoolExecutor(4) as ex:
                list(ex.map(poll, range(4)))
            job = c.get(f"/v1/jobs/{jid}").json()
            notes.append(f"{len(sizes)} PNGs, {job['tiles']['done']}/{job['tiles']['total']} tiles")
            assert c.delete(f"/v1/jobs/{jid}").status_code == 200
        return notes

    def case_b(self) -> list[str]:
        """An OBJ of obj_bytes uploaded (multipart, streamed from the file) through POST /v1/scenes."""
        obj = self.workdir / "terrain.obj"
        if not obj.exists():
            write_obj(obj, self.obj_bytes)
        doc = scene_doc(width=16)
        doc["shapes"].append({"type": "mesh", "file": "meshes/terrain.obj", "material": "white"})
        with self.http() as c, open(obj, "rb") as f:
            r = c.post("/v1/scenes", files=[("scene", ("scene.yaml", yaml.safe_dump(doc).encode())),
                                            ("files", ("meshes/terrain.obj", f))])
        assert r.status_code == 201, r.text[:500]
        return [f"{obj.stat().st_size / MIB:.0f} MB OBJ, {r.json()['shapes']} shapes"]

    def case_c(self) -> list[str]:
        """n_jobs small jobs in the store, then /metrics 4 at a time for a few seconds."""
        with self.http() as c:
            while len(self.kept) < self.n_jobs:
                self.kept.append(self.submit(c, 8, placement="manifest"))
            # the Redis commands of one scrape, counted once the small jobs are done (the runner's
            # commands would be counted too): all the server saw meanwhile, so an upper bound
            self.wait_kept_done(timeout=300)
            before = self.redis.client().info("stats")["total_commands_processed"]
            r = c.get("/metrics")
            after = self.redis.client().info("stats")["total_commands_processed"]
            assert r.status_code == 200
            end, n = time.monotonic() + 3, [0]

            def poll(_):
                with self.http(None) as h:
                    while time.monotonic() < end:
                        assert h.get("/metrics").status_code == 200
                        n[0] += 1
            with ThreadPoolExecutor(4) as ex:
                list(ex.map(poll, range(4)))
        # commands of this one scrape, and whatever the workers and runner issued meanwhile
        return [f"{len(self.kept)} jobs, {n[0]} scrapes, <= {after - before - 1} Redis commands/scrape"]

    def case_d(self) -> list[str]:
        """Unauthenticated POST /v1/jobs: a body_bytes body streamed by the client, and malformed JSON."""
        chunk = b"x" * MIB

        def body():
            for _ in range(self.body_bytes // MIB):
                yield chunk
        out = []
        with self.http(None) as c:
            t = time.monotonic()
            try:
                r = c.post("/v1/jobs", content=body(), headers={"Content-Type": "application/json"})
                status = str(r.status_code)
            except httpx.HTTPError as exc:          # the server closed the connection after its 401
                status = f"closed ({type(exc).__name__})"
            out.append(f"{self.body_bytes // MIB} MB body: {status} in {time.monotonic() - t:.2f} s")
            r = c.post("/v1/jobs", content=b'{"scene": [1, 2', headers={"Content-Type": "application/json"})
            assert r.status_code == 401, r.status_code
            out.append("malformed JSON: 401")
        return out

    def case_e(self) -> list[str]:
        """a-d at once."""
        with ThreadPoolExecutor(4) as ex:
            futs = [ex.submit(f) for f in (self.case_a, self.case_b, self.case_c, self.case_d)]
            return [n for f in futs for n in f.result()]

    # -- measuring ---------------------------------------------------------------------------------
    def run(self, name: str, fn) -> CaseResult:
        stop_ev = threading.Event()
        anon, rss, lat, failed = [0], [0], [0.0], [0]
        kills = self.cg.oom_kills()
        self.peak_resets = self.cg.reset_peak() and self.peak_resets
        start = self.cg.current()
        sampled_peak = [start]

        def sample():
            while not stop_ev.is_set():
                with suppress(OSError, ValueError, KeyError):
                    anon[0] = max(anon[0], self.cg.anon())
                    sampled_peak[0] = max(sampled_peak[0], self.cg.current())
                    rss[0] = max(rss[0], hwm_kib(self.proc.pid)[0] * 1024)
                stop_ev.wait(0.05)

        def probe():
            with httpx.Client(base_url=self.url, timeout=self.probe_timeout) as h:
                while not stop_ev.is_set():
                    t = time.monotonic()
                    try:
                        ok = h.get("/healthz").status_code == 200
                    except httpx.HTTPError:
                        ok = False
                    lat[0] = max(lat[0], time.monotonic() - t)
                    failed[0] += not ok
                    stop_ev.wait(0.25)
        threads = [threading.Thread(target=sample, daemon=True), threading.Thread(target=probe, daemon=True)]
        for t in threads:
            t.start()
        notes: list[str] = []
        try:
            notes = fn()
        except Exception as exc:   # a case that failed is a result (the coordinator may have died)
            notes = [f"FAILED: {type(exc).__name__}: {str(exc)[:200]}"]
        finally:
            stop_ev.wait(self.settle_seconds)
            stop_ev.set()
            for t in threads:
                t.join()
        alive = self.proc.poll() is None
        peak = self.cg.peak() if self.peak_resets else sampled_peak[0]
        res = CaseResult(name, peak, anon[0], rss[0], self.limit, start, hwm_kib(self.proc.pid)[1] / 1024, alive, lat[0], failed[0],
                         self.cg.oom_kills() - kills, alive and self.jobs_kept(), notes)
        self.results.append(res)
        return res

    def jobs_kept(self) -> bool:
        """Every job submitted so far still in the store; the ones done before still done."""
        with self.http() as c:
            for jid in self.kept:
                r = c.get(f"/v1/jobs/{jid}")
                if r.status_code != 200:
                    return False
                state = r.json()["state"]
                if jid in self.done and state != "done":
                    return False
                if state == "done":
                    self.done.add(jid)
                if state in ("failed", "cancelled"):
                    return False
        return True

    def wait_kept_done(self, timeout: float = 600) -> bool:
        """At the end: every kept job renders to done."""
        with self.http() as c:
            def all_done():
                return all(c.get(f"/v1/jobs/{j}").json()["state"] == "done" for j in self.kept)
            try:
                wait_until(all_done, timeout, "kept jobs done", poll=1.0)
            except Exception:
                return False
        return True
