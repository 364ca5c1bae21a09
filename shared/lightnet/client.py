"""A client of the coordinator's HTTP API (docs/http-api.md), for ``lightnet submit | jobs | cancel``.

Plain HTTP with httpx; nothing of the server (FastAPI) is imported. Scenes are uploaded with the
meshes they reference, so the server never reads a path of this machine.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Iterator

import httpx

from .documents import read_document
from .errors import ApiError, LightnetError, ServerUnreachable  # noqa: F401 - ApiError lives in errors.py; importable here as before
from .scene.dependencies import scene_files


class ApiClient:
    """``ApiClient("http://host:8000", token)``: scenes, jobs, images and events."""

    def __init__(self, server: str, token: str | None = None, timeout: float = 60.0):
        if not server.startswith(("http://", "https://")):
            raise LightnetError(f"--server: expected http://host:port or https://..., got {server!r}")
        self.server = server.rstrip("/")
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.http = httpx.Client(base_url=self.server, headers=headers, timeout=timeout)

    def close(self) -> None:
        self.http.close()

    def _call(self, method: str, url: str, **kw) -> httpx.Response:
        try:
            resp = self.http.request(method, url, **kw)
        except httpx.HTTPError as exc:
            raise ServerUnreachable(f"cannot reach {self.server}: {exc}") from None
        if resp.status_code >= 400:
            self._raise(resp)
        return resp

    def upload_scene(self, path: str | Path) -> dict:
        """Upload a scene file with every file it reads (meshes, an OBJ's MTL, textures); returns the
        server's scene info."""
        path = Path(path)
        files = scene_files(path)  # the same validation as a local render, before any upload
        parts = [("scene", (path.name, files.pop(path.resolve().name), "application/octet-stream"))]
        parts += [("files", (name, data, "application/octet-stream")) for name, data in files.items()]
        return self._call("POST", "/v1/scenes", files=parts).json()

    def submit(self, scene: str | dict, network: str | dict = "direct", **fields) -> dict:
        body = {"scene": scene, "network": network, **{k: v for k, v in fields.items() if v is not None}}
        return self._call("POST", "/v1/jobs", json=body).json()

    def job(self, job_id: str) -> dict:
        return self._call("GET", f"/v1/jobs/{job_id}").json()

    def jobs(self, state: str | None = None, limit: int = 50, name: str | None = None,
             meta: dict[str, str] | None = None) -> list[dict]:
        """The newest ``limit`` jobs (one page), of ``state``, ``name`` and every ``meta`` value if given."""
        params = {"limit": limit, **({"state": state} if state else {}), **({"name": name} if name is not None else {}),
                  **{f"meta.{k}": v for k, v in (meta or {}).items()}}
        return self._call("GET", "/v1/jobs", params=params).json()["jobs"]

    def requeue(self, job_id: str) -> dict:
        """A failed or cancelled job queued again as a new job (its record)."""
        return self._call("POST", f"/v1/jobs/{job_id}/requeue").json()

    def set_priority(self, job_id: str, priority: int) -> dict:
        """A queued job's new priority (its record)."""
        return self._call("PATCH", f"/v1/jobs/{job_id}", json={"priority": priority}).json()

    def cancel(self, job_id: str) -> dict:
        return self._call("DELETE", f"/v1/jobs/{job_id}").json()

    def image(self, job_id: str, fmt: str = "exr", layer: str | None = None, exposure: float = 0.0) -> bytes:
        params = {k: v for k, v in (("layer", layer), ("exposure", exposure if fmt == "png" else None)) if v is not None}
        return self._call("GET", f"/v1/jobs/{job_id}/image.{fmt}", params=params).content

    def events(self, job_id: str, last_event_id: str | None = None,
               retries: int = 5) -> Iterator[tuple[str, str, dict]]:
        """(id, event, data) until the job ends; a dropped stream is resumed with Last-Event-ID."""
        failures = 0
        while True:
            headers = {"Last-Event-ID": last_event_id} if last_event_id else {}
            try:
                with self.http.stream("GET", f"/v1/jobs/{job_id}/events", headers=headers,
                                      timeout=httpx.Timeout(30.0, read=60.0)) as resp:
                    if resp.status_code >= 400:
                        resp.read()
                        self._raise(resp)
                    for eid, kind, data in parse_sse(resp.iter_lines()):
                        last_event_id = eid or last_event_id
                        failures = 0
                        yield eid, kind, data
                        if kind == "state" and data.get("state") in ("done", "failed", "cancelled"):
                            return
                if self.job(job_id)["state"] in ("done", "failed", "cancelled"):
                    return  # ended before the events this client had not seen yet
                problem = "the server ended the stream early"
            except (httpx.TransportError, httpx.StreamError) as exc:
                problem = str(exc)
            failures += 1
            if failures > retries:
                raise ServerUnreachable(f"event stream of {job_id}: {problem}")
            time.sleep(min(2.0, 0.2 * 2 ** failures))

    @staticmethod
    def _raise(resp: httpx.Response) -> None:
        """The server's error answer as an ApiError (its JSON body, else the start of its text)."""
        try:
            body = resp.json()
        except ValueError:
            body = None
        raise ApiError(resp.status_code, body if isinstance(body, dict) else None, resp.text[:300])


def parse_sse(lines: Iterator[str]) -> Iterator[tuple[str, str, dict]]:
    """Server-sent events from the lines of a ``text/event-stream`` body: ``(id, event, data)`` per
    event, data decoded as JSON. The one SSE reader of the project (the tests read events with it too)."""
    eid, kind, data = "", "message", []
    for line in lines:
        if line == "":
            if data:
                try:
                    yield eid, kind, json.loads("\n".join(data))
                except ValueError:
                    pass
            eid, kind, data = eid, "message", []
            continue
        if line.startswith(":"):
            continue
        field, _, value = line.partition(":")
        value = value[1:] if value.startswith(" ") else value
        if field == "id":
            eid = value
        elif field == "event":
            kind = value
        elif field == "data":
            data.append(value)


def network_arg(value: str) -> str | dict:
    """A preset name as is; a manifest file read (YAML) and sent inline."""
    p = Path(value)
    if p.suffix.lower() in (".yaml", ".yml", ".json") or p.is_file():
        doc = read_document(p, "manifest")  # the same limits as every manifest file (ValidationError)
        if not isinstance(doc, dict):
            raise LightnetError(f"--network: {value} must hold a manifest (a mapping)")
        return doc
    return value
