"""The live stream's messages in preallocated ring buffers, and LogSamples from them (no I/O).

The receive path only appends (``StreamBuffers.add``: one row copy per message, no allocation);
``snapshot`` copies the rows for the identification worker, which builds the samples with
identify's mapping (identify.logs.mavlink_messages), the same code arc-identify
reads a tlog with (observe.suggest). Each message's boot clock goes through observe.reboot's
BootClock (SYSTEM_TIME's too): a message that tells a reboot is not kept, ``reboot`` says why,
and the caller starts afresh.
"""

from __future__ import annotations

import threading

import numpy as np

from identify.logs.mavlink_messages import FIELDS, WIDTH, boot_s, heartbeat_boot_times, stream_columns
from observe.reboot import BootClock

__all__ = ["Ring", "StreamBuffers"]


class Ring:
    """Rows of (receive time, boot time, values...), oldest overwritten when full."""

    def __init__(self, capacity: int, width: int) -> None:
        self.data = np.full((capacity, 2 + width), np.nan)
        self.capacity = capacity
        self.count = 0                    # rows ever added

    def add(self, row) -> None:
        self.data[self.count % self.capacity] = row
        self.count += 1

    def rows(self) -> np.ndarray:
        n = min(self.count, self.capacity)
        if self.count <= self.capacity:
            return self.data[:n].copy()
        start = self.count % self.capacity
        return np.concatenate((self.data[start:], self.data[:start]))


class StreamBuffers:
    """One ring per message kind the mapping knows, plus the vehicle's heartbeats."""

    def __init__(self, window_s: float, rate_hz: float) -> None:
        self.capacity = max(int(window_s * rate_hz * 1.1), 16)
        self.rings: dict[str, Ring] = {}     # made on a kind's first message
        self.heartbeats = Ring(max(int(window_s * 2), 16), 4)
        self.lock = threading.Lock()
        self.kinds_seen: dict[str, int] = {}
        self.last_boot = float("nan")
        self.clock = BootClock()
        self.reboot = None                   # observe.reboot.Reboot once a message told one

    def add(self, msg, received_s: float) -> bool:
        """Keep ``msg`` if its kind is one the mapping uses; True if kept. False, with ``reboot`` set,
        for a message whose boot clock tells the autopilot rebooted."""
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            with self.lock:
                # placed at the latest boot time seen, as the tlog reader does: the receive time
                # is no clock for it when a replay runs faster than real time
                self.heartbeats.add((received_s, self.last_boot, msg.type, msg.system_status, msg.autopilot, 0.0))
            return True
        extract = FIELDS.get(kind)
        if extract is None:
            if kind == "SYSTEM_TIME":
                self.reboot = self.clock.see(kind, msg.time_boot_ms * 1e-3, received_s) or self.reboot
            return False
        boot = boot_s(msg)
        if boot is None:            # no clock of its own (EXTENDED_SYS_STATE): the latest boot time seen
            boot = self.last_boot
        else:
            reboot = self.clock.see(kind, boot, received_s)
            if reboot is not None:
                self.reboot = reboot
                return False
            self.last_boot = boot
        row = [received_s, boot if boot is not None else np.nan] + extract(msg)
        with self.lock:
            ring = self.rings.get(kind)
            if ring is None:
                ring = self.rings[kind] = Ring(self.capacity, WIDTH[kind])
            ring.add(row)
        self.kinds_seen[kind] = self.kinds_seen.get(kind, 0) + 1
        return True

    def snapshot(self):
        """(stream, heartbeats) as samples_from_messages takes them."""
        with self.lock:
            rows = {k: r.rows() for k, r in self.rings.items() if r.count}
            hb = self.heartbeats.rows()
        stream, first_boot = {}, None
        for kind, r in rows.items():
            t, v = r[:, 1], r[:, 2:]
            ok = np.isfinite(t)
            t, v = t[ok], v[ok]
            if not len(t):
                continue
            stream[kind] = stream_columns(kind, t, v)
            first_boot = float(t.min()) if first_boot is None else min(first_boot, float(t.min()))
        if not len(hb):
            return stream, np.zeros((0, 4))
        return stream, np.column_stack([heartbeat_boot_times(hb[:, 1].tolist(), first_boot), hb[:, 2:5]])
