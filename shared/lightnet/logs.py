"""How every lightnet process logs: ``text`` (one readable line) or ``json`` (one JSON object a line,
for a log collector), with the job, session, node and worker a line is about when known.

The fields come from a context (``bind``): a coordinator's driver thread binds the job it drives,
a worker binds its id once for the whole process (``install(..., worker=...)``), and a log call may
name them itself (``log.info("...", extra={"job": jid})``). Only the standard library is used: the
workers, the coordinator and embedded renders all import this (no web stack here).

JSON lines carry ``ts`` (ISO 8601, UTC, milliseconds), ``level``, ``logger``, ``msg``, then
``service`` and whichever of ``job``, ``session``, ``node``, ``worker`` are known, and ``exc`` (the
traceback) for an exception. docs/deploy.md (Logs) describes them.
"""

from __future__ import annotations

import contextvars
import json
import logging
import sys
import time
from contextlib import contextmanager
from typing import IO, Iterator

FORMATS = ("text", "json")
FIELDS = ("job", "session", "node", "worker")   # the context fields, in the order lines show them

# The fields bound in this thread or task (contextvars: a new thread starts with none, an asyncio
# task inherits its creator's) and those of the whole process (a worker's id), below them.
_context: contextvars.ContextVar[dict[str, str]] = contextvars.ContextVar("lightnet_log_context", default={})
_process: dict[str, str] = {}
_installed: dict[str, object] = {"format": None, "handler": None, "service": ""}


def context() -> dict[str, str]:
    """The fields known here: the process's, then this thread's or task's (``bind``) over them."""
    return {**_process, **_context.get()}


@contextmanager
def bind(**fields: str | None) -> Iterator[None]:
    """Within the block, log lines of this thread (or task) carry ``fields`` (None: leave it out)."""
    token = _context.set({**_context.get(), **{k: str(v) for k, v in fields.items() if v is not None}})
    try:
        yield
    finally:
        _context.reset(token)


def set_fields(**fields: str | None) -> None:
    """Add ``fields`` to this thread's (or task's) context until it ends, or until an enclosing
    ``bind`` block ends (a session id learnt part-way through a job)."""
    _context.set({**_context.get(), **{k: str(v) for k, v in fields.items() if v is not None}})


def set_process_fields(**fields: str | None) -> None:
    """Fields every line of this process carries (a worker's id)."""
    _process.update({k: str(v) for k, v in fields.items() if v is not None})


def _fields(record: logging.LogRecord) -> dict[str, str]:
    out = context()
    for k in FIELDS:   # extra={"job": ...} on the call wins over the context
        v = getattr(record, k, None)
        if v is not None:
            out[k] = str(v)
    return {k: out[k] for k in FIELDS if out.get(k)}


class JsonFormatter(logging.Formatter):
    """One JSON object a line: ts, level, logger, msg, service, the known context fields, exc."""

    def __init__(self, service: str = ""):
        super().__init__()
        self.service = service

    def format(self, record: logging.LogRecord) -> str:
        doc = {"ts": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created)) + f".{int(record.msecs):03d}Z",
               "level": record.levelname, "logger": record.name, "msg": record.getMessage()}
        if self.service:
            doc["service"] = self.service
        doc.update(_fields(record))
        if record.exc_info:
            doc["exc"] = self.formatException(record.exc_info)
        elif record.exc_text:
            doc["exc"] = record.exc_text
        # default=str: a message argument of any type still gives a line, never a logging error
        return json.dumps(doc, default=str, ensure_ascii=False)


class TextFormatter(logging.Formatter):
    """``2026-01-01 12:00:00,123 coordinator INFO message [job=j-... node=pt]``: the line lightnet
    always wrote, with the known context fields at the end."""

    def __init__(self, service: str = ""):
        super().__init__(f"%(asctime)s {service + ' ' if service else ''}%(levelname)s %(message)s")

    def format(self, record: logging.LogRecord) -> str:
        line = super().format(record)
        f = _fields(record)
        if not f:
            return line
        tail = " ".join(f"{k}={v}" for k, v in f.items())
        head, nl, rest = line.partition("\n")   # a traceback stays below the line
        return f"{head} [{tail}]{nl}{rest}"


def check_format(fmt: str) -> str:
    """``fmt`` if it is a log format, else a LightnetError naming the choices."""
    from .errors import LightnetError
    f = (fmt or "").strip().lower()
    if f not in FORMATS:
        raise LightnetError(f"log format: expected one of {', '.join(FORMATS)}, got {str(fmt)[:40]!r}")
    return f


def install(fmt: str = "text", level: str | int = "WARNING", service: str = "", stream: IO[str] | None = None,
            **process_fields: str | None) -> logging.Handler:
    """Make the root logger write ``fmt`` lines (text or json) at ``level`` to ``stream`` (stderr),
    replacing the handlers it had; every other logger (uvicorn's, asyncio's) propagates to it.
    ``process_fields``: fields every line carries (``worker=...``). Returns the handler."""
    fmt = check_format(fmt)
    if isinstance(level, str):
        level = level.upper()
        if not isinstance(logging.getLevelName(level), int):
            from .errors import LightnetError
            raise LightnetError(f"log level: expected DEBUG, INFO, WARNING, ERROR or CRITICAL, got {level[:40]!r}")
    handler = logging.StreamHandler(stream if stream is not None else sys.stderr)
    handler.setFormatter(JsonFormatter(service) if fmt == "json" else TextFormatter(service))
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    root.addHandler(handler)
    root.setLevel(level)
    set_process_fields(**process_fields)
    _installed.update(format=fmt, handler=handler, service=service)
    return handler


def announce(message: str, level: int = logging.INFO, logger: str = "lightnet") -> None:
    """A line a service always writes to stderr, whatever its log level (where it listens, a
    warning at start): as it is in text format, as a JSON line in json format (so that every line
    of a json-logging process parses)."""
    handler = _installed["handler"]
    if _installed["format"] == "json" and isinstance(handler, logging.Handler):
        rec = logging.LogRecord(logger, level, __file__, 0, message, None, None)
        handler.handle(rec)
        return
    print(message, file=sys.stderr, flush=True)


def log_format() -> str | None:
    """The format ``install`` set up in this process (text or json), None before it ran."""
    return _installed["format"]  # type: ignore[return-value]
