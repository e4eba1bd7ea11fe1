"""The airborne segments of a log: the land detector's (or the arming state's) verdict, trimmed
to where the specific force follows the thrust.

Why trim. A land detector says "airborne" from the moment it expects a take-off (PX4: the
spool-up) to a while after touch-down; on the ground the accelerometer reads g whatever the
thrust, so those samples teach a hover thrust that is too low (on PX4's SITL log: 0.458 against
its own 0.490). The test that needs no altitude: with a thrust linear in the command
(f_z = g u / u_hover) a command below (1 - ``margin``) u_hover in the air makes the vehicle sink
(|f_z| below g by more than margin g); a sample with such a command and |f_z| within
``margin`` g / 2 of g is held up by the ground. u_hover is taken from the samples that pass,
and the test repeated (three rounds converge on the logs tried).

Below (1 - ``margin``) u_hover the test is sure; between that and the hover the spool-up still
sits on the ground for a while (a 0.65 kg quad: 0.3 s from 0.85 to 1.0 u_hover), holding the
body still while the rate loop commands torques the ground answers. There a sample whose
specific force exceeds the thrust's by more than ``support`` (f_z / g - u / u_hover, f_z averaged
over ``smooth_s``) is held up as well: in the air the two agree within the accelerometer's noise.
The segment's ends are cut back to the first and last run of ``smooth_s`` that passes, and
``edge_s`` more (ground effect, the land detector's hysteresis). Pure functions over arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Segment", "airborne_segments", "refine_airborne"]

G = 9.80665


@dataclass(frozen=True)
class Segment:
    start: int          # first sample index
    stop: int           # one past the last
    t_start_s: float
    t_stop_s: float

    @property
    def duration_s(self) -> float:
        return self.t_stop_s - self.t_start_s


def airborne_segments(t_s: np.ndarray, airborne: np.ndarray, min_s: float = 0.5) -> list[Segment]:
    """Contiguous runs of ``airborne`` lasting at least ``min_s``."""
    a = np.asarray(airborne, dtype=bool)
    if not a.any():
        return []
    edges = np.diff(np.concatenate(([0], a.astype(np.int8), [0])))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    out = []
    for s, e in zip(starts, stops):
        seg = Segment(int(s), int(e), float(t_s[s]), float(t_s[e - 1]))
        if seg.duration_s >= min_s:
            out.append(seg)
    return out


def refine_airborne(t_s: np.ndarray, thrust: np.ndarray, accel: np.ndarray, airborne: np.ndarray,
                    margin: float = 0.15, edge_s: float = 0.3, min_thrust: float = 0.05,
                    support: float = 0.03, smooth_s: float = 0.1) -> np.ndarray:
    """``airborne`` with the ground-contact samples at each segment's ends removed (module doc).
    Without a usable thrust or accelerometer the flags are returned as they are."""
    a = np.asarray(airborne, dtype=bool) & np.isfinite(thrust) & (np.nan_to_num(thrust) > min_thrust)
    fz = -accel[:, 2]
    if not np.isfinite(fz[a]).any() or a.sum() < 10:
        return a
    level = np.isfinite(fz) & (np.abs(fz - G) < margin * G / 2.0)
    hover = float(np.median(thrust[a & level])) if (a & level).any() else float(np.median(thrust[a]))
    ground = np.zeros(len(a), dtype=bool)
    for _ in range(3):
        ground = level & (thrust < (1.0 - margin) * hover)
        ok = a & ~ground & level
        if not ok.any():
            break
        hover = float(np.median(thrust[ok]))
    dt = float(np.median(np.diff(t_s))) if len(t_s) > 1 else 0.0
    width = max(1, int(round(smooth_s / dt))) if dt > 0.0 else 1
    fz_mean = _moving_mean(np.nan_to_num(fz, nan=G), width)
    held = level & (thrust < hover) & (fz_mean / G - thrust / hover > support)
    ground = ground | held
    out = np.zeros(len(a), dtype=bool)
    for seg in airborne_segments(t_s, a, min_s=0.0):
        idx = np.arange(seg.start, seg.stop)
        flying = _runs_of(~ground[idx], width)
        if not flying.any():
            continue
        flying = idx[flying]
        t0, t1 = t_s[flying[0]] + edge_s, t_s[flying[-1]] - edge_s
        if t1 <= t0:
            continue
        out[idx[(t_s[idx] >= t0) & (t_s[idx] <= t1)]] = True
    return out


def _moving_mean(x: np.ndarray, width: int) -> np.ndarray:
    """Centred running mean over ``width`` samples (shorter at the ends)."""
    if width <= 1 or len(x) < 2:
        return x
    c = np.concatenate(([0.0], np.cumsum(x)))
    lo = np.clip(np.arange(len(x)) - width // 2, 0, len(x))
    hi = np.clip(lo + width, 0, len(x))
    return (c[hi] - c[lo]) / np.maximum(hi - lo, 1)


def _runs_of(flags: np.ndarray, width: int) -> np.ndarray:
    """``flags`` kept only where they belong to a run of at least ``width`` samples."""
    f = np.asarray(flags, dtype=bool)
    if width <= 1 or not f.any():
        return f
    edges = np.diff(np.concatenate(([0], f.astype(np.int8), [0])))
    out = np.zeros(len(f), dtype=bool)
    for s, e in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
        if e - s >= width:
            out[s:e] = True
    return out
