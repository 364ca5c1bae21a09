"""Helpers of the API tests: a real ``lightnet serve coordinator`` (uvicorn) process on a free port,
its event stream (read with the client's own parser), embedded renders to compare against."""

from __future__ import annotations

import os
import signal
import time
from contextlib import suppress
from pathlib import Path

import httpx
import numpy as np
import yaml

from lightnet.client import parse_sse  # the one SSE parser: the client's (test_sse_parser.py)
from lightnet.cluster.local import Workers, free_port, stop, tail, wait_until

from .cluster import TESTS, embedded_result


class Coordinator:
    """``lightnet serve coordinator`` in its own process (killable with kill -9) on a free port."""

    def __init__(self, redis_url: str, workdir: Path, env: dict | None = None, data_dir: Path | None = None,
                 concurrency: int = 2, name: str | None = None, threads: int | None = None,
                 plugin_ops: bool = False):
        """``plugin_ops``: the test ops (tests/helpers/plugin_ops.py) imported, for embedded nodes."""
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.data_dir = data_dir or workdir / "data"
        args = ["--port", str(self.port), "--data-dir", str(self.data_dir), "--concurrency", str(concurrency),
                "--log-level", "INFO", *(["--threads", str(threads)] if threads else []),
                *(["--import", "helpers.plugin_ops"] if plugin_ops else [])]
        env = {"LIGHTNET_CACHE": str(workdir / "cache"), **(env or {})}
        if plugin_ops:
            env["PYTHONPATH"] = os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])
        service = Workers(redis_url, workdir, env=env)
        self.proc = service.start("coordinator", *args, name=name)
        self.log = self.proc.log

    def wait_ready(self, timeout: float = 90) -> "Coordinator":
        def ready() -> bool:
            if self.proc.poll() is not None:
                raise RuntimeError(f"coordinator exited: {tail(self.log)}")
            try:
                return httpx.get(self.url + "/readyz", timeout=2).status_code == 200
            except httpx.HTTPError:
                return False
        wait_until(ready, timeout, f"coordinator {self.url} ready", poll=0.1, logs=[self.log])
        return self

    def __enter__(self) -> "Coordinator":
        """Ready, or stopped and the error raised: ``with Coordinator(...) as c:`` stops it after."""
        try:
            return self.wait_ready()
        except BaseException:
            self.stop()
            raise

    def __exit__(self, *exc) -> None:
        self.stop()

    def client(self, token: str | None = None) -> httpx.Client:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        return httpx.Client(base_url=self.url, headers=headers, timeout=60)

    def kill9(self) -> None:
        self.proc.kill()
        self.proc.wait(timeout=10)

    def terminate(self) -> None:
        """SIGTERM (as ``docker stop`` sends), without waiting for the exit: ``stop()`` waits."""
        with suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGTERM)

    def stop(self) -> None:
        stop([self.proc], grace=15)


def sse(client: httpx.Client, job_id: str, last_event_id: str | None = None, stop=None,
        timeout: float = 300) -> list[tuple[str, str, dict]]:
    """Every event (id, event, data) of the stream until the server ends it (or ``stop(event)`` says
    so), parsed as ``lightnet.client`` parses it; unlike the client, no reconnecting."""
    out = []
    headers = {"Last-Event-ID": last_event_id} if last_event_id else {}
    with client.stream("GET", f"/v1/jobs/{job_id}/events", headers=headers,
                       timeout=httpx.Timeout(timeout, read=timeout)) as resp:
        assert resp.status_code == 200, resp.read()
        assert resp.headers["content-type"].startswith("text/event-stream")
        for ev in parse_sse(resp.iter_lines()):
            out.append(ev)
            if stop is not None and stop(ev):
                break
    return out


def embedded(scene_path: Path, manifest_doc: dict, spp: int, seed: int, tile: int = 32, aovs: bool = False):
    """The embedded render of the same job (image, aovs) in float32, as the API's EXR holds it."""
    from lightnet.network import parse_manifest
    from lightnet.render import RenderSettings
    res = embedded_result(scene_path, parse_manifest(manifest_doc, source="test"),
                          RenderSettings(spp=spp, seed=seed, tile_size=tile, threads=2, aovs=aovs))
    return res.image.astype(np.float32), {k: v.astype(np.float32) for k, v in res.aovs.items()}


def preset(name: str) -> dict:
    from lightnet.network.presets import preset_path
    return yaml.safe_load(preset_path(name).read_text())


def exr_from(data: bytes, tmp: Path):
    from lightnet.io import read_exr
    p = tmp / f"got-{time.monotonic_ns()}.exr"
    p.write_bytes(data)
    rgb, layers = read_exr(p)
    return rgb.astype(np.float32), {k: v.astype(np.float32) for k, v in layers.items()}
