"""Links from connection strings, over real loopback sockets, and tlogs pymavlink can read."""
import socket

import pytest
from pymavlink import mavutil

from protocol.dialect import DIALECT_NAME, mavlink, new_mav
from protocol.links import Endpoint, LinkError, open_link, parse_connection
from protocol.tlog import TlogWriter

TIMEOUT = 5.0


@pytest.mark.parametrize(
    "conn, kwargs, expected",
    [
        ("udpin:0.0.0.0:14550", {}, Endpoint("udpin", host="0.0.0.0", port=14550)),
        ("udpout:192.168.1.20:14550", {}, Endpoint("udpout", host="192.168.1.20", port=14550)),
        ("udp:127.0.0.1:14550", {"input": False}, Endpoint("udpout", host="127.0.0.1", port=14550)),
        ("udp:127.0.0.1:14550", {}, Endpoint("udpin", host="127.0.0.1", port=14550)),
        ("tcp:localhost:4560", {}, Endpoint("tcp", host="localhost", port=4560)),
        ("tcpin:0.0.0.0:0", {}, Endpoint("tcpin", host="0.0.0.0", port=0)),
        ("/dev/ttyUSB0:57600", {}, Endpoint("serial", device="/dev/ttyUSB0", baud=57600)),
        ("/dev/ttyAMA0", {"baud": 921600}, Endpoint("serial", device="/dev/ttyAMA0", baud=921600)),
        ("/dev/ttyAMA0", {}, Endpoint("serial", device="/dev/ttyAMA0", baud=57600)),
        ("COM3:115200", {}, Endpoint("serial", device="COM3", baud=115200)),
    ],
)
def test_valid_connection_strings(conn, kwargs, expected):
    assert parse_connection(conn, **kwargs) == expected


@pytest.mark.parametrize(
    "conn, kwargs, complaint",
    [
        ("", {}, "empty"),
        ("udpin:", {}, "HOST:PORT"),
        ("udpin:127.0.0.1", {}, "HOST:PORT"),
        ("udpin:127.0.0.1:14550:1", {}, "HOST:PORT"),
        ("udpin:127.0.0.1:abc", {}, "whole number"),
        ("udpin:127.0.0.1:-1", {}, "whole number"),
        ("udpin:127.0.0.1:70000", {}, "outside"),
        ("udpout:127.0.0.1:0", {}, "outside 1..65535"),
        ("tcp::4560", {}, "host name"),
        ("tcp:bad host:4560", {}, "host name"),
        ("udpp:127.0.0.1:14550", {}, "unknown link type 'udpp'"),
        ("127.0.0.1:14550", {}, "unknown link type"),
        ("ttyUSB0", {}, "serial device path"),
        ("/dev/ttyUSB0:fast", {}, "whole number"),
        ("/dev/ttyUSB0:0", {}, "positive"),
        ("/dev/ttyUSB0:57600", {"baud": 115200}, "disagrees"),
        ("udpin:0.0.0.0:14550", {"baud": 57600}, "only applies to serial"),
    ],
)
def test_malformed_connection_strings_are_refused_with_a_reason(conn, kwargs, complaint):
    with pytest.raises(LinkError, match=complaint.replace(".", r"\.")):
        parse_connection(conn, **kwargs)


def test_missing_serial_device_is_a_link_error():
    with pytest.raises(LinkError, match="does not exist"):
        open_link("/dev/arc-no-such-tty:57600", 1, 1)


def test_port_in_use_is_a_link_error():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        with pytest.raises(LinkError, match="cannot open"):
            open_link(f"tcpin:127.0.0.1:{port}", 1, 1)  # SO_REUSEADDR does not share a listening port


def monitor(t_ms=1000):
    return mavlink.MAVLink_arc_monitor_message(t_ms, mavlink.ARC_MONITOR_FLAG_DRIFT | mavlink.ARC_MONITOR_FLAG_GCS_LOST, 0.25, 0.5, 180.0, 3)


def heartbeat():
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)


def test_udp_link_carries_arc_messages_both_ways_in_mavlink2():
    server = open_link("udpin:127.0.0.1:0", 1, 191)
    port = server.port.getsockname()[1]
    client = open_link(f"udpout:127.0.0.1:{port}", 255, 190)
    try:
        # GIVEN a GCS-side client that sends first (udpin learns its peer from that)
        client.mav.send(heartbeat())
        assert server.recv_match(type="HEARTBEAT", blocking=True, timeout=TIMEOUT) is not None
        # WHEN the vehicle side sends an ARC message
        server.mav.send(monitor())
        got = client.recv_match(type="ARC_MONITOR", blocking=True, timeout=TIMEOUT)
        # THEN it arrives as the dialect's class, from the right ids, in a MAVLink 2 frame
        assert isinstance(got, mavlink.MAVLink_arc_monitor_message)
        assert (got.get_srcSystem(), got.get_srcComponent()) == (1, 191)
        assert (got.flags, got.torque_bound, got.signing_rejected) == (65, 0.25, 3)
        assert got.get_msgbuf()[0] == mavlink.PROTOCOL_MARKER_V2
    finally:
        client.close()
        server.close()


def test_tcp_link_between_tcpin_and_tcp():
    sim = open_link("tcpin:127.0.0.1:0", 1, 51)
    port = sim.listen.getsockname()[1]
    autopilot = open_link(f"tcp:127.0.0.1:{port}", 1, 1)
    try:
        autopilot.mav.send(heartbeat())
        assert sim.recv_match(type="HEARTBEAT", blocking=True, timeout=TIMEOUT) is not None
        sim.mav.send(monitor(42))
        got = autopilot.recv_match(type="ARC_MONITOR", blocking=True, timeout=TIMEOUT)
        assert got is not None and got.time_boot_ms == 42
    finally:
        autopilot.close()
        sim.close()


def read_tlog(path):
    log = mavutil.mavlink_connection(str(path), dialect=DIALECT_NAME)
    out = []
    while (m := log.recv_msg()) is not None:
        out.append(m)
    log.close()
    return out


def test_tlog_writer_output_reads_back_with_mavutil(tmp_path):
    # GIVEN frames written with our own timestamps
    mav = new_mav(1, 191)
    msgs = [
        monitor(10),
        mavlink.MAVLink_arc_inertia_message(20, [0.01, 0.02, 0.03], [0, 0, 0], [1, 2, 3], 7, 0, 1, 4, 3),
        mavlink.MAVLink_arc_mass_message(30, 1.25, 0.01, 1.2e-5, 12.3, 1, 1),
    ]
    path = tmp_path / "flight.tlog"
    with TlogWriter(path) as tlog:
        for i, m in enumerate(msgs):
            tlog.write(m.pack(mav), t_us=1_700_000_000_000_000 + i * 1000)
    # WHEN pymavlink reads the file
    back = read_tlog(path)
    # THEN it sees our messages, fields and times
    assert [m.get_type() for m in back] == ["ARC_MONITOR", "ARC_INERTIA", "ARC_MASS"]
    assert back[1].inertia == pytest.approx([0.01, 0.02, 0.03]) and back[1].param_count == 3
    assert back[2].mass == pytest.approx(1.25)
    assert [m._timestamp for m in back] == pytest.approx([1_700_000_000.0, 1_700_000_000.001, 1_700_000_000.002])


def test_link_tlog_records_both_directions(tmp_path):
    path = tmp_path / "gcs.tlog"
    vehicle = open_link("udpin:127.0.0.1:0", 1, 191, tlog_path=path)
    port = vehicle.port.getsockname()[1]
    gcs = open_link(f"udpout:127.0.0.1:{port}", 255, 190)
    try:
        gcs.mav.send(heartbeat())
        assert vehicle.recv_match(type="HEARTBEAT", blocking=True, timeout=TIMEOUT) is not None
        vehicle.mav.send(monitor(7))
    finally:
        gcs.close()
        vehicle.close()
    assert vehicle.tlog.closed
    assert [(m.get_type(), m.get_srcSystem()) for m in read_tlog(path)] == [("HEARTBEAT", 255), ("ARC_MONITOR", 1)]
