"""The lean codec against pymavlink: same bytes, same fields, and a reader that survives damage."""
import random
import struct

from fastcrc.crc16 import mcrf4xx
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as ref
from pymavlink.generator.mavcrc import x25crc_slow

from protocol import hil_codec as codec

SETTINGS = settings(derandomize=True, deadline=None, max_examples=300)

u8 = st.integers(0, 255)
u32 = st.integers(0, 2**32 - 1)
u64 = st.integers(0, 2**64 - 1)
f32 = st.floats(width=32)  # includes nan and +-inf: the bytes must still agree
f32_finite = st.floats(width=32, allow_nan=False)


def ref_pack(msg, seq, sysid, compid, *, v1=False, key=None):
    """pymavlink's own frame for ``msg``."""
    mav = ref.MAVLink(None, sysid, compid)
    mav.seq = seq
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = 123456
    return msg.pack(mav, force_mavlink1=v1)


@SETTINGS
@given(st.binary(max_size=300))
def test_fastcrc_mcrf4xx_is_mavlinks_x25_crc(data):
    assert mcrf4xx(data) == x25crc_slow(data).crc


@SETTINGS
@given(u8, st.integers(1, 255), u8, u64, st.lists(f32, min_size=0, max_size=16), u8, u64)
def test_hil_actuator_controls_frame_equals_pymavlink(seq, sysid, compid, t, controls, mode, flags):
    padded = controls + [0.0] * (16 - len(controls))
    expected = ref_pack(ref.MAVLink_hil_actuator_controls_message(t, padded, mode, flags), seq, sysid, compid)
    assert codec.encode_hil_actuator_controls(seq, sysid, compid, t, controls, mode, flags) == expected


@SETTINGS
@given(u8, st.integers(1, 255), u8, u64, st.lists(f32, min_size=13, max_size=13), u32, u8)
def test_hil_sensor_frame_equals_pymavlink(seq, sysid, compid, t, values, fields_updated, sensor_id):
    expected = ref_pack(ref.MAVLink_hil_sensor_message(t, *values, fields_updated, sensor_id), seq, sysid, compid)
    assert codec.encode_hil_sensor(seq, sysid, compid, t, *values, fields_updated, sensor_id) == expected


def test_all_zero_payload_keeps_one_byte_like_pymavlink():
    expected = ref_pack(ref.MAVLink_hil_sensor_message(0, *[0.0] * 13, 0, 0), 0, 1, 1)
    frame = codec.encode_hil_sensor(0, 1, 1, 0, *[0.0] * 13, 0)
    assert frame == expected
    assert frame[1] == 1  # payload length


def test_more_than_16_controls_is_an_error():
    try:
        codec.encode_hil_actuator_controls(0, 1, 1, 0, [0.0] * 17, 0, 0)
    except ValueError:
        return
    raise AssertionError("17 controls were accepted")


@SETTINGS
@given(u64, st.lists(f32_finite, min_size=16, max_size=16), u8, u64)
def test_hil_actuator_controls_round_trip(t, controls, mode, flags):
    frame = codec.encode_hil_actuator_controls(7, 1, 1, t, controls, mode, flags)
    payload = frame[10:-2]  # as on the wire: truncated
    assert codec.decode_hil_actuator_controls(payload) == (t, tuple(controls), mode, flags)


@SETTINGS
@given(u64, st.lists(f32_finite, min_size=13, max_size=13), u32, u8)
def test_hil_sensor_round_trip(t, values, fields_updated, sensor_id):
    fields = (t, *values, fields_updated, sensor_id)
    frame = codec.encode_hil_sensor(7, 1, 1, *fields)
    assert codec.decode_hil_sensor(frame[10:-2]) == fields


def ref_fields(frame: bytes) -> tuple:
    """The fields pymavlink's parser reads from ``frame``, in declaration order."""
    msg = ref.MAVLink(None).decode(bytearray(frame))
    return tuple(getattr(msg, n) for n in msg.fieldnames)


def test_decoders_agree_with_pymavlink_parser():
    # GIVEN frames from pymavlink's encoder
    mav = ref.MAVLink(None, 1, 1)
    sensor = ref.MAVLink_hil_sensor_message(1234, 0.5, -0.25, -9.81, 0.1, 0.2, 0.3, 0.2, 0.0, 0.4, 1013.25, 0.0, 12.5, 21.0, 0x1FFF, 2)
    act = ref.MAVLink_hil_actuator_controls_message(99, [0.5, 0.1, 0.7, 1.0] + [0.0] * 12, 129, 1)
    sensor_frame, act_frame = sensor.pack(mav), act.pack(mav)
    reader = codec.FrameReader()
    reader.feed(sensor_frame + act_frame)
    # WHEN our reader and decoders take them apart
    f_sensor, f_act = reader.frames()
    # THEN the fields are the ones pymavlink reads
    assert codec.decode_hil_sensor(f_sensor.payload) == ref_fields(sensor_frame)
    t, controls, mode, flags = ref_fields(act_frame)
    assert codec.decode_hil_actuator_controls(f_act.payload) == (t, tuple(controls), mode, flags)


# ---------------------------------------------------------------- FrameReader

def sample_frame(kind, rnd: random.Random) -> bytes:
    """One valid frame of a few shapes: v2 hot messages, v2 other, v1, signed."""
    seq, sysid, compid = rnd.randrange(256), rnd.randrange(1, 256), rnd.randrange(256)
    if kind == "sensor":
        return codec.encode_hil_sensor(seq, sysid, compid, rnd.getrandbits(64), *[rnd.uniform(-9, 9) for _ in range(13)], rnd.getrandbits(32))
    if kind == "controls":
        return codec.encode_hil_actuator_controls(seq, sysid, compid, rnd.getrandbits(64), [rnd.random() for _ in range(rnd.randrange(17))], 0, 1)
    if kind == "heartbeat":
        return ref_pack(ref.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3), seq, sysid, compid)
    if kind == "attitude_v1":
        return ref_pack(ref.MAVLink_attitude_message(rnd.getrandbits(32), 0.1, 0.2, 0.3, 0.0, 0.0, 0.0), seq, sysid, compid, v1=True)
    if kind == "statustext_signed":
        return ref_pack(ref.MAVLink_statustext_message(4, b"adapting", 0, 0), seq, sysid, compid, key=bytes(range(32)))
    raise ValueError(kind)


KINDS = ["sensor", "controls", "heartbeat", "attitude_v1", "statustext_signed"]
# A reader can't tell a false start (a stray 0xFD in garbage claiming up to 255+25 bytes)
# from a frame still arriving; this many more bytes of line noise settle every such case.
SETTLE = bytes(300)


def read_all(chunks):
    reader = codec.FrameReader()
    out = []
    for chunk in chunks:
        reader.feed(chunk)
        out.extend(reader.frames())
    return reader, out


@settings(derandomize=True, deadline=None, max_examples=200)
@given(
    st.lists(
        st.tuples(st.sampled_from(KINDS), st.binary(max_size=40), st.booleans(), st.integers(0, 2**31)),
        min_size=1,
        max_size=12,
    ),
    st.lists(st.integers(0, 5000), max_size=20),
)
def test_reader_returns_exactly_the_intact_frames(segments, cuts):
    # GIVEN frames with garbage between them, some with a flipped bit
    rnd = random.Random(0)
    stream = bytearray()
    intact = []
    for kind, garbage, corrupt, where in segments:
        frame = bytearray(sample_frame(kind, rnd))
        stream += garbage
        if corrupt:
            # anywhere the CRC covers (the signature is the signing layer's business)
            covered = len(frame) - (codec.SIGNATURE_LEN if kind.endswith("signed") else 0)
            frame[where % covered] ^= 1 << (where % 8)
        else:
            intact.append(bytes(frame))
        stream += frame
    stream += SETTLE
    # WHEN it arrives in arbitrary pieces
    bounds = sorted({c % (len(stream) + 1) for c in cuts} | {0, len(stream)})
    chunks = [bytes(stream[a:b]) for a, b in zip(bounds, bounds[1:])]
    reader, frames = read_all(chunks)
    # THEN exactly the intact frames come out, in order, and every other byte is accounted as dropped
    assert [f.raw for f in frames] == intact
    assert reader.pending == 0
    assert reader.bytes_dropped == len(stream) - sum(map(len, intact))
    assert reader.frames_ok == len(intact)


def test_reader_exposes_header_fields_and_signature():
    rnd = random.Random(1)
    signed = sample_frame("statustext_signed", rnd)
    v1 = sample_frame("attitude_v1", rnd)
    _, (f_signed, f_v1) = read_all([signed + v1])
    assert f_signed.signed and f_signed.raw == signed and len(signed) == 12 + signed[1] + 13
    assert (f_signed.msgid, f_signed.sysid, f_signed.compid, f_signed.seq) == (253, signed[5], signed[6], signed[4])
    assert not f_v1.signed and f_v1.version == 1
    assert (f_v1.msgid, f_v1.sysid, f_v1.compid, f_v1.seq) == (30, v1[3], v1[4], v1[2])
    assert len(f_v1.payload) == ref.MAVLink_attitude_message.unpacker.size


def test_reader_counts_crc_errors_and_resyncs():
    good = codec.encode_hil_sensor(1, 1, 1, 5, *[1.0] * 13, 3)
    bad = bytearray(good)
    bad[-1] ^= 0xFF
    reader, frames = read_all([b"\x00\xfe\xfd junk" + bytes(bad) + good + SETTLE])
    assert [f.raw for f in frames] == [good]
    assert reader.crc_errors >= 1


def test_reader_drops_ids_it_does_not_know():
    unknown = codec.pack_frame(45999, 0, b"\x01\x02", 0, 1, 1)
    good = codec.encode_hil_sensor(1, 1, 1, 5, *[1.0] * 13, 3)
    reader, frames = read_all([unknown + good])
    assert [f.raw for f in frames] == [good]
    assert reader.bytes_dropped == len(unknown)


def test_reader_payload_is_zero_padded_to_full_length():
    frame = codec.encode_hil_actuator_controls(0, 1, 1, 1, [0.5], 0, 0)
    _, (f,) = read_all([frame])
    assert len(frame) < 12 + 81
    assert f.payload == struct.pack("<QQ16fB", 1, 0, 0.5, *[0.0] * 15, 0)


def test_parse_slow_gives_the_pymavlink_message():
    msg = ref.MAVLink_attitude_message(4242, 0.1, -0.2, 0.3, 1.0, -2.0, 3.0)
    _, (f,) = read_all([ref_pack(msg, 9, 3, 4)])
    parsed = codec.parse_slow(f.msgid, f.payload, f.sysid, f.compid, f.seq)
    assert parsed.get_type() == "ATTITUDE"
    assert (parsed.get_srcSystem(), parsed.get_srcComponent(), parsed.get_seq()) == (3, 4, 9)
    assert tuple(getattr(parsed, n) for n in msg.fieldnames) == ref_fields(f.raw)
