"""Property-based tests of the paths bad input takes: bytes off the GCS socket into frames, PARAM_SET
frames through the real codec into the parameter server, and any command in any state into the node."""
import math
import select
import socket
import struct

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from onboard.airframe import load_airframe
from harness.rigs import HUMMINGBIRD
from onboard.modes.flight_modes import MODE_NUMBER
from onboard.node.links import GcsLink
from onboard.node.process import NodeConfig, OnboardNode
from protocol.dialect import mavlink
from protocol.param_server import ParamServer
from protocol.params import PARAMS, validate

names = st.one_of(st.sampled_from([p.name for p in PARAMS]), st.text(max_size=16),
                  st.binary(max_size=16).map(lambda b: b.decode("latin-1")))
values = st.one_of(st.floats(width=32), st.floats(-1e6, 1e6), st.sampled_from([math.nan, math.inf, -math.inf, -1.0, 0.0]))


def wire(msg, mav):
    """``msg`` packed and parsed back by pymavlink, as it arrives from a GCS."""
    frame = msg.pack(mav)
    rx = mavlink.MAVLink(None, 1, 1)
    return rx.parse_char(frame)


@settings(max_examples=400, deadline=None)
@given(st.lists(st.tuples(names, values, st.integers(0, 255)), min_size=1, max_size=20))
def test_param_sets_off_the_wire_never_store_a_refused_value_and_always_answer(sets):
    server = ParamServer(system_id=1, component_id=1)
    mav = mavlink.MAVLink(None, 255, 190)
    for name, value, ptype in sets:
        before = dict(server.values)
        msg = wire(mavlink.MAVLink_param_set_message(1, 1, name.encode("utf-8")[:16], value, ptype), mav)
        out = server.handle(msg)
        kinds = [m.get_type() for m in out]
        ok = validate(msg.param_id, msg.param_value)[0]
        if ok:
            assert kinds == ["PARAM_VALUE"]
        else:
            assert "PARAM_ERROR" in kinds and server.values == before
        assert server.param_count == len(PARAMS)
        assert all(validate(k, v)[0] for k, v in server.values.items())


@st.composite
def datagrams(draw):
    """Garbage with valid frames inside; returns (datagram, the valid frames' message types)."""
    mav = mavlink.MAVLink(None, 255, 190)
    frames = draw(st.lists(st.sampled_from([
        mav.heartbeat_encode(6, 8, 0, 0, 0), mav.param_request_read_encode(1, 1, b"ARC_K", -1),
        mav.param_request_list_encode(1, 1), mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)]),
        max_size=4))
    parts, kinds = [], []
    for msg in frames:
        parts.append(draw(st.binary(max_size=40)).replace(b"\xfd", b"").replace(b"\xfe", b""))
        parts.append(bytes(msg.pack(mav)))
        kinds.append(msg.get_type())
    parts.append(draw(st.binary(max_size=60)))
    return b"".join(parts), kinds


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(datagrams())
def test_gcs_link_cuts_the_valid_frames_out_of_any_datagram_and_never_raises(case):
    data, kinds = case
    link = GcsLink("udpin:127.0.0.1:0", 1)
    assert link.open()
    port = link.conn.port.getsockname()[1]
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            tx.sendto(data, ("127.0.0.1", port))
        assert select.select([link.fileno()], [], [], 2.0)[0]
        got = []
        while (msg := link.recv(0.0)) is not None:
            if msg.get_type() != "BAD_DATA":
                got.append(msg.get_type())
        # every frame put in comes out, in order (garbage may add a false frame only with a valid CRC: ~2^-16)
        assert [k for k in got if k in kinds] == kinds
        assert link.up
    finally:
        link.close()


COMMANDS = [mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LAND,
            mavlink.MAV_CMD_DO_AUTOTUNE_ENABLE, mavlink.MAV_CMD_ARC_KN_CALIBRATE, mavlink.MAV_CMD_ARC_RESET_ESTIMATES,
            mavlink.MAV_CMD_ARC_SET_CONTROLLER, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
            mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_DO_SET_SERVO, 0, 65535]
params7 = st.lists(st.one_of(st.floats(width=32), st.sampled_from([0.0, 1.0, -1.0, 2.0, 46002.0, 1e9])),
                   min_size=7, max_size=7)
_AIRFRAME = load_airframe(HUMMINGBIRD)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(COMMANDS), params7, st.booleans(), st.integers(0, 3)), max_size=12))
def test_any_command_in_any_state_gets_one_ack_and_leaves_a_sane_vehicle(commands):
    node = OnboardNode(_AIRFRAME, NodeConfig(gcs=None), log=lambda text: None)
    mav = mavlink.MAVLink(None, 255, 190)
    for command, p, as_int, confirmation in commands:
        if as_int:
            x, y = (int(v) if math.isfinite(v) and abs(v) < 2**31 else 0 for v in p[4:6])
            msg = mavlink.MAVLink_command_int_message(1, 1, 0, command, 0, 0, *p[:4], x, y, p[6])
        else:
            msg = mavlink.MAVLink_command_long_message(1, 1, command, confirmation, *p)
        msg = wire(msg, mav)
        out = node.commands.handle(msg)
        acks = [m for m in out if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1 and acks[0].command == command
        assert acks[0].result in (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED,
                                  mavlink.MAV_RESULT_IN_PROGRESS, mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                                  mavlink.MAV_RESULT_FAILED)
        assert acks[0].result != mavlink.MAV_RESULT_FAILED  # no handler crashed
        node._deferred.clear()
    # the vehicle is in a known mode, on the ground (nothing flew), with a valid parameter table
    assert node.core.supervisor.mode in MODE_NUMBER
    assert all(validate(k, v)[0] for k, v in node.param_server.values.items())
    assert all(math.isfinite(v) for v in node.core.mrac.estimate)
    assert struct.pack("<f", node.core.mass.mass)
