"""The arming state a flight log records, on its samples' time base (reads the file).

A PX4 ULog has it in ``vehicle_status.arming_state`` (2: armed), a state sampled: before its first
sample the first sample's state holds. An ArduPilot DataFlash log has it in its EV records (10
ARMED, 11 DISARMED), events: before the first the other state holds (a log that begins with ARMED
was disarmed until then). Both on the clocks identify's readers put the samples on (ULog:
microseconds from the log's start; DataFlash: TimeUS). A tlog's HEARTBEATs carry it too,
but on the ground station's clock: there, and in a log without it, ``logged_arming`` says None
and the replay derives it (observe.replay.armed_state).
"""

from __future__ import annotations

import contextlib
import io
import os

import numpy as np

from identify.logs.common import hold
from identify.model import LogSamples

__all__ = ["logged_arming"]

_PX4_ARMED = 2                     # vehicle_status.arming_state ARMING_STATE_ARMED
_EV_ARMED, _EV_DISARMED = 10, 11   # ArduPilot LogEvent ARMED / DISARMED


def logged_arming(path: str | os.PathLike, samples: LogSamples) -> np.ndarray | None:
    """(N,) armed at each of ``samples``' times, or None when the log does not record it."""
    from identify.logs import detect_format

    try:
        fmt = detect_format(path)
        if fmt == "ulog":
            got = _ulog(path)
        elif fmt == "dataflash":
            got = _dataflash(path)
        else:
            return None
    except Exception:            # read by identify's reader already: a part it cannot give is just absent
        return None
    if got is None:
        return None
    t, armed, events = got
    if not len(t):
        return None
    order = np.argsort(t, kind="stable")
    t, armed = t[order], armed[order]
    state = hold(t, armed.astype(float), samples.t_s)
    before = (not armed[0]) if events else armed[0]
    return np.where(np.isnan(state), before, state) > 0.5


def _ulog(path):
    from pyulog import ULog

    with contextlib.redirect_stdout(io.StringIO()):
        ulog = ULog(str(path), ["vehicle_status"])
    for d in ulog.data_list:
        if d.name == "vehicle_status" and "arming_state" in d.data:
            t = (d.data["timestamp"].astype(np.int64) - int(ulog.start_timestamp)) * 1e-6
            return t, d.data["arming_state"] == _PX4_ARMED, False
    return None


def _dataflash(path):
    from pymavlink import DFReader

    from identify.logs.dataflash import _records

    with contextlib.redirect_stderr(io.StringIO()):
        log = DFReader.DFReader_binary(str(path), zero_time_base=True)
    try:
        ev = _records(log, "EV")
    finally:
        with contextlib.suppress(Exception):
            log.filehandle.close()
    if ev is None:
        return None
    ids = ev["Id"].astype(int)
    sel = (ids == _EV_ARMED) | (ids == _EV_DISARMED)
    if not sel.any():
        return None
    return ev["TimeUS"][sel].astype(float) * 1e-6, ids[sel] == _EV_ARMED, True
