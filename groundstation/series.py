"""A ring buffer of timestamped samples: the series the ground station plots (no UI)."""
from __future__ import annotations

from collections import deque

__all__ = ["Series"]


class Series:
    """A ring buffer of samples ``(t, v0, v1, ...)`` with a fixed number of values."""

    def __init__(self, width: int, maxlen: int = 3000) -> None:
        self.width = width
        self.data: deque[tuple[float, ...]] = deque(maxlen=maxlen)

    def append(self, t: float, *values: float) -> None:
        self.data.append((t, *values))

    def __len__(self) -> int:
        return len(self.data)

    @property
    def last(self) -> tuple[float, ...] | None:
        return self.data[-1] if self.data else None

    def since(self, t0: float) -> list[tuple[float, ...]]:
        """Samples with ``t >= t0`` (newest last)."""
        out = []
        for sample in reversed(self.data):
            if sample[0] < t0:
                break
            out.append(sample)
        out.reverse()
        return out

    def columns(self, window: float | None = None, max_points: int | None = None) -> list[list[float]]:
        """``[ts, v0s, v1s, ...]`` of the last ``window`` s, thinned to at most ``max_points``."""
        rows = list(self.data) if window is None or not self.data else self.since(self.data[-1][0] - window)
        if max_points and len(rows) > max_points:
            step = len(rows) / max_points
            rows = [rows[int(i * step)] for i in range(max_points - 1)] + [rows[-1]]
        if not rows:
            return [[] for _ in range(self.width + 1)]
        return [list(col) for col in zip(*rows)]
