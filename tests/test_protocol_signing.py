"""MAVLink 2 signing: keys as MAVProxy makes them, the accept policy, replay and forgery, over real UDP."""
import importlib
import hashlib
import os
import stat
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import hil_codec
from protocol.dialect import mavlink
from protocol.links import open_link
from protocol.signing import (
    KEY_LEN,
    SENSITIVE_IDS,
    SigningError,
    SigningGuard,
    attach,
    key_from_passphrase,
    load_key_file,
    resolve_key,
    sensitive_only,
    write_key_file,
)

KEY = key_from_passphrase("arc test passphrase")


def test_passphrase_key_is_mavproxys():
    mp_signing = importlib.import_module("MAVProxy.modules.mavproxy_signing")  # a dependency of the test extra: fail, never skip
    # MAVProxy's own derivation (it does not use its instance)
    assert key_from_passphrase("hello world") == mp_signing.SigningModule.passphrase_to_key(None, "hello world")
    assert key_from_passphrase("hello world") == hashlib.sha256(b"hello world").digest()
    assert len(KEY) == KEY_LEN


def test_key_files_raw_and_hex_and_refusals(tmp_path):
    raw = tmp_path / "raw.key"
    write_key_file(raw, KEY)
    assert load_key_file(raw) == KEY
    assert stat.S_IMODE(os.stat(raw).st_mode) == 0o600  # owner only
    hexfile = tmp_path / "hex.key"
    hexfile.write_text(KEY.hex().upper() + "\n")
    assert load_key_file(hexfile) == KEY
    for bad in (b"short", KEY + b"x", b"zz" * 32):
        (tmp_path / "bad.key").write_bytes(bad)
        with pytest.raises(SigningError, match="32 raw bytes or 64 hex digits"):
            load_key_file(tmp_path / "bad.key")
    with pytest.raises(SigningError, match="cannot read"):
        load_key_file(tmp_path / "missing.key")
    with pytest.raises(SigningError, match="not both"):
        resolve_key(raw, "pass")
    assert resolve_key() is None
    assert resolve_key(passphrase="x") == key_from_passphrase("x")


def test_sensitive_messages_are_the_ones_that_change_the_vehicle():
    names = {mavlink.mavlink_map[i].msgname for i in SENSITIVE_IDS}
    assert {"PARAM_SET", "COMMAND_LONG", "COMMAND_INT", "SETUP_SIGNING", "SET_ATTITUDE_TARGET",
            "SET_POSITION_TARGET_LOCAL_NED", "SET_MODE"} <= names
    assert not names & {"HEARTBEAT", "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "RADIO_STATUS"}
    every_set = {cls.msgname for cls in mavlink.mavlink_map.values() if cls.msgname.startswith("SET_")}
    assert every_set <= names


class Pair:
    """A vehicle end (udpin, the onboard's policy) and GCS ends with chosen keys, over loopback UDP."""

    def __init__(self, vehicle_key=KEY):
        self.vehicle = open_link("udpin:127.0.0.1:0", 1, 1, signing_key=vehicle_key, accept_unsigned=sensitive_only)
        self.port = self.vehicle.port.getsockname()[1]
        self.links = [self.vehicle]

    def gcs(self, key, compid=190):
        link = open_link(f"udpout:127.0.0.1:{self.port}", 255, compid, signing_key=key)
        self.links.append(link)
        return link

    def received(self, timeout=0.3):
        out = []
        while (m := self.vehicle.recv_match(blocking=True, timeout=timeout)) is not None:
            out.append(m)
        return out

    def close(self):
        for link in self.links:
            link.close()


@pytest.fixture
def pair():
    p = Pair()
    yield p
    p.close()


def test_a_good_key_works_both_ways(pair):
    gcs = pair.gcs(KEY)
    gcs.mav.param_set_send(1, 1, b"ARC_GAMMA", 2.0, mavlink.MAV_PARAM_TYPE_REAL32)
    got = [m for m in pair.received() if m.get_type() == "PARAM_SET"]
    assert len(got) == 1 and got[0].param_value == 2.0
    assert pair.vehicle.signing_guard.good == 1 and pair.vehicle.signing_guard.rejected == 0
    # and back: the vehicle's frames are signed, and verified by the GCS
    pair.vehicle.mav.param_value_send(b"ARC_GAMMA", 2.0, mavlink.MAV_PARAM_TYPE_REAL32, 1, 0)
    reply = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=2)
    assert reply is not None and reply.param_value == 2.0
    assert gcs.signing_guard.good == 1
    assert reply.get_msgbuf()[2] & hil_codec.IFLAG_SIGNED


def test_unsigned_and_wrongly_keyed_changes_are_dropped_and_counted_reads_pass(pair):
    unsigned, wrong = pair.gcs(None, 191), pair.gcs(key_from_passphrase("not the key"), 192)
    for link in (unsigned, wrong):
        link.mav.param_set_send(1, 1, b"ARC_GAMMA", 9.0, mavlink.MAV_PARAM_TYPE_REAL32)
        link.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        link.mav.set_attitude_target_send(0, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5)
        link.mav.param_request_list_send(1, 1)
        link.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    got = [(m.get_type(), m.get_srcComponent()) for m in pair.received() if m.get_type() != "BAD_DATA"]
    # only the read-only traffic got through, from both
    assert sorted(got) == sorted([("PARAM_REQUEST_LIST", 191), ("HEARTBEAT", 191),
                                  ("PARAM_REQUEST_LIST", 192), ("HEARTBEAT", 192)])
    c = pair.vehicle.signing_guard.counters()
    assert (c["rejected"], c["unsigned"], c["bad_signature"]) == (6, 3, 3)


def test_a_replayed_frame_is_rejected(pair):
    gcs = pair.gcs(KEY)
    sniffed = []
    gcs.mav.set_send_callback(lambda msg: sniffed.append(bytes(msg.get_msgbuf())))
    gcs.mav.param_set_send(1, 1, b"ARC_GAMMA", 3.0, mavlink.MAV_PARAM_TYPE_REAL32)
    gcs.mav.param_set_send(1, 1, b"ARC_GAMMA", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert [m.param_value for m in pair.received() if m.get_type() == "PARAM_SET"] == [3.0, 1.0]
    # an attacker plays the first frame back, from another socket
    gcs.port.sendto(sniffed[0], ("127.0.0.1", pair.port))
    assert [m for m in pair.received() if m.get_type() == "PARAM_SET"] == []
    assert pair.vehicle.signing_guard.replayed == 1


def test_a_recording_from_long_ago_is_rejected_as_a_new_stream(pair):
    old = open_link(f"udpout:127.0.0.1:{pair.port}", 255, 193)
    attach(old, KEY, initial_timestamp=1000)  # a key-holder's frame recorded in 2015
    pair.links.append(old)
    old.mav.param_set_send(1, 1, b"ARC_GAMMA", 7.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert [m for m in pair.received() if m.get_type() == "PARAM_SET"] == []
    assert pair.vehicle.signing_guard.replayed == 1


def test_a_forged_future_timestamp_does_not_lock_out_the_key_holder(pair):
    # pymavlink's own check records the timestamp before the signature: one forged frame stamped
    # far in the future would make every real frame look "old". Ours checks the signature first.
    gcs = pair.gcs(KEY)
    forger = open_link(f"udpout:127.0.0.1:{pair.port}", 255, 190)  # same stream id as the GCS
    attach(forger, key_from_passphrase("forged"), initial_timestamp=2**47)
    pair.links.append(forger)
    forger.mav.param_set_send(1, 1, b"ARC_GAMMA", 66.0, mavlink.MAV_PARAM_TYPE_REAL32)
    gcs.mav.param_set_send(1, 1, b"ARC_GAMMA", 2.5, mavlink.MAV_PARAM_TYPE_REAL32)
    assert [m.param_value for m in pair.received() if m.get_type() == "PARAM_SET"] == [2.5]


def _signed_frame(value=2.0) -> bytes:
    mav = mavlink.MAVLink(None, 255, 190)
    attach(mav, KEY)
    return bytes(mav.param_set_encode(1, 1, b"ARC_GAMMA", value, 9).pack(mav))


@settings(max_examples=300, deadline=None)
@given(bit=st.integers(min_value=8, max_value=8 * len(_signed_frame()) - 1))
def test_no_single_bit_flip_of_a_signed_frame_is_accepted(bit):
    frame = bytearray(_signed_frame())
    frame[bit // 8] ^= 1 << (bit % 8)
    mav = mavlink.MAVLink(None, 1, 1)
    guard = attach(mav, KEY, accept_unsigned=sensitive_only)
    mav.robust_parsing = True
    msgs = mav.parse_buffer(bytes(frame)) or []
    # the flip breaks the CRC, the header or the signature: never a PARAM_SET that verifies
    assert not [m for m in msgs if m.get_type() == "PARAM_SET"]
    assert guard.good == 0


def test_guard_keeps_its_own_clock_ahead_of_what_it_accepted():
    mav = mavlink.MAVLink(None, 1, 1)
    attach(mav, KEY, accept_unsigned=sensitive_only, initial_timestamp=5)
    sender = mavlink.MAVLink(None, 255, 190)
    attach(sender, KEY, initial_timestamp=10**12)
    mav.robust_parsing = True
    (msg,) = mav.parse_buffer(bytes(sender.param_set_encode(1, 1, b"ARC_K", 1.0, 9).pack(sender)))
    assert msg.get_type() == "PARAM_SET"
    assert mav.signing.timestamp >= 10**12  # our next frames are stamped after the newest we saw
    assert isinstance(mav.signing_guard, SigningGuard) and mav.signing_guard.good == 1


def test_signing_timestamp_is_ten_microsecond_units_since_2015():
    from protocol.signing import signing_timestamp

    assert signing_timestamp(1420070400 + 1.0) == 100_000
    assert abs(signing_timestamp() - (time.time() - 1420070400) * 1e5) < 1e5
