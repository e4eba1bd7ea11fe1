"""Lean MAVLink 2 codec for the two messages of the 1 kHz lockstep loop.

The vehicle link carries one HIL_SENSOR (simulator -> autopilot) and one
HIL_ACTUATOR_CONTROLS (autopilot -> simulator) per step. pymavlink spends about
13 us packing and 23 us parsing each of them (ARCHITECTURE.md, sec. 5), which caps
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
    "decode_hil_actuator_controls",
    "decode_hil_sensor",
    "encode_hil_actuator_controls",
    "encode_hil_sensor",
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

# Payloads in wire order (fields sorted by type size, extensions last).
# HIL_ACTUATOR_CONTROLS: time_usec u64, flags u64, controls f32[16], mode u8.
_HIL_ACTUATOR_CONTROLS = struct.Struct("<QQ16fB")
# HIL_SENSOR: time_usec u64, 13 x f32, fields_updated u32, id u8 (extension).
_HIL_SENSOR = struct.Struct("<Q13fIB")
# The nine header bytes the CRC covers (everything after the magic byte).
_HEADER_V2 = struct.Struct("<BBBBBBHB")
_CRC = struct.Struct("<H")
_MAGIC_V2_BYTE = b"\xfd"
_NEXT_MAGIC = re.compile(b"[\xfd\xfe]")
_ZERO_CONTROLS = (0.0,) * 16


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

    def _drop(self, n: int) -> None:
        del self._buf[:n]
        self.bytes_dropped += n

    def frames(self) -> Iterator[Frame]:
        """Yield every complete, CRC-valid frame in the bytes fed so far."""
        buf = self._buf
        table = self._table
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
            if _crc(buf[1:end], crc_extra) != buf[end] | buf[end + 1] << 8:
                self.crc_errors += 1
                self._drop(1)
                continue
            raw = bytes(buf[:total])
            payload = raw[start:end]
            if plen < full_len:
                payload += bytes(full_len - plen)
            sysid, compid = (buf[5], buf[6]) if stx == MAGIC_V2 else (buf[3], buf[4])
            del buf[:total]
            self.frames_ok += 1
            yield Frame(msgid, sysid, compid, payload, raw)


_slow_mav = None


def parse_slow(msgid: int, payload: bytes, sysid: int = 0, compid: int = 0, seq: int = 0):
    """Decode any dialect message (e.g. a :class:`Frame`'s payload) into a pymavlink message object.

    Costs what pymavlink costs; meant for everything but the two hot messages.
    Raises ``KeyError`` for an id the dialect does not know.
    """
    global _slow_mav
    from protocol.dialect import mavlink, new_mav

    if _slow_mav is None:
        _slow_mav = new_mav(0, 0)
    cls = mavlink.mavlink_map[msgid]
    frame = pack_frame(msgid, cls.crc_extra, bytes(payload), seq, sysid, compid)
    return _slow_mav.decode(bytearray(frame))
