"""What every reader shares: the refusals (with their exit codes) and resampling onto one time base."""

from __future__ import annotations

import numpy as np

__all__ = ["LogError", "MissingData", "NotMultirotor", "UnreadableLog", "hold", "interp_columns",
           "median_rate", "place_sparse", "px4_geometry"]


class LogError(Exception):
    """A log that cannot be identified from; ``exit_code`` is what arc-identify returns."""
    exit_code = 2


class UnreadableLog(LogError):
    """Missing, empty, truncated before its data, or not the format it claims."""
    exit_code = 2


class MissingData(LogError):
    """Readable, but without the gyro or the rate controller's command."""
    exit_code = 3


class NotMultirotor(LogError):
    """A fixed-wing, rover or other vehicle: the rate model here is a multirotor's."""
    exit_code = 4


def median_rate(t_s: np.ndarray) -> float:
    """Median sample rate, Hz (0 for fewer than two distinct times)."""
    if len(t_s) < 2:
        return 0.0
    dt = np.diff(t_s)
    dt = dt[dt > 0.0]
    return float(1.0 / np.median(dt)) if len(dt) else 0.0


def interp_columns(t_src: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Linear interpolation of each column of ``values`` (rows at t_src) at times t; NaN outside."""
    values = np.asarray(values, dtype=float)
    one = values.ndim == 1
    cols = values[:, None] if one else values
    out = np.full((len(t), cols.shape[1]), np.nan)
    if len(t_src) >= 2:
        inside = (t >= t_src[0]) & (t <= t_src[-1])
        for j in range(cols.shape[1]):
            out[inside, j] = np.interp(t[inside], t_src, cols[:, j])
    return out[:, 0] if one else out


def hold(t_src: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Sample and hold: at each t the latest row of ``values`` at or before it; NaN before the first."""
    values = np.asarray(values, dtype=float)
    idx = np.searchsorted(t_src, t, side="right") - 1
    out = values[np.clip(idx, 0, max(len(values) - 1, 0))] if len(values) else np.full(
        (len(t),) + values.shape[1:], np.nan)
    out = np.array(out, dtype=float)
    out[idx < 0] = np.nan
    return out


def place_sparse(t_src: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Each source row placed at the first base time at or after it, NaN elsewhere (ESC samples:
    kept as the samples they are, not interpolated)."""
    values = np.asarray(values, dtype=float)
    out = np.full((len(t),) + values.shape[1:], np.nan)
    idx = np.searchsorted(t, t_src, side="left")
    ok = idx < len(t)
    out[idx[ok]] = values[ok]
    return out


def px4_geometry(params: dict) -> list[tuple[float, float, float, float]] | None:
    """(x, y, z, spin sign) per rotor from CA_ROTOR*_PX/PY/PZ/KM, in actuator order (FRD)."""
    n = int(params.get("CA_ROTOR_COUNT", 0))
    if n <= 0:
        return None
    out = []
    for i in range(n):
        try:
            km = params[f"CA_ROTOR{i}_KM"]
            out.append((params[f"CA_ROTOR{i}_PX"], params[f"CA_ROTOR{i}_PY"], params.get(f"CA_ROTOR{i}_PZ", 0.0),
                        1.0 if km > 0 else -1.0))
        except KeyError:
            return None
    return out
