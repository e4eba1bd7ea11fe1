"""The ARC dialect: reproducible from its XML, clear of every pymavlink dialect, wire compatible."""
import xml.etree.ElementTree as ET

from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import all as pymavlink_all

from protocol import hil_codec
from protocol.dialect import mavlink, new_mav, regenerate, use_in_mavutil

ARC_IDS = range(46000, 46010)
ARC_MESSAGES = {"ARC_INERTIA": 46000, "ARC_MASS": 46001, "ARC_RATE_LOOP": 46002, "ARC_MONITOR": 46003,
                "ARC_ACTUATOR": 46004,
                "ARC_AUTOPILOT_GAIN": 46005, "ARC_AUTOPILOT_AXIS": 46006}
# Upstream common.xml messages our pymavlink release lacks, copied into arc.xml:
# name -> (id, CRC_EXTRA and payload length of upstream's generated C headers).
BACKPORTS = {"ESC_STATUS": (291, 10, 57)}


def test_committed_module_is_what_mavgen_generates(tmp_path):
    generated = regenerate.generate(tmp_path)
    assert generated.read_bytes() == regenerate.COMMITTED.read_bytes(), (
        "protocol/arc_mavlink.py is stale: run `python -m protocol.dialect.regenerate`"
    )


def test_arc_id_range_is_free_in_pymavlinks_all_dialect():
    assert not set(ARC_IDS) & set(pymavlink_all.mavlink_map)


def test_arc_messages_have_their_ids_inside_the_reserved_range():
    ours = {cls.msgname: msgid for msgid, cls in mavlink.mavlink_map.items() if msgid not in pymavlink_all.mavlink_map}
    assert ours == ARC_MESSAGES | {name: msgid for name, (msgid, _, _) in BACKPORTS.items()}


def test_backported_messages_match_upstream_on_the_wire():
    for name, (msgid, crc_extra, length) in BACKPORTS.items():
        cls = mavlink.mavlink_map[msgid]
        assert (cls.msgname, cls.crc_extra, cls.unpacker.size) == (name, crc_extra, length)


def test_shared_messages_are_wire_compatible_with_pymavlinks_all():
    for msgid, cls in mavlink.mavlink_map.items():
        if msgid not in pymavlink_all.mavlink_map:
            continue
        other = pymavlink_all.mavlink_map[msgid]
        assert (cls.msgname, cls.crc_extra, cls.unpacker.size) == (other.msgname, other.crc_extra, other.unpacker.size)


def test_param_error_comes_from_common():
    assert mavlink.MAVLINK_MSG_ID_PARAM_ERROR == 345
    assert mavlink.MAV_PARAM_ERROR_READ_ONLY == 5


def test_every_arc_field_is_described():
    root = ET.parse(regenerate.XML).getroot()
    for message in root.iter("message"):
        assert message.findtext("description").strip()
        for field in message.iter("field"):
            assert (field.text or "").strip(), f"{message.get('name')}.{field.get('name')} has no description"
            unitless = field.get("type").startswith(("uint", "char")) and field.get("name") != "time_boot_ms"
            dimensionless = field.get("name") in {"excitation", "motor_tau_rel_std", "r2_holdout",
                                                 "current", "suggested"}  # parameter values: their own units
            assert unitless or field.get("units") or dimensionless, field.get("name")


def test_enums_as_specified():
    assert [mavlink.ARC_CONTROLLER_P, mavlink.ARC_CONTROLLER_MRAC, mavlink.ARC_CONTROLLER_COMPOSITE] == [0, 1, 2]
    assert [
        mavlink.ARC_MODIFICATION_NONE, mavlink.ARC_MODIFICATION_DEADZONE, mavlink.ARC_MODIFICATION_SIGMA,
        mavlink.ARC_MODIFICATION_EMOD, mavlink.ARC_MODIFICATION_PROJECTION,
    ] == [0, 1, 2, 3, 4]
    flags = ["DRIFT", "BURSTING", "ADAPTATION_FROZEN", "MASS_IMPLAUSIBLE", "TORQUE_BOUND", "SATURATED", "GCS_LOST", "VEHICLE_LINK_LOST"]
    assert [getattr(mavlink, f"ARC_MONITOR_FLAG_{f}") for f in flags] == [1 << i for i in range(8)]


f32 = st.floats(width=32, allow_nan=False)
vec3 = st.lists(f32, min_size=3, max_size=3)
u8 = st.integers(0, 255)
u32 = st.integers(0, 2**32 - 1)

ARC_STRATEGIES = st.one_of(
    st.builds(mavlink.MAVLink_arc_inertia_message, u32, vec3, vec3, vec3, u8, u8, u8, u8, st.sampled_from([3, 6])),
    st.builds(mavlink.MAVLink_arc_mass_message, u32, f32, f32, f32, f32, u8, u8),
    st.builds(mavlink.MAVLink_arc_rate_loop_message, u32, vec3, vec3, vec3, vec3, f32),
    st.builds(mavlink.MAVLink_arc_monitor_message, u32, u32, f32, f32, f32, u32),
)


@settings(derandomize=True, deadline=None, max_examples=200)
@given(ARC_STRATEGIES)
def test_arc_messages_survive_pack_frame_reader_and_parse_slow(msg):
    # GIVEN an ARC message packed by pymavlink with our dialect
    frame = msg.pack(new_mav(1, 191))
    # WHEN our reader finds it and the slow path decodes it
    reader = hil_codec.FrameReader()
    reader.feed(frame)
    (f,) = reader.frames()
    parsed = hil_codec.parse_slow(f.msgid, f.payload, f.sysid, f.compid)
    # THEN every field comes back
    assert parsed.get_type() == msg.get_type()
    for name in msg.fieldnames:
        sent, got = getattr(msg, name), getattr(parsed, name)
        assert (list(got) if isinstance(got, list) else got) == (list(sent) if isinstance(sent, list) else sent)


def test_mavutil_uses_the_arc_dialect_after_registration():
    from pymavlink import mavutil

    use_in_mavutil()
    use_in_mavutil()  # idempotent
    assert mavutil.mavlink is mavlink
    assert mavutil.mavlink20()
