"""``lightnet submit | jobs | cancel``: the coordinator's HTTP API from the command line.

httpx loads only when one of these commands runs (an embedded render never imports it)."""

from __future__ import annotations

import sys
import time
from contextlib import closing

from . import settings


def add_commands(sub) -> None:
    def common(p):
        p.add_argument("--server", default=settings.SERVER.get(),
                       help=f"coordinator URL (env {settings.SERVER.name})")
        p.add_argument("--token", default=settings.API_TOKEN.get(),
                       help=f"API token (env {settings.API_TOKEN.name})")

    s = sub.add_parser("submit", help="render a scene on a coordinator (HTTP API): upload, watch, save")
    s.add_argument("scene", help="scene file (its meshes are uploaded with it)")
    s.add_argument("--network", default="direct", help="preset name, or a manifest file (sent inline)")
    s.add_argument("-o", "--output", default="out.exr", help="where to save the image (.exr or .png)")
    s.add_argument("--spp", type=int, default=16)
    s.add_argument("--width", type=int, default=None)
    s.add_argument("--height", type=int, default=None)
    s.add_argument("--seed", type=int, default=None)
    s.add_argument("--priority", type=int, default=0)
    s.add_argument("--aovs", action="store_true", help="one EXR layer per network node")
    s.add_argument("--placement", choices=("manifest", "cluster"), default="manifest",
                   help="cluster: every node runs on the lightop workers")
    s.add_argument("--exposure", type=float, default=0.0, help="PNG exposure in stops")
    s.add_argument("--no-wait", action="store_true", help="print the job id and return")
    s.add_argument("-q", "--quiet", action="store_true")
    common(s)
    s.set_defaults(func=cmd_submit)
    j = sub.add_parser("jobs", help="list a coordinator's jobs")
    j.add_argument("--state", default=None, choices=("queued", "setup", "rendering", "done", "failed", "cancelled"))
    j.add_argument("--limit", type=int, default=50)
    common(j)
    j.set_defaults(func=cmd_jobs)
    c = sub.add_parser("cancel", help="cancel a job on a coordinator")
    c.add_argument("job", help="job id (j-...)")
    common(c)
    c.set_defaults(func=cmd_cancel)


def _bar(done: int, total: int, t0: float, width: int = 30) -> str:
    el = time.monotonic() - t0
    filled = width * done // total if total else 0
    eta = el / done * (total - done) if done else 0.0
    return f"\r[{'#' * filled}{'-' * (width - filled)}] {done}/{total} tiles  {el:6.1f}s  ETA {eta:6.1f}s "


def cmd_submit(a) -> int:
    from .client import ApiClient, network_arg
    from .errors import LightnetError

    with closing(ApiClient(a.server, a.token)) as cl:
        from .io.outputs import check_output
        out = check_output(a.output)  # before the upload: a bad path must not cost a render
        fmt = "png" if out.suffix.lower() == ".png" else "exr"
        scene = cl.upload_scene(a.scene)
        job = cl.submit(scene["id"], network_arg(a.network), spp=a.spp, width=a.width, height=a.height,
                        seed=a.seed, priority=a.priority, aovs=a.aovs or None, placement=a.placement)
        jid = job["id"]
        print(f"{jid}: queued on {a.server} ({job['width']}x{job['height']}, {job['spp']} spp, network "
              f"{job['network']})", file=sys.stderr, flush=True)
        if a.no_wait:
            print(jid)
            return 0
        t0 = time.monotonic()
        state, reason = job["state"], None
        shown = False
        for _, kind, data in cl.events(jid):
            if kind == "tile" and not a.quiet:
                sys.stderr.write(_bar(int(data.get("done", 0)), int(data.get("total", 0)), t0))
                sys.stderr.flush()
                shown = True
            elif kind == "state":
                state, reason = data.get("state", state), data.get("reason")
        if shown:
            sys.stderr.write("\n")
        job = cl.job(jid)
        if job["state"] != "done":
            raise LightnetError(f"job {jid} {job['state']}: {job.get('reason') or reason or 'no reason given'}")
        data = cl.image(jid, fmt, exposure=a.exposure)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(data)
        phases = "  ".join(f"{k}: {v:.2f}s" for k, v in job["phases"].items())
        took = (job["finished"] or 0) - job["created"]
        print(f"{out}: {job['width']}x{job['height']} {job['spp']} spp, job {jid} done in {took:.2f}s  [{phases}]")
        return 0


def cmd_jobs(a) -> int:
    from .client import ApiClient
    with closing(ApiClient(a.server, a.token)) as cl:
        jobs = cl.jobs(a.state, a.limit)
    print(f"{'id':20} {'state':10} {'network':12} {'size':>9} {'spp':>5} {'tiles':>9} {'prio':>4}  created")
    for j in jobs:
        created = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(j["created"]))
        tiles = f"{j['tiles']['done']}/{j['tiles']['total']}"
        print(f"{j['id']:20} {j['state']:10} {j['network'][:12]:12} {j['width']:>4}x{j['height']:<4} {j['spp']:>5} "
              f"{tiles:>9} {j['priority']:>4}  {created}" + (f"  {j['reason']}" if j.get("reason") else ""))
    return 0


def cmd_cancel(a) -> int:
    from .client import ApiClient
    with closing(ApiClient(a.server, a.token)) as cl:
        j = cl.cancel(a.job)
    print(f"{j['id']}: {j['state']}" + (f" ({j['reason']})" if j.get("reason") else ""))
    return 0
