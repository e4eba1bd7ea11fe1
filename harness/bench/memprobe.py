"""Run a program's module as ``python -m`` does, sampling the process's memory from a thread.

    python -m harness.bench.memprobe OUT PERIOD MODULE [ARG ...]

Every PERIOD seconds of wall time a line goes to the file OUT: the monotonic clock (s; the clock
every process on the machine reads alike, so a sample can be put next to another process's
timeline), ``sys.getallocatedblocks()`` and the resident set size (MB).

Why the blocks: a Python leak is objects kept alive, and each object is a block of the interpreter's
small-object allocator, counted exactly.  The RSS misses such a leak for minutes: the new objects
first fill the free space inside memory the process already touched (the onboard frees tens of MB
of compiler arenas at start-up), so a float kept every step, 32 B per step, moved the onboard's
RSS by 0.6 MB in 90 s where it adds 90 000 blocks.  The sampling thread takes the interpreter lock
for a few microseconds once per PERIOD.
"""

from __future__ import annotations

import os
import runpy
import sys
import threading
import time


def _rss_mb() -> float:
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (OSError, ValueError, IndexError):
        return float("nan")


def _sample(path: str, period: float) -> None:
    with open(path, "a", buffering=1) as out:
        while True:
            out.write(f"{time.monotonic():.3f} {sys.getallocatedblocks()} {_rss_mb():.3f}\n")
            time.sleep(period)


def read_samples(path: str) -> list[tuple[float, int, float]]:
    """The (monotonic s, allocated blocks, RSS MB) lines of a probe's file; a torn last line is left out."""
    rows = []
    try:
        with open(path) as f:
            for line in f:
                parts = line.split()
                if len(parts) == 3:
                    try:
                        rows.append((float(parts[0]), int(parts[1]), float(parts[2])))
                    except ValueError:
                        pass
    except OSError:
        pass
    return rows


def command(path: str, period: float, module: str, args) -> list[str]:
    """The command line that runs ``python -m module args`` under the probe."""
    return [sys.executable, "-m", "harness.bench.memprobe", path, repr(float(period)), module, *args]


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) < 3:
        print("usage: python -m harness.bench.memprobe OUT PERIOD MODULE [ARG ...]", file=sys.stderr)
        raise SystemExit(2)
    path, period, module, *args = argv
    threading.Thread(target=_sample, args=(path, float(period)), name="memprobe", daemon=True).start()
    sys.argv = [module, *args]
    runpy.run_module(module, run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    main()
