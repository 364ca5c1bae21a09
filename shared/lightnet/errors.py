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
