"""The GCS link over a 57600-baud serial radio (two pseudo-terminals joined at the radio's rate, the
thesis's XBee case), over TCP, and a radio that is unplugged and plugged back in."""
import socket
import struct
import time

import pytest

from harness.rigs import OnboardRig, PtyRadio
from onboard.node.links import GcsLink
from protocol.commands import send_command
from protocol.dialect import mavlink
from protocol.links import SerialWriter, open_link
from protocol.param_client import ParamClient
from protocol.params import PARAMS

VEHICLE = (1, 1)
CAPACITY = 5760.0  # 57600 baud, 8N1


@pytest.fixture
def radio(tmp_path):
    r = PtyRadio(tmp_path, 57600)
    yield r
    r.close()


def test_pty_radio_carries_bytes_at_the_baud_rate(radio):
    a = open_link(f"{radio.a}:57600", 1, 1)
    b = open_link(f"{radio.b}:57600", 255, 190)
    try:
        frame = a.mav.statustext_encode(6, b"x" * 50).pack(a.mav)
        start = time.monotonic()
        for _ in range(60):  # 60 x 66 bytes: about 0.7 s at 5760 B/s
            a.write(frame)
            time.sleep(0.001)
        got = 0
        while got < 60 and time.monotonic() - start < 10:
            if b.recv_match(type="STATUSTEXT", blocking=True, timeout=0.5) is not None:
                got += 1
        elapsed = time.monotonic() - start
        assert got == 60
        assert elapsed > 0.8 * 60 * len(frame) / CAPACITY  # not faster than a 57600-baud UART
    finally:
        a.close()
        b.close()


def test_serial_writes_never_block_a_full_port_drops_frames_instead(radio):
    # Nobody reads the other end: the pty fills. A blocking write would stall the control loop.
    link = open_link(f"{radio.a}:57600", 1, 1)
    try:
        assert isinstance(link.write, SerialWriter)
        frame = link.mav.statustext_encode(6, b"y" * 50).pack(link.mav)
        start = time.monotonic()
        for _ in range(5000):  # 330 kB into a radio that carries 5.7 kB/s
            link.write(frame)
        assert time.monotonic() - start < 5.0  # returned at once each time (bounded, not timed tightly)
        assert link.write.dropped > 0 and len(link.write.pending) <= link.write.limit
    finally:
        link.close()


def test_57600_baud_stream_stays_under_half_the_capacity_and_a_full_parameter_download_completes(radio, tmp_path):
    # GIVEN the onboard flying the simulated vehicle, its GCS link a 57600-baud radio
    with OnboardRig(tmp_path, "--realtime", "--auto", gcs=radio) as rig:
        assert rig.wait_type("ARC_INERTIA", 30) is not None
        # WHEN we only listen for 3 s
        sent_before, t0 = radio.bytes_ab, time.monotonic()
        rig.wait(lambda m: False, 3.0)
        stream = (radio.bytes_ab - sent_before) / (time.monotonic() - t0)
        # THEN the telemetry takes less than half the radio
        assert 0.1 * CAPACITY < stream < 0.5 * CAPACITY
        # AND a full parameter download completes while it streams
        values = ParamClient(rig.gcs.mav.send, *VEHICLE).fetch_all(rig.gcs, timeout=30)
        assert set(values) == {p.name for p in PARAMS}
        # AND stream rates can be changed (within the budget) and asked for
        ack = send_command(rig.gcs, VEHICLE, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                           [mavlink.MAVLINK_MSG_ID_ARC_RATE_LOOP, 1000])
        assert ack.result == mavlink.MAV_RESULT_DENIED  # 1 kHz does not fit a radio
        assert rig.wait_text("budget", 5)
        ack = send_command(rig.gcs, VEHICLE, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                           [mavlink.MAVLINK_MSG_ID_ARC_RATE_LOOP, -1])
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        ack = send_command(rig.gcs, VEHICLE, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, [mavlink.MAVLINK_MSG_ID_ATTITUDE])
        interval = rig.wait_type("MESSAGE_INTERVAL", 5)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED and interval.interval_us == 200_000
        rig.gcs.recv_match(blocking=True, timeout=1.0)
        while rig.gcs.recv_msg() is not None:  # what was already on its way
            pass
        assert rig.wait_type("ARC_RATE_LOOP", 2.0) is None  # switched off
        ack = send_command(rig.gcs, VEHICLE, mavlink.MAV_CMD_REQUEST_MESSAGE, [mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION])
        version = rig.wait_type("AUTOPILOT_VERSION", 5)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST


def test_an_unplugged_radio_is_reopened_when_it_comes_back(radio, tmp_path):
    with OnboardRig(tmp_path, gcs=radio) as rig:
        client = ParamClient(rig.gcs.mav.send, *VEHICLE)
        assert client.set(rig.gcs, "ARC_GAMMA", 4.0) == 4.0
        # WHEN the radio is pulled out (the device disappears) and plugged back in 1.5 s later
        rig.gcs.close()
        radio.unplug()
        time.sleep(1.5)
        radio.plug()
        rig.gcs = open_link(f"{radio.b}:57600", 255, 190)
        # THEN the onboard reopens it and talks again, with nothing lost
        assert rig.wait_text("GCS link reopened", 15)
        assert ParamClient(rig.gcs.mav.send, *VEHICLE).get(rig.gcs, "ARC_GAMMA") == 4.0
        assert "lost" in rig.log() and rig.onboard.poll() is None


def test_parameters_and_commands_over_tcp(tmp_path):
    with OnboardRig(tmp_path, gcs="tcp") as rig:
        client = ParamClient(rig.gcs.mav.send, *VEHICLE)
        assert len(client.fetch_all(rig.gcs, timeout=30)) == len(PARAMS)
        assert client.set(rig.gcs, "ARC_K", 1.5) == 1.5
        ack = send_command(rig.gcs, VEHICLE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1])
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert rig.wait(lambda m: m.get_type() == "HEARTBEAT" and m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 5)


def test_a_tcp_gcs_that_resets_its_connection_does_not_take_the_listener_down():
    # GIVEN the onboard's tcpin GCS link with a client that goes away with a reset (SO_LINGER 0:
    #       RST instead of FIN, as a killed GCS the onboard was sending to), and a new GCS that
    #       connects straight away, into the listener's backlog
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    link = GcsLink(f"tcpin:127.0.0.1:{port}", 1)
    assert link.open()
    first = socket.create_connection(("127.0.0.1", port))
    first.sendall(b"\x00")
    deadline = time.monotonic() + 5
    while link.conn.port is None:          # the link accepts inside its first read
        link.recv(0.0)
        assert time.monotonic() < deadline
    first.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    first.close()
    second = socket.create_connection(("127.0.0.1", port))
    try:
        # WHEN the link reads the reset
        time.sleep(0.05)
        for _ in range(5):
            link.recv(0.1)
        # THEN it dropped the client, not itself: still up, and the new GCS is accepted and served
        assert link.up and link.losses == 0
        second.sendall(b"\x00")
        while link.conn.port is None:
            link.recv(0.2)
            assert time.monotonic() < deadline
        assert link.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)) > 0
        second.settimeout(2.0)
        assert second.recv(64)[:1] in (b"\xfd", b"\xfe")
    finally:
        second.close()
        link.close()


def test_a_tcp_gcs_that_disconnects_can_connect_again(tmp_path):
    with OnboardRig(tmp_path, gcs="tcp") as rig:
        assert ParamClient(rig.gcs.mav.send, *VEHICLE).set(rig.gcs, "ARC_K", 2.0) == 2.0
        rig.gcs.close()  # the GCS goes away (EOF on the onboard's side)
        deadline = time.monotonic() + 20
        while True:
            try:
                rig.gcs = open_link(f"tcp:127.0.0.1:{rig.gcs_port}", 255, 190)
                break
            except Exception:
                assert time.monotonic() < deadline
                time.sleep(0.2)
        assert ParamClient(rig.gcs.mav.send, *VEHICLE).get(rig.gcs, "ARC_K", timeout=2.0) == 2.0
        assert rig.onboard.poll() is None
