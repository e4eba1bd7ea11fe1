"""Telemetry logs in MAVProxy's ``.tlog`` format.

A tlog is a plain concatenation of records, each an 8-byte big-endian timestamp in
microseconds since the Unix epoch followed by one raw MAVLink frame. pymavlink reads
it back with ``mavutil.mavlink_connection(path)`` (each message's ``_timestamp`` is
the record's time in seconds); MAVProxy, MAVExplorer and QGroundControl open it too.
"""
from __future__ import annotations

import struct
import time
from os import PathLike

__all__ = ["TlogWriter"]

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Append raw MAVLink frames to a ``.tlog`` file.

    ``TlogWriter(path).write(frame)`` stamps the frame with the wall clock; pass
    ``t_us`` to stamp it with another clock (e.g. the lockstep simulation time).
    The file is truncated on open unless ``append=True``; use as a context manager
    or call :meth:`close`.
    """

    def __init__(self, path: str | PathLike, *, append: bool = False) -> None:
        self.path = path
        self._file = open(path, "ab" if append else "wb")

    def write(self, raw_frame: bytes, t_us: int | None = None) -> None:
        """Log one frame, stamped ``t_us`` microseconds since the epoch (default: now)."""
        if t_us is None:
            t_us = time.time_ns() // 1000
        self._file.write(_STAMP.pack(t_us) + bytes(raw_frame))

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    @property
    def closed(self) -> bool:
        return self._file.closed

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
