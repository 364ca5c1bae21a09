"""The command line's one progress display (``lightnet render``, ``submit``, ``job wait``).

On a terminal a bar rewritten in place (``\\r``); anywhere else (a log file, CI, a pipe) plain
lines, one per tenth of the work, so a log holds no carriage returns. The ETA is measured from the
first finished tile on: a cold start's kernel compilation (seconds, once per installation) would
otherwise inflate every estimate of the run. ``setup(node, stage, done, total)`` shows the progress
inside a node's lighting setup (photons shot, the irradiance cache's rounds), on the same line. Notes (``compiling kernels, first run only``, a
setup step, a cluster notice) are lines of their own, each said once.
"""

from __future__ import annotations

import io
import sys
import time

# No progress library (issue 24, item 8, measured): rich.progress takes ~53 ms to import and is no
# dependency of lightnet (only of schemathesis, a test tool); tqdm is not installed. This module
# imports in a few ms (it skips `typing`: the annotations are strings).


def count(n: int) -> str:
    """A count for a progress line: 1,234, 12.3k, 1.2M."""
    n = int(n)
    if n >= 1_000_000:
        return f"{n / 1e6:.1f}M"
    if n >= 10_000:
        return f"{n / 1e3:.1f}k"
    return f"{n:,}"


class Progress:
    """``Progress(sys.stderr)``; ``tiles(done, total, extra)`` as tiles finish, ``note(text)`` for
    a line of its own, ``close()`` at the end."""

    def __init__(self, stream: io.TextIOBase | None = None, unit: str = "tiles", plain: bool | None = None,
                 interval: float = 0.25, width: int = 30):
        self.stream = stream if stream is not None else sys.stderr
        self.unit, self.interval, self.width = unit, interval, width
        isatty = getattr(self.stream, "isatty", None)
        self.plain = (not (isatty and isatty())) if plain is None else plain
        self.t0 = time.monotonic()
        self._first: tuple[float, int] | None = None   # (elapsed, done) at the first finished tile
        self._last_draw = -1.0
        self._last_tenth = -1
        self._open_line = False                         # a bar is on the line, without its newline
        self._said: set[str] = set()
        self._setup_tenth: dict[tuple[str, str], int] = {}   # (node, stage) -> the tenth last said (plain)
        self._last_setup_draw = -1.0
        self._setup_open = False                        # the line holds a setup line, not the bar

    def elapsed(self) -> float:
        return time.monotonic() - self.t0

    def eta(self, done: int, total: int) -> float | None:
        """Seconds left at the rate since the first finished tile; None before two have."""
        el = self.elapsed()
        if total and done >= total:
            return 0.0
        if self._first is None or done <= self._first[1]:
            return None
        t1, d1 = self._first
        return (el - t1) / (done - d1) * (total - done)

    def tiles(self, done: int, total: int, extra: str = "") -> None:
        """``done`` of ``total`` finished; ``extra``: a rate or the like, shown after the counts."""
        el = self.elapsed()
        if done > 0 and self._first is None:
            self._first = (el, done)
        eta = self.eta(done, total)
        eta_s = f"ETA {eta:6.1f}s" if eta is not None else "ETA    ...."
        counts = f"{done}/{total} {self.unit}" + (f"  {extra}" if extra else "")
        if self.plain:
            tenth = 10 * done // total if total else 10
            if tenth == self._last_tenth:
                return
            self._last_tenth = tenth
            self._write(f"{100 * done // max(total, 1):3d}% {counts}  {el:.1f}s  {eta_s.replace('  ', ' ')}\n")
            return
        if done != total and el - self._last_draw < self.interval:
            return
        self._last_draw = el
        if self._setup_open:   # the setup line stays as it was last drawn; the bar takes a new line
            self._end_line()
            self._setup_open = False
        filled = self.width * done // total if total else self.width
        bar = "#" * filled + "-" * (self.width - filled)
        self._write(f"\r[{bar}] {counts}  {el:6.1f}s  {eta_s} ")
        self._open_line = True
        if done == total:
            self._end_line()

    def setup(self, node: str, stage: str, done: int, total: int) -> None:
        """Progress inside a node's lighting setup (``done`` of ``total`` units of ``stage``):
        "lighting setup: global photons 1.2M/2M (node gi)". On a terminal one line rewritten in
        place (the tile bar takes it over); elsewhere a plain line per tenth of each stage."""
        el = self.elapsed()
        counts = f"{count(done)}/{count(total)}" if total > 1 else ("done" if done >= total else "...")
        text = f"lighting setup: {stage} {counts} (node {node})"
        if self.plain:
            key = (node, stage)
            tenth = 10 * done // total if total > 0 else 10
            if self._setup_tenth.get(key) == tenth:
                return
            self._setup_tenth[key] = tenth
            self._end_line()
            self._write(f"lightnet: {text}  {el:.1f}s\n")
            return
        if done < total and el - self._last_setup_draw < self.interval:
            return
        self._last_setup_draw = el
        self._write(f"\r{text}  {el:6.1f}s\033[K")
        self._open_line = self._setup_open = True

    def note(self, text: str, once: bool = True) -> None:
        """``text`` on a line of its own (after a bar, if one is drawn); with ``once``, said once."""
        if once and text in self._said:
            return
        self._said.add(text)
        self._end_line()
        self._write(f"lightnet: {text}\n")

    def close(self) -> None:
        self._end_line()

    def _end_line(self) -> None:
        if self._open_line:
            self._write("\n")
            self._open_line = False

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (BrokenPipeError, ValueError):  # the reader went away: progress is not worth failing for
            pass
