"""Numbers read off a run's telemetry for the summary table (pure: lists in, numbers out).

The scenario JSON already carries the headline figures (final error, time to 5 %, tracking
RMS); these are the ones the thesis's text quotes that the JSON does not: convergence measured
from when an axis is first excited, drift once excitation has stopped, the mass estimate's
settling time from when it starts to learn.
"""

from __future__ import annotations

import math

from harness.scenarios.definitions import time_to_within

EXCITED = 0.05   # rad/s: an axis counts as excited while |w_des| exceeds this


def excitation_onsets(times, rate_des, threshold: float = EXCITED):
    """Per axis, the first time |w_des| exceeds ``threshold`` (None if never)."""
    out = []
    for axis in range(3):
        out.append(next((t for t, row in zip(times, rate_des) if abs(row[axis]) > threshold), None))
    return out


def excitation_end(times, rate_des, threshold: float = EXCITED):
    """The last time any axis was excited (None if never)."""
    last = None
    for t, row in zip(times, rate_des):
        if max(abs(x) for x in row[:3]) > threshold:
            last = t
    return last


def convergence_after_onset(time_to_5pct, onsets):
    """Seconds from each axis's first excitation until its estimate stays within 5 % (None if never)."""
    out = []
    for t5, t0 in zip(time_to_5pct, onsets):
        out.append(None if t5 is None or t0 is None else max(0.0, t5 - t0))
    return out


def drift_pct(times, history, truth, after: float | None, n: int = 3):
    """Range (max - min) of each estimate after ``after``, in % of its truth; None if the tail is empty."""
    if after is None:
        return [None] * n
    tail = [h for t, h in zip(times, history) if t > after]
    if len(tail) < 2:
        return [None] * n
    return [100.0 * (max(h[i] for h in tail) - min(h[i] for h in tail)) / abs(truth[i]) for i in range(n)]


def departure_time(times, values, tolerance: float = 1e-12):
    """First time a series leaves its first value (the adaptation switching on); None if it never does."""
    if not values:
        return None
    first = values[0]
    for t, v in zip(times, values):
        if any(abs(a - b) > tolerance * max(1.0, abs(b)) for a, b in zip(_seq(v), _seq(first))):
            return t
    return None


def learning_start(mass_t, mass_rows, learning_bit: int = 1):
    """When the mass estimator starts learning: the LEARNING flag, else the estimate first moving."""
    for t, row in zip(mass_t, mass_rows):
        if int(row[2]) & learning_bit:
            return t
    return departure_time(mass_t, [row[0] for row in mass_rows])


def settle_time(times, values, target, pct, start=None):
    """Seconds after ``start`` (default the first sample) until ``values`` stays within pct % of target."""
    if not times:
        return None
    entered = time_to_within(times, values, target, pct)
    if entered is None:
        return None
    origin = times[0] if start is None else start
    return max(0.0, entered - origin)


def sample_period(times):
    """The median spacing of a time series (None for fewer than two samples)."""
    if len(times) < 2:
        return None
    gaps = sorted(b - a for a, b in zip(times, times[1:]))
    return gaps[len(gaps) // 2]


def first_exceeding(times, rows, limit):
    """First time any component of ``rows`` exceeds ``limit`` in magnitude (or is not finite)."""
    for t, row in zip(times, rows):
        if any((not math.isfinite(x)) or abs(x) > limit for x in row):
            return t
    return None


def _seq(v):
    return v if isinstance(v, (list, tuple)) else (v,)
