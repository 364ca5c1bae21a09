"""Issue 23, item 4: does a coordinator with the Helm chart's default memory limit survive every
hostile case with 1 GiB to spare?

    sudo nice .venv/bin/python bench/coordinator_memory.py [--big 4096] [--obj-mb 47] [--jobs 136]
                                                          [--body-mb 256] [--seconds 10]

Needs root and a writable cgroup filesystem (v2 with the memory controller, else v1's memory
hierarchy). Starts a real redis-server, two ``lightnet serve lightop`` workers and one
``lightnet serve coordinator`` (as the chart runs it: LIGHTNET_API_TOKEN, LIGHTNET_DATA_DIR,
LIGHTNET_MAX_RUNNING = the chart's concurrency, the default limits) moved into a memory cgroup
whose limit is the chart's ``coordinator.resources.limits.memory`` before it allocates anything.
Then runs, one after another and then all at once:

  a. a --big x --big job rendering (``direct``, spp 1, placed on the workers), with 4 concurrent
     partial ``image.png`` GETs repeated for --seconds, then cancelled;
  b. an OBJ of --obj-mb uploaded through ``POST /v1/scenes`` (multipart, streamed by the client);
  c. /metrics (4 concurrent scrapers for 3 s) with --jobs small jobs in the store;
  d. an unauthenticated ``POST /v1/jobs`` with a --body-mb body streamed by the client, and
     malformed JSON without a token;
  e. all of a-d at once.

Per case: the kernel's peak of the cgroup (``memory.peak`` / v1 ``memory.max_usage_in_bytes``,
reset before each case; page cache of files the coordinator writes included), the anonymous part
sampled at 20 Hz, the spare (limit - peak), the coordinator's VmHWM, whether it survived (alive,
/healthz probed every 0.25 s with a 1 s timeout, OOM kills of the cgroup) and whether every job
submitted before is still there (and the done ones still done). Exit status 1 when a case leaves
less than 1 GiB to spare or the coordinator did not survive.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import tests_on_path  # noqa: F401  (tests/ on sys.path: the test helpers)
from helpers.coordinator_memory import GIB, HEADER, MIB, HostileRun, cgroup_usable, chart_coordinator_limit

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--big", type=int, default=4096, help="side of the big job (case a)")
    ap.add_argument("--obj-mb", type=float, default=47, help="size of the OBJ upload (case b)")
    ap.add_argument("--jobs", type=int, default=136, help="jobs in the store for /metrics (case c)")
    ap.add_argument("--body-mb", type=int, default=256, help="unauthenticated body (case d)")
    ap.add_argument("--seconds", type=float, default=10, help="how long case a polls image.png")
    ap.add_argument("--limit", default=None, help="cgroup limit in bytes (default: the chart's)")
    ap.add_argument("--cases", default="abcde", help="which cases to run, in order ('a', 'abcdeee')")
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = ap.parse_args()
    why = cgroup_usable()
    if why is not None:
        sys.exit(f"coordinator_memory: cgroups not usable here ({why}); run as root on a host with a "
                 "writable cgroup filesystem")
    limit = int(args.limit) if args.limit else chart_coordinator_limit(REPO / "helm/lightnet/values.yaml")
    with tempfile.TemporaryDirectory(prefix="lightnet-coordmem-") as tmp, \
            HostileRun(Path(tmp), limit, big=args.big, obj_bytes=int(args.obj_mb * MIB), jobs=args.jobs,
                       body_bytes=args.body_mb * MIB, image_seconds=args.seconds) as run:
        print(f"cgroup {run.cg.version} {run.cg.path}, memory limit {limit / MIB:.0f} MiB (the chart's coordinator "
              f"limit), coordinator pid {run.proc.pid}", flush=True)
        cases = {"a": ("a. 4 partial PNGs of a rendering job", run.case_a), "b": ("b. OBJ upload", run.case_b),
                 "c": ("c. /metrics", run.case_c), "d": (f"d. unauthenticated {args.body_mb} MB body", run.case_d),
                 "e": ("e. a-d at once", run.case_e)}
        for letter in args.cases:       # a letter twice runs that case twice (does memory come back?)
            name, fn = cases[letter]
            res = run.run(name, fn)
            print(f"{name}: peak {res.peak / MIB:.0f} MiB, RSS {res.peak_rss / MIB:.0f} MiB, "
                  f"spare {res.spare / MIB:.0f} MiB, alive {res.alive}, {'; '.join(res.notes)}", flush=True)
        kept = run.wait_kept_done()
        if not run.peak_resets:
            print("(the kernel does not reset the cgroup's peak: peaks are memory.current sampled at 20 Hz)")
        print()
        print(HEADER)
        for res in run.results:
            print(res.row())
        print(f"\nevery one of the {len(run.kept)} jobs kept rendered to done: {kept}")
        ok = kept and all(r.alive and r.oom_kills == 0 and r.spare >= GIB and r.jobs_ok and r.healthz_max_s < 1
                          and not any(n.startswith("FAILED") for n in r.notes) for r in run.results)
        print("target (every case survived with 1 GiB to spare):", "met" if ok else "NOT met")
        if args.json:
            args.json.write_text(json.dumps([{**r.__dict__, "spare": r.spare} for r in run.results], indent=1))
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
