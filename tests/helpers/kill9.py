"""kill -9 of a worker while it holds work, for the failure tests: one harness, so each test says
only whom it kills and how it knows the victim holds pending entries.

    killer = KillWhileHolding(victim, holding=lambda: pending(...) > 0, freeze=[survivor])
    try:
        res = render(progress=killer.progress)     # starts the killer once a quarter of the tiles is done
    finally:
        killer.finish()                            # stops it, thaws everyone, raises its error if any
    assert killer.killed and victim.wait(5) == -9
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
from typing import Callable


class KillWhileHolding:
    """SIGKILLs ``victim`` at a moment it holds work: it is frozen (SIGSTOP) before each look, so it
    cannot acknowledge what it holds between the look and the kill (killed holding nothing, it
    would lose nothing by construction and the takeover would go untested). ``freeze``: processes
    kept frozen meanwhile, so the frame cannot go on without the victim taking work."""

    def __init__(self, victim: subprocess.Popen, holding: Callable[[], bool],
                 freeze: list[subprocess.Popen] = (), after: float = 0.25):
        self.victim, self.holding, self.freeze, self.after = victim, holding, list(freeze), after
        self.killed = False
        self._errors: list[BaseException] = []
        self._over = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._start_once = threading.Lock()

    def progress(self, res, done: int, total: int) -> None:
        """A render_frame progress callback: starts the killer once ``after`` of the tiles are done."""
        with self._start_once:
            if done >= total * self.after and self._thread.ident is None:
                self._thread.start()

    def finish(self) -> None:
        """The frame is over: stop the killer and raise what went wrong in it (a daemon thread's
        error would go unseen)."""
        self._over.set()
        if self._thread.ident is not None:
            self._thread.join(10)
        if self._errors:
            raise self._errors[0]

    def _run(self) -> None:
        for p in self.freeze:
            os.kill(p.pid, signal.SIGSTOP)
        try:
            while not self._over.is_set():
                os.kill(self.victim.pid, signal.SIGSTOP)
                if self.holding():
                    self.victim.kill()      # SIGKILL: no cleanup, its bundles stay pending
                    self.killed = True
                    return
                os.kill(self.victim.pid, signal.SIGCONT)
                self._over.wait(0.002)
        except BaseException as exc:
            self._errors.append(exc)
        finally:
            if not self.killed:              # never leave a worker frozen, whatever went wrong
                os.kill(self.victim.pid, signal.SIGCONT)
            for p in self.freeze:
                os.kill(p.pid, signal.SIGCONT)
