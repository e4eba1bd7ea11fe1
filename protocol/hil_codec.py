"""Lean MAVLink 2 codec for the two messages of the 1 kHz lockstep loop.

The vehicle link carries one HIL_SENSOR (simulator -> autopilot) and one
HIL_ACTUATOR_CONTROLS (autopilot -> simulator) per step. pymavlink spends about
13 us packing and 23 us parsing each of them (docs/architecture.md sec. 5), which caps
a lockstep run well below ten times real time, so these two are packed and
unpacked here with one precompiled ``struct`` each. Everything else still goes
through the generated dialect (:func:`parse_slow`).

Wire format (MAVLink 2)::

    0xFD len incompat compat seq sysid compid msgid(3 bytes, LE) payload crc(2, LE) [signature(13)]

The payload is the message's fields sorted by type size, with trailing zero
bytes removed (at least one byte is kept). The CRC is CRC-16/MCRF4XX (MAVLink's
"X.25") over everything after the magic byte, followed by the message's
CRC_EXTRA byte. MAVLink 1 frames (``0xFE len seq sysid compid msgid payload crc``)
are read too. The encoders here never sign; signed frames are passed through by
:class:`FrameReader` with their signature, which the signing layer checks.
"""
from __future__ import annotations

import re
import struct
from collections.abc import Iterator, Mapping, Sequence
from typing import NamedTuple

from fastcrc.crc16 import mcrf4xx

__all__ = [
    "HIL_ACTUATOR_CONTROLS_ID",
    "HIL_SENSOR_ID",
    "Frame",
    "FrameReader",
    "decode_esc_status",
    "decode_hil_actuator_controls",
    "decode_hil_sensor",
    "decode_hil_state_quaternion",
    "encode_battery_status",
    "encode_esc_status",
    "encode_hil_actuator_controls",
    "encode_hil_sensor",
    "encode_hil_state_quaternion",
    "message_table",
    "pack_frame",
    "parse_slow",
]

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
IFLAG_SIGNED = 0x01
SIGNATURE_LEN = 13

HIL_ACTUATOR_CONTROLS_ID = 93
HIL_ACTUATOR_CONTROLS_CRC_EXTRA = 47
HIL_SENSOR_ID = 107
HIL_SENSOR_CRC_EXTRA = 108
# The simulator's low-rate messages (250 Hz state and rotor speeds, 10 Hz battery): packed here
# too, since pymavlink's generic pack costs 12-23 us each (tests check every byte against it).
HIL_STATE_QUATERNION_ID = 115
HIL_STATE_QUATERNION_CRC_EXTRA = 4
ESC_STATUS_ID = 291
ESC_STATUS_CRC_EXTRA = 10
BATTERY_STATUS_ID = 147
BATTERY_STATUS_CRC_EXTRA = 154

# Payloads in wire order (fields sorted by type size, extensions last).
# HIL_ACTUATOR_CONTROLS: time_usec u64, flags u64, controls f32[16], mode u8.
_HIL_ACTUATOR_CONTROLS = struct.Struct("<QQ16fB")
# HIL_SENSOR: time_usec u64, 13 x f32, fields_updated u32, id u8 (extension).
_HIL_SENSOR = struct.Struct("<Q13fIB")
# HIL_STATE_QUATERNION: time_usec u64, attitude_quaternion f32[4], 3 x f32 rates, lat, lon, alt
# i32, vx, vy, vz i16, ind/true airspeed u16, x/y/zacc i16.
_HIL_STATE_QUATERNION = struct.Struct("<Q4ffffiiihhhHHhhh")
# ESC_STATUS: time_usec u64, rpm i32[4], voltage f32[4], current f32[4], index u8.
_ESC_STATUS = struct.Struct("<Q4i4f4fB")
# BATTERY_STATUS: current_consumed, energy_consumed i32, temperature i16, voltages u16[10],
# current_battery i16, id, battery_function, type u8, battery_remaining i8, then the extensions
# time_remaining i32, charge_state u8, voltages_ext u16[4], mode u8, fault_bitmask u32.
_BATTERY_STATUS = struct.Struct("<iih10HhBBBbiB4HBI")
# The nine header bytes the CRC covers (everything after the magic byte).
_HEADER_V2 = struct.Struct("<BBBBBBHB")
_CRC = struct.Struct("<H")
_MAGIC_V2_BYTE = b"\xfd"
_NEXT_MAGIC = re.compile(b"[\xfd\xfe]")
_ZERO_CONTROLS = (0.0,) * 16
_new_tuple = tuple.__new__  # a NamedTuple from a tuple, without the Python-level __new__


def _crc(covered: bytes | bytearray, crc_extra: int) -> int:
    """CRC-16/MCRF4XX of ``covered`` followed by the CRC_EXTRA byte."""
    crc = mcrf4xx(covered)
    # One more byte of the same CRC, inline: cheaper than a second C call.
    tmp = (crc_extra ^ crc) & 0xFF
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    return ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF


def pack_frame(msgid: int, crc_extra: int, payload: bytes, seq: int, sysid: int, compid: int) -> bytes:
    """Frame a full-length payload as an unsigned MAVLink 2 packet.

    Trailing zero bytes of ``payload`` are dropped (the first byte always stays),
    as MAVLink 2 requires; ``seq`` is taken modulo 256.
    """
    plen = len(payload.rstrip(b"\x00")) or 1
    covered = _HEADER_V2.pack(plen, 0, 0, seq & 0xFF, sysid, compid, msgid & 0xFFFF, msgid >> 16) + payload[:plen]
    return _MAGIC_V2_BYTE + covered + _CRC.pack(_crc(covered, crc_extra))


def encode_hil_actuator_controls(
    seq: int, sysid: int, compid: int, time_usec: int, controls: Sequence[float], mode: int, flags: int
) -> bytes:
    """HIL_ACTUATOR_CONTROLS (id 93) as a MAVLink 2 frame.

    ``controls`` holds up to 16 values (padded with 0.0); ``mode`` is a
    MAV_MODE_FLAG bitmask and ``flags`` a HIL_ACTUATOR_CONTROLS_FLAGS bitmask
    (bit 0: lockstep).
    """
    n = len(controls)
    if n != 16:
        if n > 16:
            raise ValueError(f"HIL_ACTUATOR_CONTROLS carries at most 16 controls, got {n}")
        controls = tuple(controls) + _ZERO_CONTROLS[n:]
    payload = _HIL_ACTUATOR_CONTROLS.pack(time_usec, flags, *controls, mode)
    return pack_frame(HIL_ACTUATOR_CONTROLS_ID, HIL_ACTUATOR_CONTROLS_CRC_EXTRA, payload, seq, sysid, compid)


def decode_hil_actuator_controls(payload: bytes) -> tuple[int, tuple[float, ...], int, int]:
    """``(time_usec, controls (16 floats), mode, flags)`` from a HIL_ACTUATOR_CONTROLS payload.

    A truncated payload (as on the wire) is zero-padded first.
    """
    if len(payload) < _HIL_ACTUATOR_CONTROLS.size:
        payload = bytes(payload) + bytes(_HIL_ACTUATOR_CONTROLS.size - len(payload))
    v = _HIL_ACTUATOR_CONTROLS.unpack_from(payload)
    return v[0], v[2:18], v[18], v[1]


def encode_hil_sensor(
    seq: int,
    sysid: int,
    compid: int,
    time_usec: int,
    xacc: float,
    yacc: float,
    zacc: float,
    xgyro: float,
    ygyro: float,
    zgyro: float,
    xmag: float,
    ymag: float,
    zmag: float,
    abs_pressure: float,
    diff_pressure: float,
    pressure_alt: float,
    temperature: float,
    fields_updated: int,
    id: int = 0,  # noqa: A002 - MAVLink's field name
) -> bytes:
    """HIL_SENSOR (id 107) as a MAVLink 2 frame. Units as in MAVLink: m/s^2, rad/s, gauss, hPa, m, degC."""
    payload = _HIL_SENSOR.pack(
        time_usec, xacc, yacc, zacc, xgyro, ygyro, zgyro, xmag, ymag, zmag,
        abs_pressure, diff_pressure, pressure_alt, temperature, fields_updated, id,
    )
    return pack_frame(HIL_SENSOR_ID, HIL_SENSOR_CRC_EXTRA, payload, seq, sysid, compid)


def decode_hil_sensor(payload: bytes) -> tuple:
    """The HIL_SENSOR fields, in :func:`encode_hil_sensor`'s order, from a payload.

    ``(time_usec, xacc, yacc, zacc, xgyro, ygyro, zgyro, xmag, ymag, zmag,
    abs_pressure, diff_pressure, pressure_alt, temperature, fields_updated, id)``;
    a truncated payload is zero-padded first.
    """
    if len(payload) < _HIL_SENSOR.size:
        payload = bytes(payload) + bytes(_HIL_SENSOR.size - len(payload))
    return _HIL_SENSOR.unpack_from(payload)


def encode_hil_state_quaternion(
    seq: int,
    sysid: int,
    compid: int,
    time_usec: int,
    attitude_quaternion: Sequence[float],
    rollspeed: float,
    pitchspeed: float,
    yawspeed: float,
    lat: int,
    lon: int,
    alt: int,
    vx: int,
    vy: int,
    vz: int,
    ind_airspeed: int,
    true_airspeed: int,
    xacc: int,
    yacc: int,
    zacc: int,
) -> bytes:
    """HIL_STATE_QUATERNION (id 115) as a MAVLink 2 frame, byte for byte what pymavlink packs."""
    qw, qx, qy, qz = attitude_quaternion
    payload = _HIL_STATE_QUATERNION.pack(
        time_usec, qw, qx, qy, qz, rollspeed, pitchspeed, yawspeed, lat, lon, alt, vx, vy, vz,
        ind_airspeed, true_airspeed, xacc, yacc, zacc,
    )
    return pack_frame(HIL_STATE_QUATERNION_ID, HIL_STATE_QUATERNION_CRC_EXTRA, payload, seq, sysid, compid)


def encode_esc_status(
    seq: int,
    sysid: int,
    compid: int,
    index: int,
    time_usec: int,
    rpm: Sequence[int],
    voltage: Sequence[float],
    current: Sequence[float],
) -> bytes:
    """ESC_STATUS (id 291) as a MAVLink 2 frame (four ESCs from ``index``), as pymavlink packs it."""
    r0, r1, r2, r3 = rpm
    v0, v1, v2, v3 = voltage
    c0, c1, c2, c3 = current
    payload = _ESC_STATUS.pack(time_usec, r0, r1, r2, r3, v0, v1, v2, v3, c0, c1, c2, c3, index)
    return pack_frame(ESC_STATUS_ID, ESC_STATUS_CRC_EXTRA, payload, seq, sysid, compid)


def encode_battery_status(
    seq: int,
    sysid: int,
    compid: int,
    id: int,  # noqa: A002 - MAVLink's field name
    battery_function: int,
    type: int,  # noqa: A002 - MAVLink's field name
    temperature: int,
    voltages: Sequence[int],
    current_battery: int,
    current_consumed: int,
    energy_consumed: int,
    battery_remaining: int,
    time_remaining: int = 0,
    charge_state: int = 0,
    voltages_ext: Sequence[int] = (0, 0, 0, 0),
    mode: int = 0,
    fault_bitmask: int = 0,
) -> bytes:
    """BATTERY_STATUS (id 147) as a MAVLink 2 frame, as pymavlink packs it (extensions default to 0)."""
    payload = _BATTERY_STATUS.pack(
        current_consumed, energy_consumed, temperature, *voltages, current_battery, id, battery_function, type,
        battery_remaining, time_remaining, charge_state, *voltages_ext, mode, fault_bitmask,
    )
    return pack_frame(BATTERY_STATUS_ID, BATTERY_STATUS_CRC_EXTRA, payload, seq, sysid, compid)


class HilStateQuaternion(NamedTuple):
    """HIL_STATE_QUATERNION's fields by their MAVLink names (what ``parse_slow`` gives, as a tuple)."""

    time_usec: int
    attitude_quaternion: list
    rollspeed: float
    pitchspeed: float
    yawspeed: float
    lat: int
    lon: int
    alt: int
    vx: int
    vy: int
    vz: int
    ind_airspeed: int
    true_airspeed: int
    xacc: int
    yacc: int
    zacc: int


class EscStatus(NamedTuple):
    """ESC_STATUS's fields by their MAVLink names (what ``parse_slow`` gives, as a tuple)."""

    index: int
    time_usec: int
    rpm: list
    voltage: list
    current: list


def decode_hil_state_quaternion(payload: bytes) -> HilStateQuaternion:
    """HIL_STATE_QUATERNION from a (zero-padded) payload: the fields pymavlink reads, 5x cheaper."""
    if len(payload) < _HIL_STATE_QUATERNION.size:
        payload = bytes(payload) + bytes(_HIL_STATE_QUATERNION.size - len(payload))
    v = _HIL_STATE_QUATERNION.unpack_from(payload)
    return _new_tuple(HilStateQuaternion, (v[0], list(v[1:5])) + v[5:])  # HilStateQuaternion(...) without its __new__


def decode_esc_status(payload: bytes) -> EscStatus:
    """ESC_STATUS from a (zero-padded) payload: the fields pymavlink reads, 5x cheaper."""
    if len(payload) < _ESC_STATUS.size:
        payload = bytes(payload) + bytes(_ESC_STATUS.size - len(payload))
    v = _ESC_STATUS.unpack_from(payload)
    return _new_tuple(EscStatus, (v[13], v[0], list(v[1:5]), list(v[5:9]), list(v[9:13])))


class Frame(NamedTuple):
    """One complete frame with a valid CRC, as :meth:`FrameReader.frames` yields it."""

    msgid: int
    sysid: int
    compid: int
    payload: bytes  # zero-padded to the message's full length (all extensions)
    raw: bytes  # the frame exactly as received, signature included

    @property
    def signed(self) -> bool:
        """True for a MAVLink 2 frame carrying a (not yet checked) signature."""
        return self.raw[0] == MAGIC_V2 and bool(self.raw[2] & IFLAG_SIGNED)

    @property
    def seq(self) -> int:
        """The sender's packet sequence number."""
        return self.raw[4] if self.raw[0] == MAGIC_V2 else self.raw[2]

    @property
    def version(self) -> int:
        """1 or 2, the MAVLink wire version of the frame."""
        return 2 if self.raw[0] == MAGIC_V2 else 1


def message_table(mavlink_module) -> dict[int, tuple[int, int]]:
    """``{msgid: (crc_extra, full payload length)}`` for every message of a generated dialect module."""
    return {msgid: (cls.crc_extra, cls.unpacker.size) for msgid, cls in mavlink_module.mavlink_map.items()}


_default_table: dict[int, tuple[int, int]] | None = None


def _dialect_table() -> dict[int, tuple[int, int]]:
    global _default_table
    if _default_table is None:
        from protocol.dialect import mavlink

        _default_table = message_table(mavlink)
    return _default_table


class FrameReader:
    """Split a byte stream into MAVLink frames with a valid CRC.

    ``feed()`` bytes as they arrive, then iterate ``frames()``. Bytes that do not
    start a valid frame (garbage, corrupted frames, ids the table does not know)
    are skipped one at a time until the next 0xFD/0xFE, so the reader resynchronises
    on the first intact frame after any damage and never raises on bad input. A
    frame whose header is complete but whose body is still missing is held until
    more bytes arrive; the reader cannot tell it from a false start until then.

    Counters: ``frames_ok``, ``crc_errors`` (complete candidates whose CRC failed),
    ``bytes_dropped`` (every byte not returned inside a frame).

    ``messages`` maps msgid to (crc_extra, full payload length); by default it is
    the ARC dialect (common.xml plus ARC messages).
    """

    def __init__(self, messages: Mapping[int, tuple[int, int]] | None = None) -> None:
        self._table = _dialect_table() if messages is None else messages
        self._buf = bytearray()
        self.frames_ok = 0
        self.crc_errors = 0
        self.bytes_dropped = 0

    def feed(self, data: bytes) -> None:
        """Append received bytes."""
        self._buf += data

    @property
    def pending(self) -> int:
        """Bytes held, waiting for the rest of a frame."""
        return len(self._buf)

    def discard(self) -> int:
        """Drop the bytes held (the rest of a UDP datagram never comes); returns how many."""
        n = len(self._buf)
        if n:
            self._drop(n)
        return n

    def _drop(self, n: int) -> None:
        del self._buf[:n]
        self.bytes_dropped += n

    def frames(self) -> Iterator[Frame]:
        """Yield every complete, CRC-valid frame in the bytes fed so far."""
        buf = self._buf
        table = self._table
        crc16 = mcrf4xx
        new_frame = _new_tuple
        while buf:
            stx = buf[0]
            if stx == MAGIC_V2:
                if len(buf) < 10:
                    return
                plen, iflags = buf[1], buf[2]
                msgid = buf[7] | buf[8] << 8 | buf[9] << 16
                spec = table.get(msgid)
                if spec is None or iflags & ~IFLAG_SIGNED:
                    self._drop(1)
                    continue
                start = 10
                total = 12 + plen + (SIGNATURE_LEN if iflags else 0)
            elif stx == MAGIC_V1:
                if len(buf) < 6:
                    return
                plen, msgid = buf[1], buf[5]
                spec = table.get(msgid)
                if spec is None or plen > spec[1]:  # MAVLink 1 is never longer than the full payload
                    self._drop(1)
                    continue
                start = 6
                total = 8 + plen
            else:
                m = _NEXT_MAGIC.search(buf, 1)
                self._drop(m.start() if m else len(buf))
                continue

            if len(buf) < total:
                return
            end = start + plen
            crc_extra, full_len = spec
            # _crc, written out (per frame on both ends of the vehicle link)
            crc = crc16(buf[1:end])
            tmp = (crc_extra ^ crc) & 0xFF
            tmp = (tmp ^ (tmp << 4)) & 0xFF
            if ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF != buf[end] | buf[end + 1] << 8:
                self.crc_errors += 1
                self._drop(1)
                continue
            raw = bytes(buf[:total])
            payload = raw[start:end]
            if plen < full_len:
                payload += bytes(full_len - plen)
            if stx == MAGIC_V2:
                frame = new_frame(Frame, (msgid, buf[5], buf[6], payload, raw))
            else:
                frame = new_frame(Frame, (msgid, buf[3], buf[4], payload, raw))
            del buf[:total]
            self.frames_ok += 1
            yield frame


_slow_plans: dict = {}


def _slow_plan(msgid: int):
    """What pymavlink's ``MAVLink.decode`` works out per message type, worked out once."""
    from protocol.dialect import mavlink

    cls = mavlink.mavlink_map[msgid]
    lengths = cls.lengths
    fields = []
    for order in cls.orders:
        tip = sum(lengths[:order])
        fields.append((tip, lengths[order]))
    plan = (cls, cls.crc_extra, cls.unpacker, cls.unpacker.size, tuple(fields), mavlink)
    _slow_plans[msgid] = plan
    return plan


def parse_slow(msgid: int, payload: bytes, sysid: int = 0, compid: int = 0, seq: int = 0):
    """Decode any dialect message (e.g. a :class:`Frame`'s payload) into a pymavlink message object.

    The object is the one ``MAVLink.decode`` of the same frame (unsigned MAVLink 2) returns, every
    attribute included (``_msgbuf``, ``_payload``, ``_crc``, ``_header``); it is built directly,
    without pymavlink's second CRC pass and generic field loop (5x cheaper, tests compare the two
    for every message of the dialect). Raises ``KeyError`` for an id the dialect does not know.
    """
    plan = _slow_plans.get(msgid) or _slow_plan(msgid)
    cls, crc_extra, unpacker, size, fields, mavlink = plan
    frame = pack_frame(msgid, crc_extra, bytes(payload), seq, sysid, compid)
    mlen = frame[1]
    body = frame[10:10 + mlen]
    if mlen < size:
        body += bytes(size - mlen)
    t = unpacker.unpack(body[:size])
    values = []
    for tip, length in fields:
        field = t[tip]
        if length == 1 or isinstance(field, bytes):
            if isinstance(field, bytes):
                field = field.rstrip(b"\x00")
            values.append(field)
        else:
            values.append(list(t[tip:tip + length]))
    try:
        m = cls(*values)
    except Exception as exc:
        raise mavlink.MAVError(f"Unable to instantiate MAVLink message of type {cls} : {exc}") from exc
    msgbuf = bytearray(frame)
    m._signed = False
    m._msgbuf = msgbuf
    m._payload = msgbuf[6:-2]
    m._crc = frame[-2] | frame[-1] << 8
    m._header = mavlink.MAVLink_header(msgid, 0, 0, mlen, seq & 0xFF, sysid, compid)
    return m
