"""Deterministic telemetry for tests, benchmarks and screenshots: recorded or generated frames.

- :func:`synthetic_flight` encodes the telemetry an ARC vehicle sends (the onboard's message
  mix and rates, in vehicle time) for a scripted flight: arm, take off, hover, calibrate,
  with the inertia and mass estimates converging to a known truth.
- :func:`read_tlog` reads a MAVProxy ``.tlog`` into ``(t_s, frame)`` records.
- :class:`ReplayConnection` stands in for a pymavlink connection: it plays records against a
  clock (or all at once), and what the ground station sends can be answered by a stand-in
  vehicle (:class:`FakeVehicle`: the real :class:`~protocol.param_server.ParamServer` and
  :class:`~protocol.commands.CommandServer`).
"""
from __future__ import annotations

import math
import random
import struct
import time
from collections import deque
from collections.abc import Callable, Iterable
from os import PathLike

from protocol.commands import CommandServer
from protocol.dialect import mavlink
from protocol.param_server import ParamServer
from protocol.params import PARAMS

__all__ = ["FakeVehicle", "ReplayConnection", "TRUTH", "pack", "read_tlog", "synthetic_flight"]

# The hummingbird's truth (sim/vehicles/hummingbird.toml), which the synthetic estimates approach.
TRUTH = {"inertia": (5.6e-3, 5.6e-3, 8.9e-3), "mass": 0.298, "kn": 8.3929e-6}

# Message periods of the onboard's telemetry scheduler (s, vehicle time).
PERIODS = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 0.5, "ATTITUDE": 0.1, "ARC_INERTIA": 0.1, "ARC_MASS": 0.1,
    "ARC_RATE_LOOP": 0.04, "ARC_MONITOR": 0.5, "NAMED_VALUE_FLOAT": 0.5,
}
# (t, mode, armed) of the scripted flight; modes as HEARTBEAT.custom_mode
_SCRIPT = ((0.0, 0, False), (1.0, 1, True), (2.0, 2, True), (4.0, 3, True))
CALIBRATION = (5.0, 23.0)  # s, start and end of the calibration manoeuvre
CONVERGED_BAND = 0.02  # relative: an excited axis whose estimate is this close to the truth reports converged
FROZEN_AT = 20.0  # s, when the "frozen" scenario's monitor trips (during the yaw axis)
SCENARIOS = ("converged", "frozen", "zero")


def pack(msg, mav) -> bytes:
    """``msg`` framed by ``mav`` with the next sequence number (pymavlink only advances it in ``send``)."""
    frame = bytes(msg.pack(mav))
    mav.seq = (mav.seq + 1) % 256
    return frame


def _mode_at(t: float) -> tuple[int, bool]:
    mode, armed = 0, False
    for t0, m, a in _SCRIPT:
        if t >= t0:
            mode, armed = m, a
    return mode, armed


def _approach(t: float, t0: float, tau: float, start: float, end: float) -> float:
    if t <= t0:
        return start
    return end + (start - end) * math.exp(-(t - t0) / tau)


def _inertia_status(t: float, jhat: list[float], truth, scenario: str, axis_len: float) -> tuple[int, int]:
    """ARC_INERTIA (converged, flags) of the scripted onboard at ``t`` (physical: the positive moments)."""
    if not any(jhat):
        return 0, mavlink.ARC_INERTIA_FLAG_ZERO
    if scenario == "frozen" and t >= FROZEN_AT:
        return 0, mavlink.ARC_INERTIA_FLAG_FROZEN_BY_MONITOR
    converged = 0
    for k in range(3):
        excited = t >= CALIBRATION[0] + (k + 1) * axis_len
        if excited and abs(jhat[k] - truth[k]) <= CONVERGED_BAND * truth[k]:
            converged |= 1 << k
    return converged, 0


def synthetic_flight(
    duration: float = 30.0, *, sysid: int = 1, rate_scale: float = 1.0, seed: int = 0, truth=TRUTH,
    scenario: str = "converged",
) -> list[tuple[float, bytes]]:
    """Encoded frames ``(t_s, frame)`` of a scripted ARC flight, sorted by time.

    ``rate_scale`` multiplies every message rate (10 gives about 680 messages/s), for
    load tests. Deterministic for a given ``seed``. ``scenario``: "converged" (each axis
    converges after its part of the calibration), "frozen" (the drift monitor freezes
    adaptation at FROZEN_AT and holds the estimate; the onboard repeats its notice every 10 s)
    or "zero" (no calibration flown: the estimate stays zero, the rate loop on feedback alone).
    """
    if scenario not in SCENARIOS:
        raise ValueError(f"scenario {scenario!r}: one of {', '.join(SCENARIOS)}")
    rng = random.Random(seed)
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    schedule: list[tuple[float, int, str]] = []
    for order, (name, period) in enumerate(PERIODS.items()):
        period /= rate_scale
        n = int(duration / period) + 1
        schedule += [(i * period, order, name) for i in range(n) if i * period <= duration]
    events = [(1.0, "ARC: armed"), (2.0, "ARC: take-off to 1.5 m")]
    if scenario != "zero":
        events += [(CALIBRATION[0], "ARC: calibration manoeuvre started"), (CALIBRATION[1], "ARC: calibration done")]
    if scenario == "frozen":
        events += [(FROZEN_AT, "ARC: bursting: tracking error 2.4 rad/s above 2"),
                   (FROZEN_AT, "ARC: adaptation frozen, estimate restored")]
        events += [(FROZEN_AT + 10.0 * i, "ARC: adaptation frozen; resumes on excitation")
                   for i in range(int((duration - FROZEN_AT) // 10.0) + 1)]
    schedule += [(t, 99 + i, f"STATUSTEXT:{text}") for i, (t, text) in enumerate(events) if t <= duration]
    schedule.sort()
    j_truth, m_truth = truth["inertia"], truth["mass"]
    cal0, cal1 = CALIBRATION
    axis_len = (cal1 - cal0) / 3.0
    out: list[tuple[float, bytes]] = []
    for t, _order, name in schedule:
        t_ms = int(round(t * 1000.0))
        mode, armed = _mode_at(t)
        flying = mode >= 2
        calibrating = cal0 <= t < cal1 and scenario != "zero"
        axis = int((t - cal0) // axis_len) if calibrating else -1
        t_est = min(t, FROZEN_AT) if scenario == "frozen" else t  # a frozen estimate holds still
        jhat = [0.0, 0.0, 0.0] if scenario == "zero" else [
            _approach(t_est, cal0 + 0.3 * k, 2.0 + k, 0.0, j_truth[k]) * (1.0 + 0.004 * math.sin(3.0 * t_est + k))
            for k in range(3)]
        mass = _approach(t, 2.5, 3.0, 1.0, m_truth)
        variance = 1e-2 * math.exp(-max(0.0, t - 2.5) / 2.0) + 2e-6
        if name == "HEARTBEAT":
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
            status = mavlink.MAV_STATE_ACTIVE if flying else mavlink.MAV_STATE_STANDBY
            msg = mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC, base, mode, status)
        elif name == "SYS_STATUS":
            current = 3.2 + 0.1 * rng.random() if flying else 0.3
            voltage = 12.4 - 0.01 * t - 0.045 * current
            msg = mav.sys_status_encode(7, 7, 7, 118 + rng.randrange(10), int(voltage * 1000), int(current * 100),
                                        int(100 - 0.2 * t), 0, 0, 0, 0, 0, 0)
        elif name == "ATTITUDE":
            msg = mav.attitude_encode(t_ms, 0.01 * math.sin(t), 0.01 * math.cos(t), 0.1, 0.0, 0.0, 0.0)
        elif name == "ARC_INERTIA":
            converged, flags = _inertia_status(t, jhat, j_truth, scenario, axis_len)
            frozen = flags & mavlink.ARC_INERTIA_FLAG_FROZEN_BY_MONITOR
            adapting = 0x7 if flying and armed and not frozen and scenario != "zero" else 0
            physical = sum(1 << k for k in range(3) if jhat[k] > 0.0)
            msg = mav.arc_inertia_encode(t_ms, jhat, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], converged, adapting, 1, 0, 3,
                                         flags, physical)
        elif name == "ARC_MASS":
            flags = mavlink.ARC_MASS_FLAG_LEARNING if flying else mavlink.ARC_MASS_FLAG_FALLBACK
            msg = mav.arc_mass_encode(t_ms, mass, variance, truth["kn"], m_truth * 9.80665 if flying else 0.0, 0, flags)
        elif name == "ARC_RATE_LOOP":
            des = [0.0, 0.0, 0.0]
            if axis >= 0:
                des[axis] = 1.5 * math.copysign(1.0, math.sin(2.0 * math.pi * 0.5 * (t - cal0)))
            lag = 0.1
            ref = [d * (1.0 - math.exp(-((t - cal0) % 1.0) / lag)) if d else 0.0 for d in des]
            meas = [r + 0.02 * (rng.random() - 0.5) for r in ref]
            msg = mav.arc_rate_loop_encode(t_ms, des, ref, meas, [0.0, 0.0, 0.0], m_truth * 9.80665 if flying else 0.0)
        elif name == "ARC_MONITOR":
            frozen = scenario == "frozen" and t >= FROZEN_AT
            msg = mav.arc_monitor_encode(t_ms, mavlink.ARC_MONITOR_FLAG_ADAPTATION_FROZEN if frozen else 0,
                                         0.02, 0.08, 180.0, 0)
        elif name == "NAMED_VALUE_FLOAT":
            for label, value in (("ARC_JXX", jhat[0]), ("ARC_JYY", jhat[1]), ("ARC_JZZ", jhat[2])):
                out.append((t, pack(mav.named_value_float_encode(t_ms, label.encode(), value), mav)))
            msg = mav.named_value_float_encode(t_ms, b"ARC_MASS", mass)
        else:  # STATUSTEXT:text
            text = name.partition(":")[2]
            severity = mavlink.MAV_SEVERITY_WARNING if "frozen" in text or "drift" in text else mavlink.MAV_SEVERITY_INFO
            msg = mav.statustext_encode(severity, text.encode())
        out.append((t, pack(msg, mav)))
    return out


_STAMP = struct.Struct(">Q")


def _frame_length(data: bytes, i: int) -> int:
    magic = data[i]
    if magic == 0xFD:
        if i + 3 > len(data):
            return 0
        return data[i + 1] + 12 + (13 if data[i + 2] & 0x01 else 0)
    if magic == 0xFE:
        return data[i + 1] + 8
    return 0


def read_tlog(path: str | PathLike) -> list[tuple[float, bytes]]:
    """The records of a MAVProxy ``.tlog`` as ``(t_s since the epoch, frame)``; stops at the first bad record."""
    with open(path, "rb") as f:
        data = f.read()
    out, i = [], 0
    while i + 9 <= len(data):
        (t_us,) = _STAMP.unpack_from(data, i)
        n = _frame_length(data, i + 8)
        if n == 0 or i + 8 + n > len(data):
            break
        out.append((t_us * 1e-6, data[i + 8:i + 8 + n]))
        i += 8 + n
    return out


class FakeVehicle:
    """A stand-in vehicle that answers parameter and command requests with the real protocol servers."""

    def __init__(self, sysid: int = 1, *, table=PARAMS, command_results: dict[int, tuple] | None = None) -> None:
        self.sysid = sysid
        self.params = ParamServer(table, system_id=sysid, component_id=1)
        self.commands = CommandServer(system_id=sysid, component_id=1)
        self.received: list = []
        results = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: (mavlink.MAV_RESULT_ACCEPTED, None, ""),
            mavlink.MAV_CMD_NAV_TAKEOFF: (mavlink.MAV_RESULT_ACCEPTED, None, ""),
            mavlink.MAV_CMD_NAV_LAND: (mavlink.MAV_RESULT_ACCEPTED, None, ""),
            mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE: (mavlink.MAV_RESULT_IN_PROGRESS, 0, ""),
        }
        results.update(command_results or {})
        for command, answer in results.items():
            self.commands.register(command, lambda params, msg, answer=answer: answer)

    def __call__(self, msg) -> list:
        self.received.append(msg)
        out = self.params.handle(msg) + self.commands.handle(msg)
        out += self.params.poll(1000)
        return out


class _Sink:
    def __init__(self, on_bytes: Callable[[bytes], None]) -> None:
        self.on_bytes = on_bytes

    def write(self, data: bytes) -> None:
        self.on_bytes(bytes(data))


class ReplayConnection:
    """A pymavlink-connection stand-in that plays ``records`` ``(t_s, frame)``.

    With ``speed`` None everything is delivered at once; otherwise record ``k`` becomes due
    ``(t_k - t_0) / speed`` s after the first ``recv_match`` by ``clock``. What the ground
    station sends is parsed back and, with ``vehicle`` (a callable taking one message and
    returning messages, e.g. :class:`FakeVehicle`), answered at once. ``loop`` replays forever.
    """

    def __init__(
        self,
        records: Iterable[tuple[float, bytes]] = (),
        *,
        speed: float | None = 1.0,
        clock: Callable[[], float] = time.monotonic,
        vehicle: Callable[[object], list] | None = None,
        vehicle_sysid: int = 1,
        gcs_sysid: int = 255,
        gcs_compid: int = 190,
        loop: bool = False,
        description: str = "replay",
    ) -> None:
        self.records = list(records)
        self.speed = speed
        self.clock = clock
        self.vehicle = vehicle
        self.loop = loop
        self.description = description
        self._i = 0
        self._t0_wall: float | None = None
        self._t0_rec = self.records[0][0] if self.records else 0.0
        self._offset = 0.0  # vehicle-time offset of the current loop
        self._parser = mavlink.MAVLink(None, srcSystem=0, srcComponent=0)
        self._parser.robust_parsing = True
        self._vehicle_parser = mavlink.MAVLink(None, srcSystem=0, srcComponent=0)
        self._vehicle_parser.robust_parsing = True
        self._vehicle_mav = mavlink.MAVLink(None, srcSystem=vehicle_sysid, srcComponent=1)
        self._answers: deque[bytes] = deque()
        self.sent: list = []  # messages the ground station sent, as parsed
        self.mav = mavlink.MAVLink(_Sink(self._from_gcs), srcSystem=gcs_sysid, srcComponent=gcs_compid)
        self.closed = False

    # the ground station -> "vehicle"
    def _from_gcs(self, data: bytes) -> None:
        for msg in self._vehicle_parser.parse_buffer(data) or []:
            self.sent.append(msg)
            if self.vehicle is not None:
                for answer in self.vehicle(msg):
                    self._answers.append(pack(answer, self._vehicle_mav))

    def inject(self, frame: bytes) -> None:
        """Deliver ``frame`` next, ahead of the records."""
        self._answers.append(bytes(frame))

    def _due(self) -> bytes | None:
        if self._answers:
            return self._answers.popleft()
        if self._i >= len(self.records):
            if not (self.loop and self.records):
                return None
            self._offset += self.records[-1][0] - self._t0_rec + 0.04
            self._i = 0
        t, frame = self.records[self._i]
        if self.speed is not None:
            now = self.clock()
            if self._t0_wall is None:
                self._t0_wall = now
            if (t - self._t0_rec + self._offset) / self.speed > now - self._t0_wall:
                return None
        self._i += 1
        return frame

    @property
    def finished(self) -> bool:
        return not self.loop and self._i >= len(self.records) and not self._answers

    def recv_match(self, condition=None, type=None, blocking=False, timeout=None):  # noqa: A002 - pymavlink's names
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            frame = self._due()
            if frame is not None:
                msgs = self._parser.parse_buffer(frame) or []
                for msg in msgs:
                    if type is None or msg.get_type() in ([type] if isinstance(type, str) else type):
                        return msg
                continue
            if not blocking or (deadline is not None and time.monotonic() >= deadline) or self.finished:
                if blocking and self.finished and deadline is not None:
                    time.sleep(max(0.0, min(0.01, deadline - time.monotonic())))
                return None
            time.sleep(0.002)

    def recv_msg(self):
        return self.recv_match(blocking=False)

    def close(self) -> None:
        self.closed = True


class FakeClock:
    """A settable clock for deterministic ages and rates: ``clock.t`` is the time."""

    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def replayed_station(records=None, *, fetch_params: bool = True, vehicle=None, sysid: int = 1):
    """A GroundStation that has taken ``records`` (default: a 30 s synthetic flight) in their own time.

    Returns ``(station, clock)``; the clock stays at the last record's time (frozen), the link
    thread is not started, and the fake vehicle answers what the station sends. For tests,
    snapshots and screenshots.
    """
    from groundstation.session import GroundStation

    records = synthetic_flight(30.0, sysid=sysid) if records is None else records
    clock = FakeClock(records[0][0] if records else 0.0)
    conn = ReplayConnection(records, speed=None, vehicle=vehicle or FakeVehicle(sysid), vehicle_sysid=sysid)
    station = GroundStation(conn, clock=clock, heartbeat=False)
    for t, _frame in records:
        clock.t = t
        station.pump(max_messages=1, timeout=0.0)
    while not conn.finished:
        station.pump(timeout=0.0)
    if fetch_params and station.fleet.vehicles:
        for sid in station.fleet.sysids:
            station.fetch_params(sid)
        for _ in range(3):
            station.pump(timeout=0.0)
    return station, clock
