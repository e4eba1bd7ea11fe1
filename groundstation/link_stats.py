"""Statistics of one MAVLink link as the ground station sees it: rates, packet loss, load (no UI)."""
from __future__ import annotations

from collections import deque

__all__ = ["LinkStats"]


class LinkStats:
    """Rates, packet loss (from sequence numbers) and load of one link.

    ``capacity_bps`` is the link's capacity in bytes per second (a serial link at B baud carries
    B / 10 bytes per second with 8N1 framing), or None when unknown (UDP, TCP).
    """

    def __init__(self, capacity_bps: float | None = None, *, rate_window: float = 2.0, loss_window: float = 10.0) -> None:
        self.capacity_bps = capacity_bps
        self.rate_window = rate_window
        self.loss_window = loss_window
        self.received = 0
        self.lost = 0
        self.bad = 0
        self.bytes = 0
        self.signed = 0
        self.first_t: float | None = None
        self.last_t: float | None = None
        self._frames: deque[tuple[float, int]] = deque()     # (t, bytes) in the rate window
        self._loss: deque[tuple[float, int, int]] = deque()  # (t, received, lost) in the loss window
        self._seq: dict[tuple[int, int], int] = {}

    def on_frame(self, now: float, nbytes: int, sysid: int, compid: int, seq: int, signed: bool = False) -> None:
        if self.first_t is None:
            self.first_t = now
        self.last_t = now
        self.received += 1
        self.bytes += nbytes
        self.signed += bool(signed)
        self._frames.append((now, nbytes))
        key = (sysid, compid)
        last = self._seq.get(key)
        self._seq[key] = seq
        gap = 0
        if last is not None:
            gap = (seq - last - 1) & 0xFF
            if gap > 128:  # a reordered or repeated frame, or a restarted sender: not loss
                gap = 0
        self.lost += gap
        self._loss.append((now, 1, gap))
        self._prune(now)

    def on_bad(self, now: float, nbytes: int) -> None:
        self.bad += 1
        self.bytes += nbytes
        self._frames.append((now, nbytes))

    def _prune(self, now: float) -> None:
        frames, cut = self._frames, now - self.rate_window
        while frames and frames[0][0] < cut:
            frames.popleft()
        loss, cut = self._loss, now - self.loss_window
        while loss and loss[0][0] < cut:
            loss.popleft()

    def _span(self, now: float, window: float) -> float:
        if self.first_t is None:
            return window
        return max(min(window, now - self.first_t), 1e-3)

    def msgs_per_s(self, now: float) -> float:
        self._prune(now)
        return len(self._frames) / self._span(now, self.rate_window)

    def bytes_per_s(self, now: float) -> float:
        self._prune(now)
        return sum(n for _, n in self._frames) / self._span(now, self.rate_window)

    def loss_pct(self, now: float | None = None) -> float:
        """Packets lost in the last ``loss_window`` s (all time with ``now`` None), in %."""
        if now is None:
            got, lost = self.received, self.lost
        else:
            self._prune(now)
            got = sum(r for _, r, _ in self._loss)
            lost = sum(g for _, _, g in self._loss)
        total = got + lost
        return 100.0 * lost / total if total else 0.0

    def load_pct(self, now: float) -> float | None:
        """Share of the link's capacity in use, %, or None when the capacity is unknown."""
        if not self.capacity_bps:
            return None
        return 100.0 * self.bytes_per_s(now) / self.capacity_bps

    def age(self, now: float) -> float | None:
        return None if self.last_t is None else now - self.last_t
