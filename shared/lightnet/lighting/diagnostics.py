"""Warnings an op raises about input it does not handle well (an empty photon map, a search radius
that is too small or too wide for the scene): one line each, once per setup, on the
``lightnet.lighting`` logger (stderr, when nothing else is configured) and kept on the op, so the
renderer can put them in the render's stats."""

from __future__ import annotations

import logging

log = logging.getLogger("lightnet.lighting")


class OpWarnings:
    """The warnings of one op since its last ``reset``; each code is said once."""

    def __init__(self, op_kind: str, name: str):
        self.prefix = f"lightnet: warning: {op_kind} {name!r}: "
        self._messages: dict[str, str] = {}

    def reset(self) -> None:
        self._messages = {}

    def warn(self, code: str, message: str) -> None:
        """Say ``message`` once (per ``code``) on the logger and keep it."""
        if code in self._messages:
            return
        line = self.prefix + message
        self._messages[code] = line
        log.warning(line)

    @property
    def messages(self) -> list[str]:
        return list(self._messages.values())


def op_warnings(op) -> list[str]:
    """The warnings an op (or a facade wrapping one: memo, thread split) holds; [] for ops without."""
    seen = set()
    while op is not None and id(op) not in seen:
        seen.add(id(op))
        w = getattr(op, "warnings", None)
        if isinstance(w, OpWarnings):
            return w.messages
        op = getattr(op, "inner", None)
    return []


def network_warnings(network) -> list[str]:
    """Every node's warnings, in node order (a network of proxies has none here: remote ops say
    theirs where they run)."""
    out: list[str] = []
    for op in getattr(network, "nodes", {}).values():
        out.extend(op_warnings(op))
    return out
