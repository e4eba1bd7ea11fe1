"""The telemetry scheduler fits the link: stream budgets, token buckets, SET_MESSAGE_INTERVAL; and the FTP NAK."""
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.node.telemetry import STREAMS_FAST, STREAMS_SERIAL
from protocol import ftp
from protocol.dialect import mavlink
from protocol.telemetry import STREAM_SHARE, StreamSpec, TelemetryScheduler, TokenBucket, frame_bytes, serial_capacity


def test_frame_sizes_are_mavlink2_header_payload_crc_and_signature():
    assert frame_bytes(mavlink.MAVLINK_MSG_ID_HEARTBEAT) == 10 + 9 + 2
    assert frame_bytes(mavlink.MAVLINK_MSG_ID_HEARTBEAT, signed=True) == 10 + 9 + 2 + 13
    assert serial_capacity(57600) == 5760.0


@pytest.mark.parametrize("signed", [False, True])
@pytest.mark.parametrize("baud", [57600, 19200, 9600])
def test_serial_profile_fits_under_half_the_capacity(baud, signed):
    sched = TelemetryScheduler(STREAMS_SERIAL, serial_capacity(baud), signed=signed)
    assert sched.bytes_per_second() <= STREAM_SHARE * serial_capacity(baud)
    assert sched.periods["HEARTBEAT"] == 1.0  # never slowed
    if baud == 57600:
        assert sched.periods == {n: s.period for n, s in STREAMS_SERIAL.items()}  # fits as specified


def test_udp_rates_are_higher_than_serial():
    fast = TelemetryScheduler(STREAMS_FAST, None)
    slow = TelemetryScheduler(STREAMS_SERIAL, serial_capacity(57600))
    assert fast.bytes_per_second() > slow.bytes_per_second()
    assert all(fast.periods[n] <= slow.periods[n] for n in fast.periods)
    assert fast.admit("ARC_RATE_LOOP", 0.0)  # unbounded: always


def test_streams_come_due_at_their_periods_in_vehicle_time():
    sched = TelemetryScheduler({"A": StreamSpec(0, 0.1), "B": StreamSpec(1, 0.25), "C": StreamSpec(30, 0.0)})
    seen = {"A": 0, "B": 0, "C": 0}
    for k in range(1000):  # 1 s at 1 kHz
        for name in sched.due(k * 1e-3):
            seen[name] += 1
    assert seen == {"A": 10, "B": 4, "C": 0}


def test_set_message_interval_semantics():
    sched = TelemetryScheduler(STREAMS_SERIAL, serial_capacity(57600))
    att = mavlink.MAVLINK_MSG_ID_ATTITUDE
    assert sched.set_interval(att, 500_000) == (True, "")
    assert sched.interval_us(att) == 500_000
    assert sched.set_interval(att, -1)[0] and sched.interval_us(att) == -1   # off
    assert sched.set_interval(att, 0)[0] and sched.interval_us(att) == 200_000  # default
    ok, reason = sched.set_interval(mavlink.MAVLINK_MSG_ID_ARC_RATE_LOOP, 1000)  # 1 kHz on a radio
    assert not ok and "budget" in reason
    ok, reason = sched.set_interval(mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, 100_000)
    assert not ok and "GPS_RAW_INT: not a telemetry stream" in reason
    assert not sched.set_interval(att, -5)[0]
    assert sched.interval_us(mavlink.MAVLINK_MSG_ID_GPS_RAW_INT) is None
    # on UDP the same 1 kHz request fits
    assert TelemetryScheduler(STREAMS_FAST, None).set_interval(mavlink.MAVLINK_MSG_ID_ARC_RATE_LOOP, 1000)[0]


@settings(max_examples=200, deadline=None)
@given(rate=st.floats(10, 1e5), burst=st.floats(100, 1e4),
       requests=st.lists(st.tuples(st.floats(0, 0.2), st.integers(1, 300), st.booleans()), max_size=200))
def test_token_bucket_never_spends_more_than_rate_times_time_plus_two_bursts(rate, burst, requests):
    bucket = TokenBucket(rate, burst)
    now = 0.0
    for gap, n, force in requests:
        now += gap
        bucket.take(n, now, force=force)
    # the burst it starts with, what accrued, and what forced answers may borrow
    assert bucket.spent <= burst + rate * now + burst + 1e-6


def _ftp_request(opcode, seq=7, session=0, target=(1, 1)):
    body = struct.pack("<HBBBBBBI", seq, session, opcode, 0, 0, 0, 0, 0) + bytes(239)
    msg = mavlink.MAVLink_file_transfer_protocol_message(0, target[0], target[1], list(body))
    msg._header = mavlink.MAVLink_header(110, srcSystem=255, srcComponent=190)
    return msg


@pytest.mark.parametrize("opcode, reply, error", [(ftp.OP_OPEN_FILE_RO, ftp.OP_NAK, ftp.ERR_FILE_NOT_FOUND),
                                                  (3, ftp.OP_NAK, ftp.ERR_UNKNOWN_COMMAND),  # ListDirectory
                                                  (ftp.OP_TERMINATE_SESSION, ftp.OP_ACK, None)])
def test_ftp_requests_are_answered_at_once(opcode, reply, error):
    answer = ftp.answer(_ftp_request(opcode), 1, 1)
    seq, _session, op, size, req, *_ = struct.unpack_from("<HBBBBBBI", bytes(answer.payload))
    assert (answer.target_system, answer.target_component) == (255, 190)
    assert (seq, op, req) == (8, reply, opcode)
    assert (bytes(answer.payload)[12] if size else None) == error
    assert ftp.answer(_ftp_request(opcode, target=(2, 1)), 1, 1) is None  # not for us
