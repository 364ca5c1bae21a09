"""Errors every layer may raise; user-facing messages name the field and the problem."""

from __future__ import annotations


class LightnetError(Exception):
    """Base of the errors lightnet reports to users (never a traceback on the CLI)."""


class ValidationError(LightnetError):
    """One or more problems in a user document, each prefixed by its path (``shapes[3].to_world``)."""

    def __init__(self, problems: list[str], source: str | None = None):
        self.problems = list(problems)
        self.source = source
        head = f"{source}: " if source else ""
        if len(self.problems) == 1:
            msg = head + self.problems[0]
        else:
            msg = head + f"{len(self.problems)} problems:\n" + "\n".join("  " + p for p in self.problems)
        super().__init__(msg)


class ClusterError(LightnetError):
    """A distributed render cannot go on (Redis lost the session, no workers, a bundle failed)."""


class CodecError(LightnetError):
    """A message that cannot be decoded; the text names the offending field."""


class RequestError(ValidationError):
    """A job request refused for one of its fields.

    ``field`` is the request's field (``scene``, ``network``, ``spp``); ``problems`` are relative to
    it, as its loader reports them (``nodes.pm.op: unknown op``); ``message``, when given, is the
    whole message instead of the one ``ValidationError`` makes (``str()`` is it either way).
    """

    def __init__(self, field: str, problems: list[str], message: str | None = None):
        super().__init__(problems, field)
        self.field, self.message = field, message
        if message is not None:
            self.args = (message,)


class IntegrityError(LightnetError):
    """An unsigned or forged payload while a cluster key is set (or a key that is unusable)."""


class SessionEnded(ClusterError):
    """The session's record is gone: nothing of it may be written any more."""


class LimitError(LightnetError):
    """A request goes past a configured limit; ``too_large`` marks size limits (HTTP 413)."""

    def __init__(self, limit: str, field: str, message: str, too_large: bool = False):
        self.limit, self.field, self.too_large = limit, field, too_large
        super().__init__(message)


class ServerUnreachable(LightnetError):
    """The coordinator did not answer (connection refused, timeout, DNS): the CLI's exit code 4."""


class JobFailed(LightnetError):
    """A job the client waited for ended failed or cancelled: the CLI's exit code 3."""


class ApiError(LightnetError):
    """The server refused a request; the message is the server's, with every problem listed."""

    def __init__(self, status: int, body: dict | None, fallback: str):
        self.status, self.body = status, body or {}
        msg = self.body.get("message") or fallback
        probs = [p for p in self.body.get("problems", []) if isinstance(p, dict)]
        if len(probs) > 1 or (probs and probs[0].get("message") not in msg):
            msg += "".join(f"\n  {p.get('path') + ': ' if p.get('path') else ''}{p.get('message')}" for p in probs)
        super().__init__(f"HTTP {status}: {msg}")


# Internal signals between the parts of a cluster, never shown to a user as they are: deliberately
# not LightnetError subclasses, so a handler of user errors does not swallow them.

class PermanentError(Exception):
    """Input that no retry can fix (garbage, wrong network): dead-letter it at once."""


class BlobMissing(Exception):
    """A request names a blob that is no longer stored (its caller is gone or answered already)."""


class BadTileResult(Exception):
    """A tile result that cannot be used; ``index`` is the tile it claims to be, or None."""

    def __init__(self, reason: str, index: int | None = None):
        super().__init__(reason)
        self.index = index
