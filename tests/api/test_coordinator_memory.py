"""Issue 23, item 4, scaled down: a real coordinator (``lightnet serve coordinator`` with the
chart's env) inside a memory cgroup survives the hostile cases, one after another and all at once,
and its peak stays under a bound. bench/coordinator_memory.py runs the full-size cases under the
chart's 4 Gi limit (docs/performance.md).

The cases here: a 2048 x 2048 job (spp 64, so it is still rendering) on two lightop workers with
4 concurrent partial ``image.png`` GETs for 4 s; a 12 MB OBJ uploaded; /metrics with 24 jobs in
the store; an unauthenticated 32 MB body and malformed JSON; then all of them at once.

The bounds, MiB, from the parts (the sizes measured on this code, docs/performance.md):
  - the coordinator started (interpreter, numpy, numba, FastAPI, lightnet):        ~250
  - the 2048^2 job in its runner (a float64 frame, 2048^2 x 3 x 8 B = 96 MiB, and
    the tiles in flight):                                                          ~120
  - partial PNG builds: the ImageBuilds cache (128 MB) and at most two builds at
    once, each about one float image of the job (96 MiB):                          ~320
  - the 12 MB OBJ parsed streamed (about 6x the file: +295 MB for 47 MB) and its
    multipart part spooled:                                                         ~90
  - /metrics (sampled in the background, cached) and the 401s (refused before the
    body is read):                                                                  ~0
  BOUND_A (case a: 250 + 120 + 320 = 690, +30%) = 900: the image routes before issue 23 (a
  float64 copy of every stored tile and of the image per request; their files from git put on
  PYTHONPATH) peaked at 1811 in this case. BOUND (every later case, and all at once: the parts
  together, 780, plus what the allocator keeps of earlier cases, measured about +200, and 50%
  headroom) = 1536, inside the 2 GiB cgroup with 512 MiB to spare. Measured here: case a
  500-570, all at once 1090-1140. The cgroup limit is above the bounds, so a regression
  shows as a peak over its bound rather than as the kernel's OOM kill alone.
"""

from __future__ import annotations

import pytest

from helpers.coordinator_memory import GIB, MIB, HostileRun, cgroup_usable

pytestmark = pytest.mark.slow   # 30-55 s: a coordinator, two workers, five measured cases

LIMIT = 2 * GIB
BOUND_A = 900 * MIB
BOUND = 1536 * MIB
# /healthz must answer within the chart's liveness timeout (timeoutSeconds: 5): the bench holds it
# to 1 s, but on 2 shared cores under a whole-suite run one probe took 1.0 s at full size, and
# a test that fails on the machine's load would say nothing about memory.
LIVENESS_S = 5.0


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    why = cgroup_usable()
    if why is not None:
        pytest.skip(f"optional: cgroup v2 not writable (nor v1's memory hierarchy): {why}")
    with HostileRun(tmp_path_factory.mktemp("coordmem"), LIMIT, big=2048, obj_bytes=12 * MIB, jobs=24,
                    body_bytes=32 * MIB, image_seconds=4, big_spp=64,
                    probe_timeout=LIVENESS_S) as r:
        yield r


@pytest.mark.parametrize("case", ["a", "b", "c", "d", "e"])
def test_coordinator_survives_under_bound(run, case):
    res = run.run(case, getattr(run, f"case_{case}"))
    print(res.row())   # with -s: the measured row
    assert not any(n.startswith("FAILED") for n in res.notes), res.notes
    assert res.alive, f"coordinator died: {run.log.read_text()[-2000:]}"
    assert res.oom_kills == 0
    assert res.healthz_failed == 0 and res.healthz_max_s < LIVENESS_S, res.row()
    assert res.jobs_ok, "a job submitted before was lost"
    assert max(res.peak, res.peak_rss) < (BOUND_A if case == "a" else BOUND), res.row()
    if case == "d":
        assert any(": 401 in" in n or "closed" in n for n in res.notes), res.notes   # refused before the body


def test_kept_jobs_render_to_done(run):
    """After every case, each small job submitted in case c renders to done."""
    assert run.kept, "case c submitted no jobs"
    assert run.wait_kept_done(timeout=300)
