"""The simulator side of PX4's simulator MAVLink protocol (what Gazebo/jMAVSim do for PX4 SITL).

The simulator listens (TCP 127.0.0.1:4560 by default, or UDP), waits for the autopilot's HEARTBEAT,
then every physics step it sends HIL_SENSOR (plus HIL_STATE_QUATERNION, ESC_STATUS and
BATTERY_STATUS at their own rates) and, in lockstep, steps the physics only after the autopilot's
HIL_ACTUATOR_CONTROLS for that sample arrived.  In real-time mode it paces itself to the wall
clock and uses the latest controls it has.  ``time_usec`` is the simulation clock.

HIL_SENSOR and HIL_ACTUATOR_CONTROLS go through the fixed-struct fast path of
``protocol.hil_codec``; the low-rate messages through pymavlink's generated dialect.
"""

from __future__ import annotations

import json
import math
import struct
import socket
import sys
import time

from protocol import hil_codec
from protocol.dialect import mavlink

SIM_SYSID = 1
SIM_COMPID = 51            # MAV_COMP_ID_... a simulator/peripheral; PX4's simulators use 51 too
MSG_HEARTBEAT = 0
MSG_HIL_ACTUATOR_CONTROLS = 93
HIL_SENSOR_ALL_FIELDS = 0x1FFF  # acc, gyro, mag, abs/diff pressure, pressure alt, temperature
LOCKSTEP_FLAG = 1              # HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
_LAT0, _LON0 = 47.3977419, 8.5455938  # PX4's default home (Zurich), degrees
_LON_RADIUS = 6378137.0 * math.cos(math.radians(_LAT0))
_TO_RPM = 60.0 / (2.0 * math.pi)
_ZERO4 = (0.0, 0.0, 0.0, 0.0)
_ARMED_FLAG = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
_TIMEVAL = struct.Struct("@ll")  # struct timeval for SO_RCVTIMEO (Linux/BSD, 64-bit)


class SimLinkError(RuntimeError):
    """The autopilot link could not be opened or was lost in a way we cannot recover from."""


def parse_listen(conn: str):
    """'tcpin:HOST:PORT' / 'tcp:HOST:PORT' (listen) or 'udpin:HOST:PORT' -> (kind, host, port)."""
    try:
        kind, host, port = conn.split(":")
        port = int(port)
    except ValueError as exc:
        raise SimLinkError(f"bad simulator link {conn!r}: expected tcpin:HOST:PORT or udpin:HOST:PORT") from exc
    kind = {"tcp": "tcp", "tcpin": "tcp", "udp": "udp", "udpin": "udp"}.get(kind)
    if kind is None or not (0 < port < 65536):
        raise SimLinkError(f"bad simulator link {conn!r}: expected tcpin:HOST:PORT or udpin:HOST:PORT")
    return kind, host, port


class _Transport:
    """One autopilot peer over TCP (accepted) or UDP (address learnt from its first datagram)."""

    def __init__(self, conn: str, accept_timeout: float | None = None):
        self.kind, host, port = parse_listen(conn)
        self.peer = None
        if self.kind == "tcp":
            self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.listener.bind((host, port))
            self.listener.listen(1)
            self.sock = None
        else:
            self.listener = None
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind((host, port))
        self.accept_timeout = accept_timeout
        self._timeout = -1.0  # the timeout last set on self.sock

    @property
    def address(self):
        return (self.listener or self.sock).getsockname()

    def accept(self) -> bool:
        if self.kind == "udp":
            return True
        self.listener.settimeout(self.accept_timeout)
        try:
            sock, _ = self.listener.accept()
        except socket.timeout:
            return False
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock = sock
        self._timeout = -1.0
        return True

    def recv(self, timeout: float | None) -> bytes | None:
        """Bytes received, b'' when the peer closed (TCP), None on timeout.

        The socket stays blocking and the wait is the kernel's receive timeout (SO_RCVTIMEO): one
        syscall per read, where select.select from Python and then recv cost two (and sends stay
        a plain blocking sendall; a Python-level socket timeout would poll before every send too).
        """
        sock = self.sock
        try:
            if timeout is not None and timeout <= 0.0:
                flags = socket.MSG_DONTWAIT
            else:
                flags = 0
                if timeout != self._timeout:
                    seconds = 0.0 if timeout is None else max(timeout, 1e-6)
                    whole = int(seconds)
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO,
                                    _TIMEVAL.pack(whole, int(round((seconds - whole) * 1e6))))
                    self._timeout = timeout
            if self.kind == "tcp":
                return sock.recv(65536, flags)
            data, addr = sock.recvfrom(65536, flags)
        except (BlockingIOError, InterruptedError, socket.timeout):
            return None
        except ConnectionError:
            return b"" if self.kind == "tcp" else None
        self.peer = addr
        return data

    def send(self, data: bytes) -> None:
        try:
            if self.kind == "tcp":
                self.sock.sendall(data)
            elif self.peer is not None:
                self.sock.sendto(data, self.peer)
        except OSError:
            pass  # the peer is gone; recv() will notice

    def drop_peer(self) -> None:
        if self.kind == "tcp" and self.sock is not None:
            self.sock.close()
            self.sock = None

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
        if self.listener is not None:
            self.listener.close()


class SimServer:
    """Runs a ``sim.vehicle.Vehicle`` against one PX4-protocol autopilot.

    rate_hz: physics and HIL_SENSOR rate.  state_hz, esc_hz, battery_hz: rates of
    HIL_STATE_QUATERNION, ESC_STATUS and BATTERY_STATUS (rounded to whole physics steps; 0 = never).
    esc_hz None: the vehicle file's sensors.esc_rate_hz (250 Hz unless the file says otherwise).
    """

    def __init__(self, vehicle, link: str = "tcpin:127.0.0.1:4560", *, rate_hz: float = 1000.0,
                 lockstep: bool = True, state_hz: float = 250.0, esc_hz: float | None = None,
                 battery_hz: float = 10.0, duration: float | None = None, truth_log: str | None = None,
                 truth_hz: float = 50.0, log=None):
        if not 50.0 <= rate_hz <= 4000.0:
            raise ValueError(f"sensor rate must be within 50..4000 Hz, got {rate_hz}")
        self.vehicle = vehicle
        self.link = link
        if esc_hz is None:
            sensors = getattr(getattr(vehicle, "config", None), "sensors", None)
            esc_hz = getattr(sensors, "esc_rate_hz", 250.0)
        self.esc_hz = float(esc_hz)
        self.dt = 1.0 / rate_hz
        self.dt_us = int(round(1e6 / rate_hz))
        self.lockstep = lockstep
        self.duration = duration
        self._every = {
            "state": max(1, round(rate_hz / state_hz)) if state_hz > 0 else 0,
            "esc": max(1, round(rate_hz / esc_hz)) if esc_hz > 0 else 0,
            "battery": max(1, round(rate_hz / battery_hz)) if battery_hz > 0 else 0,
            "truth": max(1, round(rate_hz / truth_hz)) if truth_hz > 0 else 0,
        }
        self.mav = mavlink.MAVLink(None, srcSystem=SIM_SYSID, srcComponent=SIM_COMPID)
        self.reader = hil_codec.FrameReader()
        self.controls = (0.0,) * 16
        self.armed = False
        self.steps = 0
        self.seq = 0
        self._every_state, self._every_esc, self._every_battery = (
            self._every["state"], self._every["esc"], self._every["battery"])
        self.truth_log_path = truth_log
        self._truth_key = None
        self._truth_tail = ""
        self._truth_file = None
        self.log = log or (lambda text: print(text, file=sys.stderr, flush=True))
        self.transport = None
        self.answer_timeout = 0.02  # s of wall time a real-time step waits for the autopilot's answer
        self.stats = {"actuator_frames": 0, "crc_errors": 0, "reconnects": 0}

    # --------------------------------------------------------------- messages out
    def _next_seq(self) -> int:
        s = self.seq
        self.seq = (s + 1) & 0xFF
        return s

    def _pack(self, msg) -> bytes:
        self.mav.seq = self._next_seq()
        return msg.pack(self.mav)

    def sensor_frames(self) -> bytes:
        v = self.vehicle
        t_us = v.time_us
        s = v.sensors()
        step = self.steps
        every_state, every_esc, every_battery = self._every_state, self._every_esc, self._every_battery
        accel, gyro, mag = s.accel, s.gyro, s.mag
        # The low-rate messages of this sample go first: HIL_SENSOR triggers the autopilot's cycle.
        if (every_state and step % every_state == 0) or (every_esc and step % every_esc == 0) or \
                (every_battery and step % every_battery == 0):
            out = []
            if every_state and step % every_state == 0:
                out.append(self._state_frame(t_us))
            if every_esc and step % every_esc == 0:
                out.extend(self._esc_frames(t_us))
            if every_battery and step % every_battery == 0:
                out.append(self._battery_frame())
        else:
            out = None
        sensor = hil_codec.encode_hil_sensor(
            self._next_seq(), SIM_SYSID, SIM_COMPID, t_us, accel[0], accel[1], accel[2], gyro[0], gyro[1], gyro[2],
            mag[0], mag[1], mag[2], s.abs_pressure, 0.0, s.pressure_alt, s.temperature, HIL_SENSOR_ALL_FIELDS, 0)
        if out is None:
            return sensor
        out.append(sensor)
        return b"".join(out)

    def _state_frame(self, t_us: int) -> bytes:
        v = self.vehicle
        b = v.body
        x, y, z = b.px, b.py, b.pz
        lat = _LAT0 + math.degrees(x / 6378137.0)
        lon = _LON0 + math.degrees(y / _LON_RADIUS)
        ax, ay, az = v.sensors().accel  # a second sample (noise drawn again), as this message always had
        # _i16 of the velocities (cm/s) and accelerations (mG), written out: round, then clamp
        vx, vy, vz = round(b.vx * 100.0), round(b.vy * 100.0), round(b.vz * 100.0)
        ax, ay, az = round(ax / 9.80665 * 1000.0), round(ay / 9.80665 * 1000.0), round(az / 9.80665 * 1000.0)
        return hil_codec.encode_hil_state_quaternion(
            self._next_seq(), SIM_SYSID, SIM_COMPID, t_us, (b.qw, b.qx, b.qy, b.qz), b.wx, b.wy, b.wz,
            int(lat * 1e7), int(lon * 1e7), int(round(-z * 1000.0)),
            -32768 if vx < -32768 else 32767 if vx > 32767 else vx,
            -32768 if vy < -32768 else 32767 if vy > 32767 else vy,
            -32768 if vz < -32768 else 32767 if vz > 32767 else vz, 0, 0,
            -32768 if ax < -32768 else 32767 if ax > 32767 else ax,
            -32768 if ay < -32768 else 32767 if ay > 32767 else ay,
            -32768 if az < -32768 else 32767 if az > 32767 else az)

    def _esc_frames(self, t_us: int) -> list:
        speeds = self.vehicle.motors.speeds
        frames = []
        to_rpm = _TO_RPM
        for first in range(0, len(speeds), 4):
            chunk = speeds[first:first + 4]
            rpm = [round(n * to_rpm) for n in chunk]  # round of a float is an int
            if len(rpm) < 4:
                rpm += [0] * (4 - len(rpm))
            frames.append(hil_codec.encode_esc_status(self._next_seq(), SIM_SYSID, SIM_COMPID, first, t_us, rpm,
                                                      _ZERO4, _ZERO4))
        return frames

    def _battery_frame(self) -> bytes:
        v = self.vehicle
        volts = v.battery_voltage
        cells = [65535] * 10
        cells[0] = min(65534, int(volts * 1000.0))  # all cells in the first field, as PX4 SITL does
        return hil_codec.encode_battery_status(
            self._next_seq(), SIM_SYSID, SIM_COMPID, 0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO,
            2500, cells, int(v.battery_current * 100.0), -1, -1, int(round(100.0 * v.battery_remaining)))  # 0..1 -> %

    # --------------------------------------------------------------- messages in
    def _handle(self, data: bytes) -> int:
        """Feed received bytes; returns the number of HIL_ACTUATOR_CONTROLS frames seen."""
        reader = self.reader
        reader.feed(data)
        count = 0
        for msgid, _sysid, _compid, payload, _raw in reader.frames():
            if msgid == MSG_HIL_ACTUATOR_CONTROLS:
                _t, controls, mode, _flags = hil_codec.decode_hil_actuator_controls(payload)
                self.controls = controls
                self.armed = bool(mode & _ARMED_FLAG)
                count += 1
            elif msgid == MSG_HEARTBEAT:
                self.heartbeat_seen = True
        stats = self.stats
        stats["actuator_frames"] += count
        stats["crc_errors"] = reader.crc_errors
        return count

    def _wait_heartbeat(self) -> bool:
        self.heartbeat_seen = False
        while not self.heartbeat_seen:
            data = self.transport.recv(1.0)
            if data == b"":
                return False
            if data:
                self._handle(data)
        return True

    # --------------------------------------------------------------- truth log
    def _log_truth(self) -> None:
        if self._truth_file is None:
            return
        v = self.vehicle
        b = v.body
        row = {"t": v.time_us * 1e-6, "pos": [b.px, b.py, b.pz], "vel": [b.vx, b.vy, b.vz],
               "q": [b.qw, b.qx, b.qy, b.qz], "rates": [b.wx, b.wy, b.wz], "on_ground": b.on_ground,
               "time_us": v.time_us}
        # The true parameters (mass, inertia, rotor constants) change only at payload events: their
        # JSON is made once per change and spliced in; the line is json.dumps of the whole row, as
        # before (same keys, same order, same text: tests compare).
        key = (b.mass, b.inertia, v.com)
        if key != self._truth_key:
            truth = v.truth()
            del truth["time_us"]
            self._truth_key = key
            self._truth_tail = json.dumps(truth)[1:]
        self._truth_file.write(json.dumps(row)[:-1] + ", " + self._truth_tail + "\n")

    # --------------------------------------------------------------- main loop
    def run(self) -> dict:
        self.transport = _Transport(self.link)
        if self.truth_log_path:
            self._truth_file = open(self.truth_log_path, "w", buffering=1 << 16)
        self.log(f"arc-sim: listening on {self.link} ({'lockstep' if self.lockstep else 'real time'}, "
                 f"{1.0 / self.dt:.0f} Hz)")
        try:
            while True:
                if not self.transport.accept():
                    continue
                if not self._wait_heartbeat():
                    self.transport.drop_peer()
                    continue
                self.log("arc-sim: autopilot connected")
                finished = self._lockstep_loop() if self.lockstep else self._realtime_loop()
                if finished:
                    break
                self.stats["reconnects"] += 1
                self.transport.drop_peer()
                self.log("arc-sim: autopilot link lost, waiting for it to come back")
        finally:
            if self._truth_file is not None:
                self._truth_file.close()
            self.transport.close()
        return self.stats

    def _done(self) -> bool:
        return self.duration is not None and self.vehicle.time_us >= int(self.duration * 1e6)

    def _step(self, truth_logged: bool = False) -> None:
        if not truth_logged:
            self._truth_due()
        self.vehicle.step(self.controls, self.dt)
        self.steps += 1

    def _truth_due(self) -> None:
        every = self._every["truth"]
        if every and self.steps % every == 0:
            self._log_truth()

    def _lockstep_loop(self) -> bool:
        transport = self.transport
        end_us = None if self.duration is None else int(self.duration * 1e6)
        vehicle = self.vehicle
        while end_us is None or vehicle.time_us < end_us:
            transport.send(self.sensor_frames())
            # While the autopilot computes: the truth row of this sample (the state it was sent;
            # nothing changes it before the step below), off the critical path of the lockstep.
            self._truth_due()
            got = 0
            waited = 0.0
            while got == 0:
                data = transport.recv(1.0)
                if data == b"":
                    return False
                if data is None:
                    waited += 1.0
                    if transport.kind == "udp" and waited >= 1.0:
                        transport.send(self.sensor_frames())  # a datagram may have been lost
                    if waited >= 30.0:
                        return False
                    continue
                got = self._handle(data)
            self._step(truth_logged=True)
        return True

    def _realtime_loop(self) -> bool:
        """Lockstep paced to the wall clock, as Gazebo paces PX4 SITL: each step waits for the
        autopilot's answer to its HIL_SENSOR (at most ``answer_timeout`` s: a silent autopilot does
        not stop the world, the vehicle flies on with the last controls), then sleeps until the
        step's wall-clock time.  Stepping on the previous sample's controls instead would add a
        sample of delay (and scheduling jitter) to the rate loop that lockstep runs never see."""
        transport = self.transport
        start = time.monotonic() - self.vehicle.time_us * 1e-6
        answer_timeout = self.answer_timeout
        while not self._done():
            transport.send(self.sensor_frames())
            got = 0
            answer_deadline = time.monotonic() + answer_timeout
            while got == 0:
                remaining = answer_deadline - time.monotonic()
                if remaining <= 0.0:
                    self.stats["late_answers"] = self.stats.get("late_answers", 0) + 1
                    break
                data = transport.recv(remaining)
                if data == b"":
                    return False
                if data:
                    got = self._handle(data)
            self._step()
            deadline = start + self.vehicle.time_us * 1e-6
            while True:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    break
                data = transport.recv(remaining)
                if data == b"":
                    return False
                if data:
                    self._handle(data)
            if time.monotonic() - deadline > 0.5:
                start = time.monotonic() - self.vehicle.time_us * 1e-6  # we fell behind: do not sprint
        return True


def _i16(value: float) -> int:
    return max(-32768, min(32767, int(round(value))))
