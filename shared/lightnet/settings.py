"""Every ``LIGHTNET_*`` environment variable in one place: its name, type, default and meaning.

As rq's ``defaults.py``: one module of named settings, so a deployment finds them all in one
table (docs/settings.md, generated from this module) and no other module reads the environment
for one. A setting is read when asked for (``settings.MAX_RUNNING.get()``, or
``settings.get("LIGHTNET_MAX_RUNNING")``), never frozen at import: tests and the local cluster set
variables per process, and some are read late (a password file named by a flag, a cluster key).
An unset or empty variable means the default; a value that does not parse is a LightnetError
naming the variable. Only the standard library is imported: this sits below every layer.

Regenerate the table after a change: ``python -m lightnet.settings --write docs/settings.md``
(tests/test_settings.py fails while it is stale, or while another module reads a LIGHTNET_* name).
"""

from __future__ import annotations

import json
import os
import re
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from .errors import ClusterError, LightnetError

KIB, MIB, GIB = 1 << 10, 1 << 20, 1 << 30

Env = Mapping[str, str]

_SIZE = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*([kmgt]?)i?b?\s*$", re.IGNORECASE)
_UNITS = {"": 1, "k": KIB, "m": MIB, "g": GIB, "t": 1 << 40}


def parse_size(text: str) -> int:
    """``4000000``, ``4M``, ``8GiB`` -> bytes (binary units: 4M = 4 MiB); ValueError otherwise."""
    m = _SIZE.match(text)
    if not m:
        raise ValueError(text)
    return int(float(m.group(1)) * _UNITS[m.group(2).lower()])


@dataclass(frozen=True)
class Setting:
    """One environment variable: ``get()`` is its value now, the default where it is unset or empty."""

    name: str
    default: Any          # the value, or a function computing it when read (machine-dependent ones)
    doc: str
    used_by: str          # who reads it, for the table
    shown_default: str = ""  # how the table shows a computed default
    error: type[LightnetError] = field(default=LightnetError, repr=False)
    kind = "text"

    def raw(self, env: Env | None = None) -> str | None:
        """The variable's text as set (``env`` instead of the process environment), None if unset."""
        return (os.environ if env is None else env).get(self.name)

    def get(self, env: Env | None = None) -> Any:
        raw = self.raw(env)
        if raw is None or self._blank(raw):
            return self.default() if callable(self.default) else self.default
        return self.parse(raw)

    def parse(self, raw: str) -> Any:
        return raw

    def _blank(self, raw: str) -> bool:
        return raw == ""

    def bad(self, expected: str, raw: str) -> LightnetError:
        """The error for a value that does not parse: it names the variable and what it expected."""
        return self.error(f"{self.name}: expected {expected}, got {raw[:40]!r}")

    def table_default(self) -> str:
        if self.shown_default:
            return self.shown_default
        return "unset" if self.default is None else f"`{self.default}`"


class Text(Setting):
    """A string (a URL, a token, a password), as set."""

    def get(self, env: Env | None = None) -> str | None:
        return super().get(env)


class Secret(Text):
    """A string that must not be shown: a password, a token, a key."""

    kind = "secret"


class Integer(Setting):
    """A whole number."""

    kind = "integer"

    def get(self, env: Env | None = None) -> int | None:
        return super().get(env)

    def parse(self, raw: str) -> int:
        try:
            return int(raw)
        except ValueError:
            raise self.bad("an integer", raw) from None

    def _blank(self, raw: str) -> bool:
        return not raw.strip()


class Size(Setting):
    """A positive number of bytes (or of values): ``4000000``, ``4M``, ``8GiB``."""

    kind = "size"

    def get(self, env: Env | None = None) -> int:
        return super().get(env)

    def parse(self, raw: str) -> int:
        try:
            value = parse_size(raw)
        except ValueError:
            raise self.bad("a size such as 4000000 or 4M", raw) from None
        if value < 1:
            raise self.error(f"{self.name}: must be at least 1, got {raw[:40]!r}")
        return value

    def _blank(self, raw: str) -> bool:
        return not raw.strip()

    def table_default(self) -> str:
        if self.shown_default or not isinstance(self.default, int):
            return super().table_default()
        for unit, size in (("G", GIB), ("M", MIB), ("K", KIB)):
            if self.default >= size and self.default % size == 0:
                return f"`{self.default // size}{unit}`"
        return f"`{self.default}`"


class Count(Size):
    """A positive count; read as sizes are, so ``100k`` works too."""

    kind = "count"


class Flag(Setting):
    """On or off: ``1``/``true``/``yes``/``on`` or ``0``/``false``/``no``/``off``."""

    kind = "flag"
    _ON, _OFF = ("1", "true", "yes", "on"), ("0", "false", "no", "off")

    def get(self, env: Env | None = None) -> bool:
        return super().get(env)

    def parse(self, raw: str) -> bool:
        v = raw.strip().lower()
        if v in self._ON:
            return True
        if v in self._OFF:
            return False
        raise self.bad("1 or 0 (true/false, yes/no, on/off)", raw)

    def _blank(self, raw: str) -> bool:
        return not raw.strip()

    def table_default(self) -> str:
        return "off" if not self.default else "on"


class File(Setting):
    """A file or folder."""

    kind = "path"

    def get(self, env: Env | None = None) -> Path | None:
        return super().get(env)

    def parse(self, raw: str) -> Path:
        return Path(raw)


class Folders(Setting):
    """Folders separated by ``os.pathsep`` (``:``), empty entries skipped."""

    kind = "paths"

    def get(self, env: Env | None = None) -> list[Path]:
        return list(super().get(env))

    def parse(self, raw: str) -> list[Path]:
        return [Path(p) for p in raw.split(os.pathsep) if p]


class Json(Setting):
    """A JSON document (its shape is checked by the reader: limits, cluster options); unset, the
    default (an empty object), so that a value of ``null`` is still refused by the reader."""

    kind = "JSON"

    def parse(self, raw: str) -> Any:
        try:
            return json.loads(raw)
        except ValueError as exc:
            raise self.error(f"{self.name}: not valid JSON ({exc})") from None


def cgroup_memory_limit(root: Path = Path("/sys/fs/cgroup")) -> int | None:
    """The container's memory limit in bytes (cgroup v2 ``memory.max``, else v1
    ``memory.limit_in_bytes``), or None where there is none: in a pod the host's RAM is not what
    this process may use."""
    for name in ("memory.max", "memory/memory.limit_in_bytes"):
        try:
            text = (root / name).read_text().strip()
        except OSError:
            continue
        if text.isdigit() and int(text) < 1 << 60:   # v1 says "no limit" with a huge number, v2 with "max"
            return int(text)
    return None


def _default_memory() -> int:
    """Three quarters of the machine's memory, or of the container's limit when it has one (cgroup),
    at most 64 GiB."""
    try:
        ram = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        ram = 8 * GIB
    limit = cgroup_memory_limit()
    if limit is not None:
        ram = min(ram, limit)
    return int(min(0.75 * ram, 64 * GIB))


def _default_cache() -> Path:
    return Path(tempfile.gettempdir()) / "lightnet-scenes"


# -- the settings --------------------------------------------------------------------------------
# Grouped as the table shows them. `used_by` names the readers, so a deployment knows which
# processes need a variable.

# Redis and the cluster
REDIS = Text("LIGHTNET_REDIS", "redis://localhost:6379/0",
             "the cluster's Redis (`rediss://` for TLS), or a Redis Cluster (`redis+cluster://host:port,host:port`, "
             "`rediss+cluster://`); a password in it is used and never shown",
             "`lightnet serve *`, healthcheck.py")
REDIS_PASSWORD = Secret("LIGHTNET_REDIS_PASSWORD", None,
                        "the Redis password, so it need not be in the URL (a password in the URL wins)",
                        "every Redis connection")
REDIS_PASSWORD_FILE = File("LIGHTNET_REDIS_PASSWORD_FILE", None,
                           "a file whose first line is the Redis password (`--redis-password-file` sets it)",
                           "every Redis connection")
CLUSTER_KEY = Secret("LIGHTNET_CLUSTER_KEY", None,
                     "cluster key (at least 16 bytes): sign and check every message (docs/security.md)",
                     "every cluster process")
CLUSTER_KEY_FILE = File("LIGHTNET_CLUSTER_KEY_FILE", None,
                        "a file holding the cluster key, where `LIGHTNET_CLUSTER_KEY` is unset",
                        "every cluster process")
CLUSTER_OPTIONS = Json("LIGHTNET_CLUSTER_OPTIONS", dict,
                       "session options as a JSON object, e.g. `{\"window\": 3}` (docs/distribution.md)",
                       "`render --cluster`, coordinator", shown_default="unset (`{}`)", error=ClusterError)
CACHE = File("LIGHTNET_CACHE", _default_cache,
             "where workers and coordinators unpack the scenes of sessions", "workers, coordinator",
             shown_default="`$TMPDIR/lightnet-scenes`")

# Limits on what lightnet accepts (docs/scene-format.md, docs/http-api.md)
MAX_DOCUMENT_BYTES = Size("LIGHTNET_MAX_DOCUMENT_BYTES", 4 * MIB,
                          "largest scene or manifest file (real scenes are KBs: geometry lives in mesh files)",
                          "every reader of documents")
MAX_MESH_BYTES = Size("LIGHTNET_MAX_MESH_BYTES", 512 * MIB,
                      "largest OBJ/PLY/serialized mesh file (parsing holds about ten times the file)",
                      "scene loading")
MAX_DOCUMENT_VALUES = Count("LIGHTNET_MAX_DOCUMENT_VALUES", 100_000,
                            "values in one document after YAML aliases are expanded", "every reader of documents")
MAX_DOCUMENT_DEPTH = Count("LIGHTNET_MAX_DOCUMENT_DEPTH", 64,
                           "nesting of lists and mappings in one document", "every reader of documents")
MAX_MEMORY = Size("LIGHTNET_MAX_MEMORY", _default_memory,
                  "memory a network may plan to use: the builder refuses a network estimated above it",
                  "network builder", shown_default="3/4 of RAM (or of the container's cgroup limit), at most `64G`")
LIMITS = Json("LIGHTNET_LIMITS", dict,
              "the job service's limits as a JSON object, e.g. `{\"max_spp\": 256}` (docs/http-api.md)",
              "coordinator", shown_default="unset (`{}`)")

# The coordinator (docs/http-api.md)
DATA_DIR = File("LIGHTNET_DATA_DIR", Path("lightnet-data"),
                "finished images and the scene cache (`--data-dir`)", "coordinator",
                shown_default="`./lightnet-data`")
API_TOKEN = Secret("LIGHTNET_API_TOKEN", None,
                   "when set, every `/v1` request needs `Authorization: Bearer <token>`; the client's `--token`",
                   "coordinator, `lightnet submit`, `jobs`, `cancel`")
MAX_RUNNING = Integer("LIGHTNET_MAX_RUNNING", 2,
                      "jobs one coordinator drives at once (`--concurrency`); 0: the API only", "coordinator")
RENDER_THREADS = Integer("LIGHTNET_RENDER_THREADS", None,
                         "tile threads per job of the in-process renderer (`--threads`)", "coordinator",
                         shown_default="all cores")
JOB_LEASE_MS = Integer("LIGHTNET_JOB_LEASE_MS", 5000,
                       "a job whose coordinator has not renewed its lease this long is taken over (>= 500)",
                       "coordinator")
BODY_TIMEOUT_S = Integer("LIGHTNET_BODY_TIMEOUT_S", 30,
                         "a request body of which nothing arrives this many seconds is answered 408 (>= 1)",
                         "coordinator")
EXAMPLES = File("LIGHTNET_EXAMPLES", None,
                "folder whose `*/scene.yaml` `GET /v1/examples` offers (set in the image)", "coordinator",
                shown_default="the checkout's `examples/`")
PORT = Integer("LIGHTNET_PORT", 8000,
               "the coordinator's port the container health check asks (docker-compose.yml: the host port)",
               "healthcheck.py")

# Logs (docs/deploy.md, Logs and metrics)
LOG_FORMAT = Text("LIGHTNET_LOG_FORMAT", "text",
                  "`text` (one readable line) or `json` (one JSON object a line, with job, session, node and "
                  "worker when known; `--log-format`)", "`lightnet serve *`")
ACCESS_LOG = Flag("LIGHTNET_ACCESS_LOG", False,
                  "log every HTTP request (uvicorn's access log, at INFO; `--access-log`)", "coordinator")

# Everything else
SERVER = Text("LIGHTNET_SERVER", "http://localhost:8000", "the coordinator `--server` talks to",
              "`lightnet submit`, `jobs`, `cancel`")
PRESETS = Folders("LIGHTNET_PRESETS", (),
                  "folders searched for preset manifests before the packaged ones (compose and Helm mount one)",
                  "manifest loading", shown_default="none")
NUMBA_FULL_REFRESH = Flag("LIGHTNET_NUMBA_FULL_REFRESH", False,
                          "keep numba's own kernel loader (its one-off registry set-up; docs/performance.md)",
                          "`lightnet render`")

SETTINGS: tuple[Setting, ...] = tuple(v for v in list(globals().values()) if isinstance(v, Setting))
BY_NAME: dict[str, Setting] = {s.name: s for s in SETTINGS}


@dataclass(frozen=True)
class Outside:
    """A LIGHTNET_* variable of the build, compose and test scripts: lightnet itself never reads it."""

    name: str
    default: str
    doc: str
    used_by: str


# Listed so the one table names every LIGHTNET_* variable a deployment or a developer meets.
OUTSIDE: tuple[Outside, ...] = (
    Outside("LIGHTNET_TAG", "`0.1.0`", "tag of the images deploy/build-images.sh builds and compose runs",
            "deploy/build-images.sh, docker-compose.yml"),
    Outside("LIGHTNET_BIND", "`127.0.0.1`", "host address compose publishes the API on (0.0.0.0: the network)",
            "docker-compose.yml"),
    Outside("LIGHTNET_REDIS_SCHEME", "`redis`", "scheme of the Redis URL compose gives the services "
            "(`redis+cluster` with the profile redis-cluster, docs/deploy.md)", "docker-compose.yml"),
    Outside("LIGHTNET_REDIS_HOSTS", "`redis:6379`", "host:port (or seed nodes host:port,host:port) of that URL",
            "docker-compose.yml"),
    Outside("LIGHTNET_IMAGE", "`lightnet:0.1.0`", "base image a role image is built on (a build argument)",
            "services/*/Dockerfile"),
    Outside("LIGHTNET_LOCAL_BASE", "`lightnet-local/python:3.11-bookworm`",
            "name of the local stand-in for the Python base image", "deploy/build-local-base.sh, build-images.sh"),
    Outside("LIGHTNET_LOCAL_REDIS", "`lightnet-local/redis:7-bookworm`",
            "name of the local stand-in for the redis:7 image", "deploy/build-local-base.sh, build-images.sh"),
    Outside("LIGHTNET_SKIP_COMPOSE", "unset", "set: scripts/test.sh leaves the compose cluster test out",
            "scripts/test.sh"),
    Outside("LIGHTNET_COMPOSE_ARGS", "unset", "extra arguments of tests/deploy/compose_driver.py",
            "scripts/ci-compose.sh"),
    Outside("LIGHTNET_HELM", "helm on PATH", "the helm binary the chart tests run", "scripts/ci-helm.sh, tests/deploy"),
    Outside("LIGHTNET_TEST_PHOTON_GATE", "unset", "`redis-url key`: a test op's first photon chunk waits while "
            "that key exists", "tests/helpers/leftover_ops.py"),
    Outside("LIGHTNET_VIEWER_SHOTS", "unset", "folder the web viewer test saves screenshots to",
            "tests/api/test_web_viewer.py"),
)


def setting(name: str) -> Setting:
    """The setting called ``name`` (``"LIGHTNET_REDIS"``); KeyError for a name that is none."""
    return BY_NAME[name]


def get(name: str, env: Env | None = None) -> Any:
    """The value of setting ``name`` now (from ``env`` instead of the process environment if given)."""
    return BY_NAME[name].get(env)


BEGIN, END = "<!-- settings table: begin (python -m lightnet.settings --write docs/settings.md) -->", \
    "<!-- settings table: end -->"


def table() -> str:
    """The Markdown tables of docs/settings.md: every setting, then the variables of the scripts."""
    rows = ["| variable | type | default | what | read by |", "|---|---|---|---|---|"]
    rows += [f"| `{s.name}` | {s.kind} | {s.table_default()} | {s.doc} | {s.used_by} |" for s in SETTINGS]
    rows += ["", "Variables of the build, compose and test scripts (lightnet itself never reads them):", "",
             "| variable | default | what | used by |", "|---|---|---|---|"]
    rows += [f"| `{o.name}` | {o.default} | {o.doc} | {o.used_by} |" for o in OUTSIDE]
    return "\n".join(rows) + "\n"


def write_table(path: Path) -> bool:
    """Replace the table between the markers of ``path``; True if the file changed."""
    text = path.read_text(encoding="utf-8")
    if BEGIN not in text or END not in text.split(BEGIN, 1)[1]:
        raise LightnetError(f"{path}: no settings table markers ({BEGIN} ... {END})")
    head, rest = text.split(BEGIN, 1)
    tail = rest.split(END, 1)[1]
    new = head + BEGIN + "\n" + table() + END + tail
    if new != text:
        path.write_text(new, encoding="utf-8")
    return new != text


def main(argv: list[str]) -> int:
    if argv[:1] == ["--write"] and len(argv) == 2:
        changed = write_table(Path(argv[1]))
        print(f"{argv[1]}: {'updated' if changed else 'up to date'}")
        return 0
    if argv:
        print("usage: python -m lightnet.settings [--write docs/settings.md]", file=sys.stderr)
        return 2
    sys.stdout.write(table())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
