"""The hot path's extra fast codec paths against pymavlink: same bytes, same objects.

The simulator's low-rate messages (HIL_STATE_QUATERNION, ESC_STATUS, BATTERY_STATUS) are packed
by ``protocol.hil_codec`` instead of pymavlink's generic pack, and ``parse_slow`` builds the
pymavlink message directly instead of through ``MAVLink.decode``: both must give exactly what
pymavlink gives, frame for frame (CRC included) and attribute for attribute.
"""
import math
import random
import struct

from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import hil_codec as codec
from protocol.dialect import mavlink, new_mav

SETTINGS = settings(derandomize=True, deadline=None, max_examples=200)

u8 = st.integers(0, 255)
i8 = st.integers(-128, 127)
u16 = st.integers(0, 2**16 - 1)
i16 = st.integers(-(2**15), 2**15 - 1)
i32 = st.integers(-(2**31), 2**31 - 1)
u32 = st.integers(0, 2**32 - 1)
u64 = st.integers(0, 2**64 - 1)
f32 = st.floats(width=32)


def ref_pack(msg, seq, sysid, compid) -> bytes:
    mav = new_mav(sysid, compid)
    mav.seq = seq
    return msg.pack(mav)


@SETTINGS
@given(u8, st.integers(1, 255), u8, u64, st.lists(f32, min_size=4, max_size=4), st.lists(f32, min_size=3, max_size=3),
       st.lists(i32, min_size=3, max_size=3), st.lists(i16, min_size=3, max_size=3), st.lists(u16, min_size=2, max_size=2),
       st.lists(i16, min_size=3, max_size=3))
def test_hil_state_quaternion_frame_equals_pymavlink(seq, sysid, compid, t, q, rates, lla, vel, airspeed, acc):
    msg = mavlink.MAVLink_hil_state_quaternion_message(t, q, *rates, *lla, *vel, *airspeed, *acc)
    assert codec.encode_hil_state_quaternion(seq, sysid, compid, t, q, *rates, *lla, *vel, *airspeed, *acc) == \
        ref_pack(msg, seq, sysid, compid)


@SETTINGS
@given(u8, st.integers(1, 255), u8, u8, u64, st.lists(i32, min_size=4, max_size=4),
       st.lists(f32, min_size=4, max_size=4), st.lists(f32, min_size=4, max_size=4))
def test_esc_status_frame_equals_pymavlink(seq, sysid, compid, index, t, rpm, voltage, current):
    msg = mavlink.MAVLink_esc_status_message(index, t, rpm, voltage, current)
    assert codec.encode_esc_status(seq, sysid, compid, index, t, rpm, voltage, current) == ref_pack(msg, seq, sysid, compid)


@SETTINGS
@given(u8, st.integers(1, 255), u8, u8, u8, u8, i16, st.lists(u16, min_size=10, max_size=10), i16, i32, i32, i8,
       st.one_of(st.none(), st.tuples(i32, u8, st.lists(u16, min_size=4, max_size=4), u8, u32)))
def test_battery_status_frame_equals_pymavlink(seq, sysid, compid, bid, function, btype, temp, volts, current,
                                               consumed, energy, remaining, ext):
    args = (bid, function, btype, temp, volts, current, consumed, energy, remaining)
    msg = mavlink.MAVLink_battery_status_message(*args, *(ext or ()))
    assert codec.encode_battery_status(seq, sysid, compid, *args, *(ext or ())) == ref_pack(msg, seq, sysid, compid)


def test_battery_status_all_zero_extensions_are_trimmed_like_pymavlink():
    args = (0, 0, 0, 2500, [11100] + [65535] * 9, 120, -1, -1, 1)
    frame = codec.encode_battery_status(3, 1, 51, *args)
    assert frame == ref_pack(mavlink.MAVLink_battery_status_message(*args), 3, 1, 51)
    assert frame[1] < codec._BATTERY_STATUS.size  # the zero extensions are not on the wire


# ---------------------------------------------------------------- parse_slow

def reference_parse_slow(msgid, payload, sysid=0, compid=0, seq=0):
    """The straightforward implementation: frame the payload and let pymavlink decode it."""
    cls = mavlink.mavlink_map[msgid]
    frame = codec.pack_frame(msgid, cls.crc_extra, bytes(payload), seq, sysid, compid)
    return new_mav(0, 0).decode(bytearray(frame))


def same(a, b) -> bool:
    """Equality that counts NaN equal to NaN (random payload bytes make NaN floats)."""
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and a == b


def assert_same_message(fast, ref):
    assert type(fast) is type(ref)
    assert fast.get_type() == ref.get_type()
    assert set(vars(fast)) == set(vars(ref))
    for name, value in vars(ref).items():
        if name == "_header":
            assert vars(fast._header) == vars(value)
        else:
            assert same(getattr(fast, name), value), name


def test_parse_slow_builds_what_pymavlink_decode_builds_for_every_message():
    rnd = random.Random(7)
    for msgid, cls in sorted(mavlink.mavlink_map.items()):
        size = cls.unpacker.size
        payloads = [bytes(size), bytes(rnd.getrandbits(8) for _ in range(size))]
        # a payload whose tail is zero (trimmed on the wire), and one given short (as MAVLink 2 sends it)
        tail = bytes(rnd.getrandbits(8) for _ in range(max(1, size // 2)))
        payloads += [tail + bytes(size - len(tail)), tail]
        for payload in payloads:
            ids = (rnd.randrange(256), rnd.randrange(256), rnd.randrange(256))
            assert_same_message(codec.parse_slow(msgid, payload, *ids), reference_parse_slow(msgid, payload, *ids))


def test_parse_slow_of_the_simulators_messages_reads_the_encoded_fields():
    frame = codec.encode_esc_status(9, 1, 51, 4, 123456, [2817, -5, 0, 99999], [11.1, 0, 0, 0], [1.5, 0, 0, 0])
    reader = codec.FrameReader()
    reader.feed(frame)
    (f,) = reader.frames()
    msg = codec.parse_slow(f.msgid, f.payload, f.sysid, f.compid, f.seq)
    assert (msg.index, msg.time_usec, msg.rpm) == (4, 123456, [2817, -5, 0, 99999])
    assert msg.voltage[0] == struct.unpack("<f", struct.pack("<f", 11.1))[0]
    assert msg.get_srcSystem() == 1 and msg.get_srcComponent() == 51 and msg.get_seq() == 9
    assert bytes(msg.get_msgbuf()) == frame


def test_parse_slow_unknown_id_is_a_key_error():
    try:
        codec.parse_slow(0xABCDE, b"\x00")
    except KeyError:
        return
    raise AssertionError("an unknown id was decoded")


@SETTINGS
@given(u64, st.lists(f32, min_size=4, max_size=4), st.lists(f32, min_size=3, max_size=3),
       st.lists(i32, min_size=3, max_size=3), st.lists(i16, min_size=3, max_size=3), st.lists(u16, min_size=2, max_size=2),
       st.lists(i16, min_size=3, max_size=3))
def test_lean_hil_state_quaternion_decoder_reads_what_pymavlink_reads(t, q, rates, lla, vel, airspeed, acc):
    frame = codec.encode_hil_state_quaternion(5, 1, 51, t, q, *rates, *lla, *vel, *airspeed, *acc)
    msg = codec.parse_slow(codec.HIL_STATE_QUATERNION_ID, frame[10:-2])
    lean = codec.decode_hil_state_quaternion(frame[10:-2])
    assert all(same(getattr(lean, name), getattr(msg, name)) for name in msg.fieldnames)
    assert lean._fields == tuple(msg.fieldnames)


@SETTINGS
@given(u8, u64, st.lists(i32, min_size=4, max_size=4), st.lists(f32, min_size=4, max_size=4), st.lists(f32, min_size=4, max_size=4))
def test_lean_esc_status_decoder_reads_what_pymavlink_reads(index, t, rpm, voltage, current):
    frame = codec.encode_esc_status(5, 1, 51, index, t, rpm, voltage, current)
    msg = codec.parse_slow(codec.ESC_STATUS_ID, frame[10:-2])
    lean = codec.decode_esc_status(frame[10:-2])
    assert all(same(getattr(lean, name), getattr(msg, name)) for name in msg.fieldnames)
    assert lean._fields == tuple(msg.fieldnames)
