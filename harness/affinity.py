"""Putting the two lockstep processes on one CPU: the runners' helper, Linux only, no-op elsewhere.

In lockstep the simulator and the autopilot never run at the same time: each waits for the other's
frame.  A second core therefore buys nothing, while every hand-over between two cores is a
cross-CPU wake-up; on a 2-core KVM machine that was ~40 us per step (140 us per step unpinned,
100 us with both on one core, case3 at 1 kHz), more than the whole simulator step.
"""

from __future__ import annotations

import os
import time

__all__ = ["least_busy_cpu", "pin_processes"]


def _idle_ticks() -> dict:
    out = {}
    with open("/proc/stat") as f:
        for line in f:
            if line.startswith("cpu") and line[3].isdigit():
                parts = line.split()
                out[int(parts[0][3:])] = int(parts[4]) + int(parts[5])  # idle + iowait
    return out


def least_busy_cpu(interval: float = 0.2) -> int | None:
    """The CPU (within this process's affinity) that was idle longest over ``interval`` s; None if unknown."""
    try:
        allowed = os.sched_getaffinity(0)
        a = _idle_ticks()
        time.sleep(interval)
        b = _idle_ticks()
    except (OSError, AttributeError, ValueError, IndexError):
        return None
    candidates = [c for c in b if c in allowed and c in a]
    return max(candidates, key=lambda c: b[c] - a[c]) if candidates else None


def pin_processes(pids, cpu: int | None) -> bool:
    """Restrict every pid to ``cpu``; False (and nothing changed that can be) if not possible."""
    if cpu is None:
        return False
    try:
        for pid in pids:
            os.sched_setaffinity(pid, {cpu})
        return True
    except (OSError, AttributeError):
        return False
