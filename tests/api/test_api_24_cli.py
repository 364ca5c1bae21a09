"""Issue 24, item 4 against a real coordinator (uvicorn) on the module's redis-server: --json on
submit, jobs and cancel; lightnet job status|wait|download|logs; exit code 3 for a job that did not
finish; Ctrl-C in submit leaves the job running and says how to cancel it."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest

from helpers.coordinator import Coordinator
from helpers.jobs import wait_job
from helpers.scene_docs import scene_file
from lightnet.io import read_exr


@pytest.fixture(scope="module")
def coord(redis_server, tmp_path_factory):
    with Coordinator(redis_server.url, tmp_path_factory.mktemp("coord24"), concurrency=1) as c:
        yield c


def cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "lightnet.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout)


def test_submit_json_then_job_status_wait_download_logs(coord, tmp_path):
    scene = scene_file(tmp_path, 16)
    out = tmp_path / "o.exr"
    p = cli("submit", scene, "--spp", 1, "--server", coord.url, "-o", out, "--json")
    assert p.returncode == 0, p.stderr
    job = json.loads(p.stdout)
    assert job["state"] == "done" and job["output"] == str(out) and out.is_file()
    jid = job["id"]
    st = cli("job", "status", jid, "--server", coord.url, "--json")
    assert st.returncode == 0 and json.loads(st.stdout)["id"] == jid
    human = cli("job", "status", jid, "--server", coord.url)
    assert human.returncode == 0 and human.stdout.startswith(f"{jid}: done")
    w = cli("job", "wait", jid, "--server", coord.url)
    assert w.returncode == 0 and f"{jid}: done" in w.stdout
    dl = tmp_path / "again.exr"
    d = cli("job", "download", jid, "--server", coord.url, "-o", dl)
    assert d.returncode == 0, d.stderr
    assert (read_exr(dl)[0] == read_exr(out)[0]).all()
    lg = cli("job", "logs", jid, "--server", coord.url, "--json")
    events = [json.loads(line) for line in lg.stdout.splitlines()]
    assert lg.returncode == 0 and events[-1]["event"] == "state" and events[-1]["state"] == "done"
    ls = cli("jobs", "--server", coord.url, "--json")
    assert ls.returncode == 0 and jid in [j["id"] for j in json.loads(ls.stdout)]


def test_a_cancelled_job_is_exit_code_3_and_cancel_json(coord, tmp_path):
    scene = scene_file(tmp_path, 64)
    p = cli("submit", scene, "--network", "direct", "--spp", 4096, "--server", coord.url, "--no-wait", "--json")
    assert p.returncode == 0, p.stderr
    jid = json.loads(p.stdout)["id"]
    c = cli("cancel", jid, "--server", coord.url, "--json")
    assert c.returncode == 0 and json.loads(c.stdout)["state"] == "cancelled"
    w = cli("job", "wait", jid, "--server", coord.url, "-q")
    assert w.returncode == 3 and "cancelled" in w.stderr, (w.returncode, w.stderr)
    missing = cli("job", "status", "j-0000000000000000", "--server", coord.url)
    assert missing.returncode == 2 and "not found" in missing.stderr


def test_ctrl_c_in_submit_leaves_the_job_running(coord, tmp_path):
    scene = scene_file(tmp_path, 64)
    p = subprocess.Popen([sys.executable, "-m", "lightnet.cli", "submit", str(scene), "--network", "direct",
                          "--spp", "4096", "--server", coord.url, "-o", str(tmp_path / "o.exr")],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = p.stderr.readline()   # "j-...: queued on ..." once the job exists
    assert ": queued on " in first, first
    jid = first.split(":", 1)[0]
    time.sleep(0.5)
    p.send_signal(signal.SIGINT)
    rest = p.stderr.read()
    assert p.wait(timeout=60) == 130
    assert f"{jid} keeps running" in rest and f"lightnet cancel {jid}" in rest, rest
    with coord.client() as http:
        assert http.get(f"/v1/jobs/{jid}").json()["state"] != "cancelled"
        http.delete(f"/v1/jobs/{jid}")
        assert wait_job(http, jid)["state"] == "cancelled"
