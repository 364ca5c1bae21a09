"""lightnet/logs.py: text and JSON lines with the job, session, node and worker they are about."""

from __future__ import annotations

import io
import json
import logging
import threading

import pytest

from lightnet import logs
from lightnet.errors import LightnetError


@pytest.fixture
def out():
    """The root logger writing to a buffer; the handlers it had come back after."""
    root = logging.getLogger()
    saved, level = list(root.handlers), root.level
    buf = io.StringIO()
    yield buf
    for h in list(root.handlers):
        root.removeHandler(h)
    for h in saved:
        root.addHandler(h)
    root.setLevel(level)
    logs._process.clear()
    logs._installed.update(format=None, handler=None, service="")


def lines(buf: io.StringIO) -> list[dict]:
    return [json.loads(ln) for ln in buf.getvalue().splitlines()]


def test_json_lines_carry_the_bound_fields_and_only_those(out):
    logs.install("json", "INFO", service="lightop", stream=out, worker="w-1")
    log = logging.getLogger("lightnet.test")
    log.info("plain %d", 1)
    with logs.bind(job="j-0123456789abcdef", session=None):
        log.warning("in a job")
        with logs.bind(node="pt"):
            log.info("in a node")
        log.info("out of the node", extra={"session": "s-1"})
    log.debug("not at INFO")
    a, b, c, d = lines(out)
    assert a["msg"] == "plain 1" and a["level"] == "INFO" and a["logger"] == "lightnet.test"
    assert a["service"] == "lightop" and a["worker"] == "w-1" and "job" not in a and "session" not in a
    assert a["ts"].endswith("Z") and len(a["ts"]) == len("2026-01-01T00:00:00.000Z")
    assert b["job"] == "j-0123456789abcdef" and b["level"] == "WARNING" and "node" not in b
    assert c["node"] == "pt" and c["job"] == "j-0123456789abcdef"
    assert "node" not in d and d["session"] == "s-1"


def test_an_exception_is_in_the_line_and_a_strange_argument_still_logs(out):
    logs.install("json", "INFO", stream=out)
    log = logging.getLogger("lightnet.test")
    try:
        raise ValueError("boom")
    except ValueError:
        log.exception("it failed")
    log.info("odd %s", object())
    a, b = lines(out)
    assert "ValueError: boom" in a["exc"] and a["level"] == "ERROR"
    assert b["msg"].startswith("odd <object object")


def test_fields_do_not_leak_between_threads(out):
    logs.install("json", "INFO", stream=out)
    log = logging.getLogger("lightnet.test")
    done = threading.Event()

    def other():
        log.info("other thread")
        done.set()
    with logs.bind(job="j-aaaaaaaaaaaaaaaa"):
        t = threading.Thread(target=other)
        t.start()
        t.join()
    assert done.is_set()
    (line,) = lines(out)
    assert "job" not in line


def test_text_lines_end_with_the_known_fields(out):
    logs.install("text", "INFO", service="coordinator", stream=out)
    log = logging.getLogger("lightnet.test")
    log.info("no fields")
    with logs.bind(job="j-1", worker="c-1"):
        log.info("with fields")
    a, b = out.getvalue().splitlines()
    assert a.endswith(" coordinator INFO no fields")
    assert b.endswith(" coordinator INFO with fields [job=j-1 worker=c-1]")


def test_announce_is_a_json_line_at_any_level_and_plain_text_otherwise(out, capsys):
    logs.install("json", "ERROR", stream=out)
    logs.announce("lightnet serve lightop: w-1 on redis://x")
    (line,) = lines(out)
    assert line["msg"] == "lightnet serve lightop: w-1 on redis://x" and line["level"] == "INFO"
    logs.install("text", "ERROR", stream=out)
    logs.announce("as it was")
    assert capsys.readouterr().err == "as it was\n"


def test_install_replaces_the_handlers_and_bad_values_name_the_field(out):
    logging.getLogger().addHandler(logging.StreamHandler(io.StringIO()))
    h = logs.install("json", "warning", stream=out)
    assert logging.getLogger().handlers == [h] and logging.getLogger().level == logging.WARNING
    with pytest.raises(LightnetError, match="log format: expected one of text, json, got 'yaml'"):
        logs.install("yaml")
    with pytest.raises(LightnetError, match="log level"):
        logs.install("json", "LOUD", stream=out)
    assert logs.check_format(" JSON ") == "json"


def test_a_bad_log_format_in_the_environment_names_the_variable():
    import os
    import subprocess
    import sys
    p = subprocess.run([sys.executable, "-m", "lightnet.cli", "serve", "lightop", "--redis", "redis://127.0.0.1:1/0"],
                       env={**os.environ, "LIGHTNET_LOG_FORMAT": "yaml"}, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().splitlines()[-1] == "lightnet: error: LIGHTNET_LOG_FORMAT: expected text or json, got 'yaml'"
