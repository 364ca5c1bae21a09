"""Every bad-input case of tests/helpers/hostile_cases.py as a real `lightnet render` process: exit status,
traceback or not, wall time and peak memory (max RSS of the child, from wait4).

    .venv/bin/python bench/hostile_inputs.py            # all cases
    .venv/bin/python bench/hostile_inputs.py -k bomb    # cases whose name contains "bomb"

Targets (issue 8): exit 2 with `lightnet: error:`, no traceback, under 2 s and under 500 MB each.
The baseline line is a bare `python -c "import lightnet.cli"` startup, which every case pays.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import tests_on_path  # noqa: F401  (tests/ on sys.path: the test helpers)
from helpers.hostile_cases import make_cases


def run(argv: list[str], env: dict[str, str]) -> tuple[int, str, float, float, float]:
    """(exit status, stderr, wall seconds, CPU seconds, peak RSS in MB) of one child process.

    CPU time (user + system) is the figure to compare on a shared machine: wall time there
    mostly measures the neighbours."""
    t = time.perf_counter()
    p = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env={**os.environ, **env})
    err = p.stderr.read().decode(errors="replace")
    _, status, usage = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    return p.returncode, err, time.perf_counter() - t, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-k", default="", help="only cases whose name contains this")
    a = ap.parse_args()
    exe = [sys.executable, "-m", "lightnet.cli", "render", "-q"]
    _, _, base_s, base_cpu, base_mb = run([sys.executable, "-c", "import lightnet.cli, lightnet.scene, lightnet.network"],
                                          {})
    print(f"baseline (interpreter + imports): {base_s:.2f} s wall, {base_cpu:.2f} s CPU, {base_mb:.0f} MB")
    print(f"{'case':50s} {'exit':>4s} {'trace':>5s} {'named':>5s} {'wall s':>6s} {'CPU s':>6s} {'MB':>6s}  message")
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for c in make_cases(Path(d)):
            if a.k not in c.name:
                continue
            rc, err, s, cpu, mb = run(exe + c.args, c.env)
            tb = "Traceback" in err
            named = c.expect in err
            msg = next((ln for ln in err.splitlines() if "error:" in ln), err.strip().splitlines()[-1:] or [""])
            msg = msg if isinstance(msg, str) else msg[0]
            rows.append((c.name, rc, tb, named, s, mb, cpu))
            print(f"{c.name[:50]:50s} {rc:4d} {'YES' if tb else 'no':>5s} {'yes' if named else 'NO':>5s} "
                  f"{s:6.2f} {cpu:6.2f} {mb:6.0f}  {msg[:90]}", flush=True)
    n = len(rows)
    good = sum(1 for r in rows if r[1] == 2 and not r[2] and r[3])
    fast = sum(1 for r in rows if r[4] < 2.0)
    fast_cpu = sum(1 for r in rows if r[6] < 2.0)
    small = sum(1 for r in rows if r[5] < 500)
    print(f"\n{n} cases: {good} exit 2 naming the field/file without a traceback; {fast} under 2 s wall, "
          f"{fast_cpu} under 2 s CPU; {small} under 500 MB; slowest {max(r[4] for r in rows):.2f} s wall, "
          f"{max(r[6] for r in rows):.2f} s CPU; largest {max(r[5] for r in rows):.0f} MB")
    return 0 if good == n else 1


if __name__ == "__main__":
    sys.exit(main())
