"""A telemetry scheduler that fits the link: stream intervals, a byte budget and token buckets.

Pure (no I/O, no clock: every method takes the time it needs). Streams are due in *vehicle*
time (what a stream's rate means); what leaves on the wire is also held to a byte budget in
*wall* time (what a radio's capacity means), with :class:`TokenBucket`: in lockstep faster
than real time the streams thin out instead of flooding a 57600-baud radio.

A link's capacity (bytes/s) is its baud rate / 10 for a serial port (8N1: 10 bits a byte) and
unbounded for UDP/TCP. On a bounded link the streams get at most ``STREAM_SHARE`` of it and the
rest is left to parameter downloads, command answers and STATUSTEXT; a stream profile whose
estimate does not fit is slowed down as a whole (HEARTBEAT stays at its rate), so it fits any
baud rate. MAV_CMD_SET_MESSAGE_INTERVAL changes one stream (``set_interval``), refused with a
reason when the result would not fit.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from protocol.dialect import mavlink

__all__ = [
    "SIGNATURE_BYTES",
    "STREAM_SHARE",
    "StreamSpec",
    "TelemetryScheduler",
    "TokenBucket",
    "frame_bytes",
    "serial_capacity",
]

FRAME_OVERHEAD = 12  # MAVLink 2: 10 header bytes + 2 CRC bytes
SIGNATURE_BYTES = 13
STREAM_SHARE = 0.45  # of a bounded link's capacity: "under half", with a margin
UNBOUNDED_STREAM_BUDGET = 200_000.0  # B/s accepted for SET_MESSAGE_INTERVAL on UDP/TCP


def frame_bytes(msgid: int, signed: bool = False) -> int:
    """Largest wire size of one frame of ``msgid`` (payload not truncated), signature included."""
    size = FRAME_OVERHEAD + mavlink.mavlink_map[msgid].unpacker.size
    return size + (SIGNATURE_BYTES if signed else 0)


def serial_capacity(baud: int) -> float:
    """Bytes per second a UART carries at ``baud`` with 8N1 framing."""
    return baud / 10.0


class TokenBucket:
    """``rate`` bytes/s with a burst of ``burst`` bytes; time is passed in (seconds, any clock)."""

    def __init__(self, rate: float, burst: float) -> None:
        self.rate = float(rate)
        self.burst = float(burst)
        self.tokens = float(burst)
        self.last: float | None = None
        self.spent = 0
        self.refused = 0

    def _refill(self, now: float) -> None:
        if self.last is not None and now > self.last:
            self.tokens = min(self.burst, self.tokens + (now - self.last) * self.rate)
        self.last = now if self.last is None or now > self.last else self.last

    def available(self, now: float) -> float:
        self._refill(now)
        return self.tokens

    def take(self, n: int, now: float, *, force: bool = False) -> bool:
        """Spend ``n`` bytes if there are enough tokens; ``force`` may borrow down to ``-burst``
        (answers to requests), after which it is refused too."""
        self._refill(now)
        if self.tokens >= n or (force and self.tokens - n >= -self.burst):
            self.tokens -= n
            self.spent += n
            return True
        self.refused += 1
        return False


@dataclass
class StreamSpec:
    """One telemetry stream: the message it carries, how many frames an emission has, its default period."""

    msgid: int
    period: float  # s of vehicle time; 0 = off by default
    frames: int = 1  # frames per emission (NAMED_VALUE_FLOAT sends several)
    fixed: bool = False  # never slowed down to fit (HEARTBEAT)


class TelemetryScheduler:
    """Which streams are due, at rates that fit ``capacity`` bytes/s (None: unbounded).

    ``streams`` maps a stream name to its :class:`StreamSpec`. ``due(t)`` returns the names due
    at vehicle time ``t``; :meth:`admit` asks the wall-clock stream bucket whether an emission of
    a stream may go out now. ``periods`` holds the periods in force (0: off).
    """

    def __init__(self, streams: Mapping[str, StreamSpec], capacity: float | None = None, *,
                 signed: bool = False) -> None:
        self.specs = dict(streams)
        self.capacity = capacity
        self.signed = signed
        self.by_msgid = {spec.msgid: name for name, spec in self.specs.items()}
        self.stream_budget = capacity * STREAM_SHARE if capacity else None
        self.defaults = self._fitted({name: spec.period for name, spec in self.specs.items()})
        self.periods = dict(self.defaults)
        self.next_due = {name: 0.0 for name in self.specs}
        self._earliest = 0.0  # no stream is due before this vehicle time
        if capacity:
            rate = self.stream_budget
            largest = max(self.emission_bytes(name) for name in self.specs)
            self.stream_bucket: TokenBucket | None = TokenBucket(rate, max(2 * largest, 0.25 * rate))
            other = capacity - rate
            self.service_bucket: TokenBucket | None = TokenBucket(other, max(512.0, 0.25 * other))
        else:
            self.stream_bucket = self.service_bucket = None

    # ------------------------------------------------------------------ budget
    def emission_bytes(self, name: str) -> int:
        spec = self.specs[name]
        return spec.frames * frame_bytes(spec.msgid, self.signed)

    def bytes_per_second(self, periods: Mapping[str, float] | None = None) -> float:
        """Estimated stream bytes per second of vehicle time with ``periods`` (default: in force)."""
        periods = self.periods if periods is None else periods
        return sum(self.emission_bytes(n) / p for n, p in periods.items() if p > 0.0)

    def _fitted(self, periods: dict[str, float]) -> dict[str, float]:
        """``periods`` slowed down uniformly (fixed streams excepted) until they fit the stream budget."""
        if self.stream_budget is None:
            return periods
        fixed = sum(self.emission_bytes(n) / p for n, p in periods.items() if p > 0.0 and self.specs[n].fixed)
        free = self.bytes_per_second(periods) - fixed
        room = self.stream_budget * 0.9 - fixed
        if free <= room or free <= 0.0:
            return periods
        scale = free / max(room, 1e-9)
        return {n: (p * scale if p > 0.0 and not self.specs[n].fixed else p) for n, p in periods.items()}

    # ------------------------------------------------------------------ MAVLink interval commands
    def interval_us(self, msgid: int) -> int | None:
        """MESSAGE_INTERVAL's interval for ``msgid``: microseconds, -1 when off, None when not a stream."""
        name = self.by_msgid.get(msgid)
        if name is None:
            return None
        period = self.periods[name]
        return int(round(period * 1e6)) if period > 0.0 else -1

    def set_interval(self, msgid: int, interval_us: float) -> tuple[bool, str]:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 off, 0 default, > 0 the interval in us. ``(accepted, reason)``."""
        name = self.by_msgid.get(msgid)
        if name is None:
            entry = mavlink.mavlink_map.get(int(msgid)) if float(msgid).is_integer() else None
            what = entry.msgname if entry is not None else f"message {msgid:g}"
            return False, f"{what}: not a telemetry stream here"
        if interval_us != interval_us or interval_us < -1 or (interval_us < 0 and interval_us != -1):
            return False, f"interval {interval_us:g} us: use -1 (off), 0 (default) or a positive interval"
        if interval_us == 0:
            period = self.defaults[name]
        elif interval_us == -1:
            period = 0.0
        else:
            period = interval_us * 1e-6
        if period > 0.0 and period < 1e-3:
            return False, f"{name}: at most 1000 Hz"
        trial = dict(self.periods, **{name: period})
        budget = self.stream_budget if self.stream_budget is not None else UNBOUNDED_STREAM_BUDGET
        need = self.bytes_per_second(trial)
        if period > 0.0 and need > budget and need > self.bytes_per_second():
            return False, f"{name} {1.0 / period:g} Hz: {need:.0f} B/s > budget {budget:.0f}"
        self.periods[name] = period
        self._earliest = 0.0  # recomputed at the next due()
        return True, ""

    # ------------------------------------------------------------------ per cycle
    def due(self, t: float) -> list[str] | tuple:
        """Names of the streams due at vehicle time ``t`` (each comes due again one period later).

        Costs one comparison when nothing is due (the common case at 1 kHz).
        """
        if t < self._earliest:
            return ()
        out = []
        next_due = self.next_due
        earliest = float("inf")
        for name, period in self.periods.items():
            if period <= 0.0:
                continue
            if t >= next_due[name]:
                out.append(name)
                nxt = next_due[name] + period
                next_due[name] = nxt if nxt > t else t + period
            if next_due[name] < earliest:
                earliest = next_due[name]
        self._earliest = earliest
        return out

    def admit(self, name: str, now: float) -> bool:
        """Whether an emission of ``name`` may go out at wall time ``now`` (always on unbounded links)."""
        bucket = self.stream_bucket
        return bucket is None or bucket.take(self.emission_bytes(name), now)

    def admit_service(self, nbytes: int, now: float, *, force: bool = False) -> bool:
        """Whether ``nbytes`` of answers / parameter stream may go out now (always on unbounded links)."""
        bucket = self.service_bucket
        return bucket is None or bucket.take(nbytes, now, force=force)
