"""``lightnet submit | jobs | cancel | job status|wait|download|logs|requeue``: the coordinator's HTTP API
from the command line, scriptable as ``ray job`` is: ``--json`` prints the job record(s) on stdout,
the exit code tells bad input (2) from a failed job (3) from a server that is down (4)
(docs/cli.md).

httpx loads only when one of these commands runs (an embedded render never imports it)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from contextlib import closing

from . import settings

TERMINAL = ("done", "failed", "cancelled")


def meta_pair(text: str) -> tuple[str, str]:
    """``--meta KEY=VALUE`` as (KEY, VALUE); the value may hold '=' itself."""
    key, eq, value = text.partition("=")
    if not eq or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    return key, value


def add_commands(sub) -> None:
    def common(p):
        p.add_argument("--server", default=settings.SERVER.get(),
                       help=f"coordinator URL (env {settings.SERVER.name})")
        p.add_argument("--token", default=settings.API_TOKEN.get(),
                       help=f"API token (env {settings.API_TOKEN.name})")

    def as_json(p):
        p.add_argument("--json", action="store_true", help="print the job record(s) as JSON on stdout")

    s = sub.add_parser("submit", help="render a scene on a coordinator (HTTP API): upload, watch, save")
    s.add_argument("scene", help="scene file (its meshes are uploaded with it)")
    s.add_argument("--network", default="direct", help="preset name, or a manifest file (sent inline)")
    s.add_argument("-o", "--output", default="out.exr", help="where to save the image (.exr or .png)")
    s.add_argument("--spp", type=int, default=16, help="samples per pixel")
    s.add_argument("--width", type=int, default=None, help="image width (overrides the scene's camera)")
    s.add_argument("--height", type=int, default=None, help="image height (overrides the scene's camera)")
    s.add_argument("--seed", type=int, default=None, help="overrides the manifest's seed")
    s.add_argument("--priority", type=int, default=0, help="higher runs first (-100 to 100)")
    s.add_argument("--aovs", action="store_true", help="one EXR layer per network node")
    s.add_argument("--placement", choices=("manifest", "cluster"), default="manifest",
                   help="cluster: every node runs on the lightop workers")
    s.add_argument("--exposure", type=float, default=0.0, help="PNG exposure in stops")
    s.add_argument("--name", default="", help="the job's name (at most 200 characters)")
    s.add_argument("--meta", type=meta_pair, action="append", default=[], metavar="KEY=VALUE",
                   help="a metadata entry of the job (repeatable, at most 32)")
    s.add_argument("--no-wait", action="store_true", help="print the job id (or record, --json) and return")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress display")
    as_json(s)
    common(s)
    s.set_defaults(func=cmd_submit)
    j = sub.add_parser("jobs", help="list a coordinator's jobs")
    j.add_argument("--state", default=None, choices=("queued", "setup", "rendering", *TERMINAL),
                   help="only jobs in this state")
    j.add_argument("--limit", type=int, default=50, help="at most this many, newest first")
    j.add_argument("--name", default=None, help="only jobs of this name")
    j.add_argument("--meta", type=meta_pair, action="append", default=[], metavar="KEY=VALUE",
                   help="only jobs with this metadata value (repeatable: all of them)")
    as_json(j)
    common(j)
    j.set_defaults(func=cmd_jobs)
    c = sub.add_parser("cancel", help="cancel a job on a coordinator")
    c.add_argument("job", help="job id (j-...)")
    as_json(c)
    common(c)
    c.set_defaults(func=cmd_cancel)

    job = sub.add_parser("job", help="one job: status, wait, download, logs")
    jsub = job.add_subparsers(dest="action", required=True)
    # the job's actions show their defaults in --help as every command does (cli.HelpFormatter)
    jadd = jsub.add_parser

    def add_action(*args, **kw):
        return jadd(*args, formatter_class=job.formatter_class, **kw)
    jsub.add_parser = add_action
    st = jsub.add_parser("status", help="the job's record (state, tiles, phases, reason)")
    st.add_argument("job", help="job id (j-...)")
    as_json(st)
    common(st)
    st.set_defaults(func=cmd_job_status)
    w = jsub.add_parser("wait", help="wait until the job ends; exit 0 if done, 3 if failed or cancelled")
    w.add_argument("job", help="job id (j-...)")
    w.add_argument("-q", "--quiet", action="store_true", help="no progress display")
    as_json(w)
    common(w)
    w.set_defaults(func=cmd_job_wait)
    d = jsub.add_parser("download", help="save the job's image")
    d.add_argument("job", help="job id (j-...)")
    d.add_argument("-o", "--output", default="out.exr", help="where to save the image (.exr or .png)")
    d.add_argument("--layer", default=None, help="one node's layer (a job rendered with --aovs)")
    d.add_argument("--exposure", type=float, default=0.0, help="PNG exposure in stops")
    common(d)
    d.set_defaults(func=cmd_job_download)
    lg = jsub.add_parser("logs", help="the job's event log (states, attempts, phases, notices), until it ends")
    lg.add_argument("job", help="job id (j-...)")
    as_json(lg)
    common(lg)
    lg.set_defaults(func=cmd_job_logs)
    rq = jsub.add_parser("requeue", help="queue a failed or cancelled job again (a new job, same spec, name, metadata)")
    rq.add_argument("job", help="job id (j-...)")
    as_json(rq)
    common(rq)
    rq.set_defaults(func=cmd_job_requeue)


def _print_json(value) -> None:
    print(json.dumps(value, indent=1, sort_keys=True), flush=True)


def _say(text: str) -> None:
    """A line for the person watching, on stderr (stdout stays for what scripts read)."""
    try:
        print(text, file=sys.stderr, flush=True)
    except BrokenPipeError:
        pass


def _watch(cl, jid: str, quiet: bool) -> dict:
    """Follow the job's events until it ends, with the one progress display (tiles; setup phases and
    notices as lines); returns the final job record."""
    from .progress import Progress

    bar = None if quiet else Progress(sys.stderr)
    for _, kind, data in cl.events(jid):
        if bar is None:
            continue
        if kind == "tile":
            bar.tiles(int(data.get("done", 0)), int(data.get("total", 0)))
        elif kind == "phase" and data.get("name"):
            bar.note(f"{data['name']}: {float(data.get('seconds', 0.0)):.2f}s")
        elif kind == "setup" and data.get("stage"):
            bar.setup(str(data.get("node", "?")), str(data["stage"]), int(data.get("done", 0)),
                      int(data.get("total", 0)))
        elif kind == "notice" and data.get("message"):
            bar.note(str(data["message"]))
        elif kind == "state" and data.get("state") not in TERMINAL:
            bar.note(f"{jid}: {data.get('state')}" + (f" ({data['reason']})" if data.get("reason") else ""))
    if bar is not None:
        bar.close()
    return cl.job(jid)


def _ended(job: dict) -> None:
    """JobFailed (exit 3) unless ``job`` is done."""
    from .errors import JobFailed

    if job["state"] != "done":
        raise JobFailed(f"job {job['id']} {job['state']}: {job.get('reason') or 'no reason given'}")


def cmd_submit(a) -> int:
    from .client import network_arg

    with _client(a) as cl:
        from .io.outputs import check_output
        out = check_output(a.output)  # before the upload: a bad path must not cost a render
        fmt = "png" if out.suffix.lower() == ".png" else "exr"
        scene = cl.upload_scene(a.scene)
        job = cl.submit(scene["id"], network_arg(a.network), spp=a.spp, width=a.width, height=a.height,
                        seed=a.seed, priority=a.priority, aovs=a.aovs or None, placement=a.placement,
                        name=a.name or None, metadata=dict(a.meta) or None)
        jid = job["id"]
        _say(f"{jid}: queued on {a.server} ({job['width']}x{job['height']}, {job['spp']} spp, network "
             f"{job['network']})")
        if a.no_wait:
            if a.json:
                _print_json(job)
            else:
                print(jid, flush=True)
            return 0
        try:
            job = _watch(cl, jid, a.quiet)
        except KeyboardInterrupt:
            # the job is the server's now: leaving the watch does not cancel it
            _say(f"\nlightnet: {jid} keeps running on {a.server}; follow it with 'lightnet job wait {jid}', "
                 f"cancel it with 'lightnet cancel {jid} --server {a.server}'")
            raise
        if a.json and job["state"] != "done":
            _print_json(job)
        _ended(job)
        data = cl.image(jid, fmt, exposure=a.exposure)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(data)
        if a.json:
            _print_json({**job, "output": str(out)})
            return 0
        phases = "  ".join(f"{k}: {v:.2f}s" for k, v in job["phases"].items())
        took = (job["finished"] or 0) - job["created"]
        print(f"{out}: {job['width']}x{job['height']} {job['spp']} spp, job {jid} done in {took:.2f}s  [{phases}]")
        return 0


def _row(j: dict) -> str:
    created = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(j["created"]))
    tiles = f"{j['tiles']['done']}/{j['tiles']['total']}"
    return (f"{j['id']:20} {j['state']:10} {j['network'][:12]:12} {j['width']:>4}x{j['height']:<4} {j['spp']:>5} "
            f"{tiles:>9} {j['priority']:>4}  {created}" + (f"  {j['reason']}" if j.get("reason") else ""))


def cmd_jobs(a) -> int:
    with _client(a) as cl:
        jobs = cl.jobs(a.state, a.limit, name=a.name, meta=dict(a.meta))
    if a.json:
        _print_json(jobs)
        return 0
    print(f"{'id':20} {'state':10} {'network':12} {'size':>9} {'spp':>5} {'tiles':>9} {'prio':>4}  created")
    for j in jobs:
        print(_row(j))
    return 0


def _client(a):
    """The coordinator's HTTP client for a command's --server and --token (httpx loads only here)."""
    from .client import ApiClient
    return closing(ApiClient(a.server, a.token))


def _state_line(j: dict) -> str:
    return f"{j['id']}: {j['state']}" + (f" ({j['reason']})" if j.get("reason") else "")


def _show(a, j: dict, text: str) -> None:
    """The job as JSON with --json, else one line of text."""
    if a.json:
        _print_json(j)
    else:
        print(text)


def cmd_cancel(a) -> int:
    with _client(a) as cl:
        j = cl.cancel(a.job)
    _show(a, j, _state_line(j))
    return 0


def cmd_job_status(a) -> int:
    with _client(a) as cl:
        j = cl.job(a.job)
    if a.json:
        _print_json(j)
        return 0
    phases = "  ".join(f"{k}: {v:.2f}s" for k, v in (j.get("phases") or {}).items())
    print(_state_line(j)
          + f"  {j['tiles']['done']}/{j['tiles']['total']} tiles  {j['width']}x{j['height']} {j['spp']} spp  "
          f"network {j['network']}" + (f"  [{phases}]" if phases else ""))
    return 0


def cmd_job_requeue(a) -> int:
    with _client(a) as cl:
        j = cl.requeue(a.job)
    _show(a, j, f"{j['id']}: {j['state']} (requeued from {a.job})")
    return 0


def cmd_job_wait(a) -> int:
    with _client(a) as cl:
        j = _watch(cl, a.job, a.quiet)
    _show(a, j, _state_line(j))
    _ended(j)
    return 0


def cmd_job_download(a) -> int:
    from .io.outputs import check_output

    out = check_output(a.output)
    fmt = "png" if out.suffix.lower() == ".png" else "exr"
    with _client(a) as cl:
        data = cl.image(a.job, fmt, layer=a.layer, exposure=a.exposure)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(data)
    print(f"{out}: {len(data)} bytes of job {a.job}")
    return 0


def cmd_job_logs(a) -> int:
    with _client(a) as cl:
        last_tiles = -1
        for eid, kind, data in cl.events(a.job):
            if a.json:
                print(json.dumps({"id": eid, "event": kind, **data}, sort_keys=True), flush=True)
                continue
            if kind == "tile":
                done, total = int(data.get("done", 0)), int(data.get("total", 0)) or 1
                tenth = 10 * done // total
                if tenth == last_tiles:
                    continue  # a line per tenth of the tiles, not one per tile
                last_tiles = tenth
            at = data.get("at")
            stamp = time.strftime("%H:%M:%S", time.localtime(at)) + " " if isinstance(at, (int, float)) else ""
            rest = " ".join(f"{k}={v}" for k, v in data.items() if k != "at")
            print(f"{stamp}{kind:8} {rest}", flush=True)
    return 0
