"""arc-sim as a process, driven over TCP by a hand-written autopilot speaking PX4's simulator
protocol with our codec: HEARTBEAT first, one HIL_ACTUATOR_CONTROLS per HIL_SENSOR."""

import math
import socket
import subprocess
import sys
import time

import pytest

from protocol import hil_codec
from protocol.dialect import mavlink
from harness.scenarios.run import free_port

HIL_SENSOR = 107


class Autopilot:
    def __init__(self, port):
        deadline = time.monotonic() + 20
        while True:
            try:
                self.sock = socket.create_connection(("127.0.0.1", port), timeout=5)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        self.reader = hil_codec.FrameReader()
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.seq = 0

    def heartbeat(self):
        self.sock.sendall(self.mav.heartbeat_encode(2, 0, 0, 0, 0).pack(self.mav))

    def next_sample(self):
        """Messages up to and including the next HIL_SENSOR: (sensor fields, [other messages])."""
        others = []
        while True:
            for frame in self.reader.frames():
                if frame.msgid == HIL_SENSOR:
                    return hil_codec.decode_hil_sensor(frame.payload), others
                others.append(hil_codec.parse_slow(frame.msgid, frame.payload))
            data = self.sock.recv(65536)
            assert data, "simulator closed the link"
            self.reader.feed(data)

    def actuate(self, t_us, controls, armed=True):
        mode = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
        self.sock.sendall(hil_codec.encode_hil_actuator_controls(self.seq, 1, 1, t_us, controls, mode, 1))
        self.seq = (self.seq + 1) & 0xFF


@pytest.fixture
def sim_process():
    procs = []

    def start(*args):
        port = free_port()
        proc = subprocess.Popen([sys.executable, "-m", "sim.cli", "--link", f"tcpin:127.0.0.1:{port}", *args],
                                stderr=subprocess.PIPE, text=True)
        procs.append(proc)
        return proc, Autopilot(port)

    yield start
    for proc in procs:
        proc.terminate()
        proc.wait(timeout=10)


def test_lockstep_waits_for_heartbeat_then_steps_once_per_actuator_message(sim_process):
    proc, ap = sim_process("--vehicle", "hummingbird", "--rate", "500")
    ap.sock.settimeout(0.5)
    with pytest.raises(socket.timeout):  # nothing before our HEARTBEAT
        ap.sock.recv(100)
    ap.sock.settimeout(5)
    ap.heartbeat()
    times = []
    for _ in range(50):
        fields, _ = ap.next_sample()
        times.append(fields[0])
        ap.actuate(fields[0], [0.0] * 4)
    assert times[0] == 0
    assert all(b - a == 2000 for a, b in zip(times, times[1:]))  # 500 Hz, exactly one step per answer
    # Without an answer the clock does not move: the next sample never comes.
    fields, _ = ap.next_sample()
    ap.sock.settimeout(0.5)
    with pytest.raises(socket.timeout):
        ap.sock.recv(100)


def test_vehicle_rests_on_the_ground_then_hover_controls_lift_and_hold_it(sim_process):
    from sim.vehicle import Vehicle
    hover = Vehicle("hummingbird").hover_controls()
    proc, ap = sim_process("--vehicle", "hummingbird", "--esc-hz", "1000", "--state-hz", "1000")
    ap.heartbeat()
    alt = None
    rpm = None
    battery = None
    for k in range(3000):
        fields, others = ap.next_sample()
        for msg in others:
            if msg.get_type() == "HIL_STATE_QUATERNION":
                alt = msg.alt / 1000.0
            elif msg.get_type() == "ESC_STATUS":
                rpm = list(msg.rpm)
            elif msg.get_type() == "BATTERY_STATUS":
                battery = msg
        if k < 1000:
            controls = [0.0] * 4
            if k == 999:
                assert alt == pytest.approx(0.0, abs=1e-3)       # on the ground
                assert fields[3] == pytest.approx(-9.80665, abs=0.05)  # accel z reads -g at rest
        else:
            controls = [c * 1.02 for c in hover]  # slightly more than hover: climbs slowly
        ap.actuate(fields[0], controls)
    assert alt > 0.05
    assert 95 <= battery.battery_remaining <= 100          # percent, a fresh pack
    assert 11.0 < battery.voltages[0] / 1000.0 < 12.7      # 3S under load
    # ESC_STATUS reports the rotor speeds, with the motor gain (0.9) applied by the motors.
    expected_rpm = hover[0] * 1.02 * 1000.0 * 0.9 * 60 / (2 * math.pi)
    assert rpm[0] == pytest.approx(expected_rpm, rel=0.02)


def test_bad_bytes_on_the_link_do_not_stop_the_simulator(sim_process):
    proc, ap = sim_process("--vehicle", "hummingbird")
    ap.heartbeat()
    fields, _ = ap.next_sample()
    ap.sock.sendall(bytes(range(256)) * 4)                # garbage
    frame = bytearray(hil_codec.encode_hil_actuator_controls(0, 1, 1, 0, [1.0] * 4, 128, 1))
    frame[-1] ^= 0xFF                                    # wrong CRC: must be ignored
    ap.sock.sendall(bytes(frame))
    ap.actuate(fields[0], [0.0] * 4)
    fields2, _ = ap.next_sample()
    assert fields2[0] == fields[0] + 1000
    assert proc.poll() is None


def test_refuses_a_bad_vehicle_file_with_the_key_named(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[vehicle]\nname = "x"\nmass = -1.0\ninertia = [1e-3, 1e-3, 1e-3]\n')
    out = subprocess.run([sys.executable, "-m", "sim.cli", "--vehicle", str(bad)], capture_output=True, text=True,
                         timeout=30)
    assert out.returncode == 2
    assert "vehicle.mass" in out.stderr


def _esc_messages_in_one_second(sim_process, *args):
    proc, ap = sim_process(*args, "--rate", "1000")
    ap.heartbeat()
    count = 0
    for _ in range(1000):  # one simulated second
        fields, others = ap.next_sample()
        count += sum(1 for msg in others if msg.get_type() == "ESC_STATUS")
        ap.actuate(fields[0], [0.0] * 4)
    return count


@pytest.mark.parametrize("rate, expected", [(None, 250), ("50.0", 50), ("0.0", 0)])
def test_esc_status_goes_at_the_vehicle_files_rate(sim_process, tmp_path, rate, expected):
    # GIVEN the Hummingbird with sensors.esc_rate_hz set (or not: 250 Hz as always)
    from sim.vehicle_file import resolve_vehicle
    text = resolve_vehicle("hummingbird").read_text()
    if rate is not None:
        text = text.replace("gyro_noise = 0.005", f"gyro_noise = 0.005\nesc_rate_hz = {rate}")
    path = tmp_path / "v.toml"
    path.write_text(text)
    # THEN one simulated second carries that many ESC_STATUS messages (4 rotors: one message each)
    assert _esc_messages_in_one_second(sim_process, "--vehicle", str(path)) == expected


def test_esc_hz_on_the_command_line_overrides_the_vehicle_file(sim_process):
    assert _esc_messages_in_one_second(sim_process, "--vehicle", "quad_aero", "--esc-hz", "100") == 100
