"""Test rigs for the onboard process: real processes, real sockets, pty radios.

Used by the link benchmark (``harness.bench.link``, ``arc-bench-link``) and by the link tests
(tests/test_link_*.py). They are part of the installed package rather than of tests/ because the
benchmarks run on an installed ARC too (``pip install .`` ships ``harness``, not ``tests``).

- :class:`OnboardRig`: an onboard process flying (or idling) against the simulator, with a GCS
  link to it (UDP, TCP or a :class:`PtyRadio`), optionally signed.
- :class:`VehicleDriver`: the simulator side of PX4's simulator protocol without physics (a TCP
  server that sends HIL_SENSOR of a vehicle at rest and reads HIL_ACTUATOR_CONTROLS), to measure
  the onboard's cycle latency (send HIL_SENSOR -> HIL_ACTUATOR_CONTROLS back) and to go silent
  on purpose (failsafe tests).
- :class:`PtyRadio`: two pseudo-terminals joined by a thread, throttled to a baud rate, which can
  be unplugged and plugged back (what ``socat pty,link=A pty,link=B`` does, plus the UART's rate);
  each end is a serial device path for ``protocol.links.open_link``.
- :func:`start_onboard` / :func:`start_sim` / :func:`run_cli` / :func:`stop`: the two programs as
  processes (``python -m ...`` with this interpreter, so they run the same installed code);
  onboard/ never imports sim/, it runs it.
- :func:`flood_frames` / :func:`flood`: a mix of valid, malformed and oversized frames, sent at a rate.
- :func:`free_port`: a free local TCP or UDP port.
- ``HUMMINGBIRD``: the path of the shipped hummingbird vehicle file.
"""

from __future__ import annotations

import contextlib
import io
import os
import random
import select
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from protocol import hil_codec
from protocol.dialect import mavlink
from sim.vehicle_file import shipped_vehicle

HUMMINGBIRD = shipped_vehicle("hummingbird")
MSG_HIL_ACTUATOR_CONTROLS = 93
G = 9.80665


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ====================================================================== processes
def start_onboard(vehicle_link: str, gcs: str | None, *args: str, workdir: str | os.PathLike,
                  airframe: str | os.PathLike = HUMMINGBIRD, name: str = "onboard") -> subprocess.Popen:
    """``python -m onboard.node.cli`` with its log in ``workdir/NAME.log`` (``proc.log_path``)."""
    log_path = Path(workdir) / f"{name}.log"
    cmd = [sys.executable, "-m", "onboard.node.cli", "--vehicle-link", vehicle_link, "--gcs", gcs or "none",
           "--airframe", str(airframe), *args]
    proc = subprocess.Popen(cmd, stdout=open(log_path, "ab"), stderr=subprocess.STDOUT,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    proc.log_path = log_path
    return proc


def start_sim(port: int, *args: str, workdir: str | os.PathLike, name: str = "sim") -> subprocess.Popen:
    """``python -m sim.cli`` listening on TCP ``port``."""
    log_path = Path(workdir) / f"{name}.log"
    cmd = [sys.executable, "-m", "sim.cli", "--link", f"tcpin:127.0.0.1:{port}", *args]
    proc = subprocess.Popen(cmd, stdout=open(log_path, "ab"), stderr=subprocess.STDOUT,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    proc.log_path = log_path
    return proc


def run_cli(argv) -> None:
    """``arc-onboard ARGV`` in this process, then exit it (a ``multiprocessing`` target)."""
    from onboard.node.cli import main

    os._exit(main(list(argv)))


def stop(*procs, timeout: float = 10.0) -> None:
    """SIGTERM, then SIGKILL after ``timeout``, each process that still runs."""
    for proc in procs:
        if proc is not None and proc.poll() is None:
            proc.terminate()
    for proc in procs:
        if proc is None:
            continue
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class OnboardRig:
    """An onboard process flying (or idling) against the simulator, with a GCS link to it, for tests.

    ``gcs``: ``"udp"`` (the onboard sends to our udpin port), ``"udpin"`` (the onboard listens, we
    send), ``"tcp"`` (the onboard listens on TCP, we connect) or a ``PtyRadio`` (serial at its baud).
    ``vehicle``: ``"sim"`` (arc-sim in real time, ``sim_args``), ``"lockstep"`` (arc-sim in lockstep),
    or ``None`` (no vehicle: the onboard waits for one, serving the GCS). ``key`` signs our end.
    ``rig.gcs`` is a ``protocol.links`` connection; :meth:`wait` reads it until a message matches,
    remembering every STATUSTEXT in ``rig.statustext``. With ``ready`` the constructor returns once
    the onboard's first HEARTBEAT has arrived (TimeoutError after that many seconds).
    """

    def __init__(self, workdir, *onboard_args: str, gcs="udp", vehicle: str | None = "sim", key: bytes | None = None,
                 sim_args=("--realtime", "--rate", "250"), airframe=HUMMINGBIRD, gcs_sysid: int = 255,
                 state_dir: str | os.PathLike | None = None, name: str = "onboard", ready: float | None = 30.0) -> None:
        from protocol.links import open_link

        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.state_dir = Path(state_dir) if state_dir else self.workdir / "state"
        self.statustext: list[str] = []
        self.statustext_msgs: list = []
        self.sim = None
        self.key = key
        self.gcs = None
        port = free_port()
        if vehicle == "sim":
            self.sim = start_sim(port, *sim_args, workdir=self.workdir)
        elif vehicle == "lockstep":
            self.sim = start_sim(port, workdir=self.workdir)
        if isinstance(gcs, PtyRadio):
            onboard_gcs = f"{gcs.a}:{gcs.baud}"
        elif gcs == "udp":
            self.gcs = open_link("udpin:127.0.0.1:0", gcs_sysid, 190, signing_key=key)
            onboard_gcs = f"udpout:127.0.0.1:{self.gcs.port.getsockname()[1]}"
        elif gcs == "udpin":
            self.gcs_port = free_port(socket.SOCK_DGRAM)
            onboard_gcs = f"udpin:127.0.0.1:{self.gcs_port}"
        elif gcs == "tcp":
            self.gcs_port = free_port()
            onboard_gcs = f"tcpin:127.0.0.1:{self.gcs_port}"
        else:
            raise ValueError(f"unknown gcs {gcs!r}")
        self.onboard = start_onboard(f"tcp:127.0.0.1:{port}", onboard_gcs, "--state-dir", str(self.state_dir),
                                     *onboard_args, workdir=self.workdir, airframe=airframe, name=name)
        self.kind = gcs if isinstance(gcs, str) else "serial"
        if isinstance(gcs, PtyRadio):
            self.gcs = open_link(f"{gcs.b}:{gcs.baud}", gcs_sysid, 190, signing_key=key)
        elif gcs == "udpin":
            self.gcs = open_link(f"udpout:127.0.0.1:{self.gcs_port}", gcs_sysid, 190, signing_key=key)
        elif gcs == "tcp":
            deadline = time.monotonic() + 30
            while self.gcs is None:
                try:
                    with contextlib.redirect_stdout(io.StringIO()):  # pymavlink prints its retries
                        self.gcs = open_link(f"tcp:127.0.0.1:{self.gcs_port}", gcs_sysid, 190, signing_key=key)
                except Exception:
                    if time.monotonic() > deadline or self.onboard.poll() is not None:
                        raise
                    time.sleep(0.1)
        if ready:  # up: its first HEARTBEAT is in (it answers our heartbeats' address on udpin)
            if self.wait_type("HEARTBEAT", ready) is None:
                self.close()
                raise TimeoutError(f"no HEARTBEAT from the onboard within {ready} s: {self.log()[-2000:]}")

    def heartbeat(self) -> None:
        self.gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def wait(self, match, timeout: float = 20.0, *, heartbeat: bool = True):
        """The first message for which ``match(msg)`` is true (None after ``timeout`` s); sends a GCS
        HEARTBEAT every second meanwhile unless told not to."""
        deadline = time.monotonic() + timeout
        next_hb = 0.0
        while (now := time.monotonic()) < deadline:
            if heartbeat and now >= next_hb:
                self.heartbeat()
                next_hb = now + 1.0
            msg = self.gcs.recv_match(blocking=True, timeout=min(0.1, max(0.0, deadline - now)))
            if msg is None:
                if self.onboard.poll() is not None:
                    raise RuntimeError(f"onboard exited with {self.onboard.returncode}: {self.log()[-2000:]}")
                continue
            if msg.get_type() == "STATUSTEXT":
                self.statustext.append(msg.text)
                self.statustext_msgs.append(msg)
            if match(msg):
                return msg
        return None

    def wait_type(self, mtype: str, timeout: float = 20.0, **kw):
        return self.wait(lambda m: m.get_type() == mtype, timeout, **kw)

    def wait_text(self, fragment: str, timeout: float = 20.0, **kw):
        """The STATUSTEXT containing ``fragment`` (seen before or arriving within ``timeout``)."""
        for text in self.statustext:
            if fragment in text:
                return text
        msg = self.wait(lambda m: m.get_type() == "STATUSTEXT" and fragment in m.text, timeout, **kw)
        return msg.text if msg is not None else None

    def log(self) -> str:
        try:
            return self.onboard.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def close(self) -> None:
        stop(self.onboard, self.sim)
        if self.gcs is not None:
            self.gcs.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ====================================================================== the vehicle side
class VehicleDriver:
    """A PX4-protocol simulator without physics: a vehicle at rest, level, sending what we say.

    ``accept()`` waits for the autopilot and its HEARTBEAT; ``step()`` sends one HIL_SENSOR and
    waits for the HIL_ACTUATOR_CONTROLS of that sample (lockstep), returning the round trip in
    seconds; ``actuators(timeout)`` collects whatever actuator frames arrive (real-time tests).
    """

    def __init__(self, rate_hz: float = 1000.0) -> None:
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(1)
        self.port = self.listener.getsockname()[1]
        self.sock = None
        self.reader = hil_codec.FrameReader()
        self.dt_us = int(round(1e6 / rate_hz))
        self.t_us = 0
        self.seq = 0
        self.last_controls = None
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=51)

    def accept(self, timeout: float = 30.0) -> None:
        self.listener.settimeout(timeout)
        self.sock, _ = self.listener.accept()
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.settimeout(None)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for frame in self._read(deadline - time.monotonic()):
                if frame.msgid == 0:
                    return
        raise TimeoutError("no HEARTBEAT from the autopilot")

    def _read(self, timeout: float):
        ready, _, _ = select.select([self.sock], [], [], max(0.0, timeout))
        if not ready:
            return []
        data = self.sock.recv(65536)
        if not data:
            raise ConnectionError("the autopilot closed the vehicle link")
        self.reader.feed(data)
        return list(self.reader.frames())

    def sensor_frame(self, gyro=(0.0, 0.0, 0.0), accel=(0.0, 0.0, -G)) -> bytes:
        frame = hil_codec.encode_hil_sensor(self.seq, 1, 51, self.t_us, accel[0], accel[1], accel[2],
                                            gyro[0], gyro[1], gyro[2], 0.2, 0.0, 0.4, 1013.25, 0.0, 0.0, 20.0,
                                            0x1FFF, 0)
        self.seq = (self.seq + 1) & 0xFF
        return frame

    def state_frame(self) -> bytes:
        msg = mavlink.MAVLink_hil_state_quaternion_message(self.t_us, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                                           473977419, 85455938, 0, 0, 0, 0, 0, 0, 0, 0, -1000)
        return msg.pack(self.mav)

    def send_sample(self, with_state: bool = False) -> None:
        data = self.sensor_frame()
        if with_state:
            data = self.state_frame() + data
        self.sock.sendall(data)
        self.t_us += self.dt_us

    def step(self, timeout: float = 5.0) -> float:
        """One lockstep sample: the round trip HIL_SENSOR -> HIL_ACTUATOR_CONTROLS, in seconds."""
        t_sample = self.t_us
        start = time.perf_counter()
        self.send_sample(with_state=(t_sample // self.dt_us) % 4 == 0)
        deadline = time.monotonic() + timeout
        while True:
            for frame in self._read(deadline - time.monotonic()):
                if frame.msgid == MSG_HIL_ACTUATOR_CONTROLS:
                    t_us, controls, mode, flags = hil_codec.decode_hil_actuator_controls(frame.payload)
                    if t_us == t_sample:
                        self.last_controls = controls
                        return time.perf_counter() - start
            if time.monotonic() > deadline:
                raise TimeoutError(f"no HIL_ACTUATOR_CONTROLS for sample {t_sample}")

    def actuators(self, duration: float):
        """Every HIL_ACTUATOR_CONTROLS received for ``duration`` s: (wall time, t_us, controls, mode, flags)."""
        out = []
        deadline = time.monotonic() + duration
        while time.monotonic() < deadline:
            for frame in self._read(deadline - time.monotonic()):
                if frame.msgid == MSG_HIL_ACTUATOR_CONTROLS:
                    out.append((time.monotonic(), *hil_codec.decode_hil_actuator_controls(frame.payload)))
        return out

    def run_realtime(self, duration: float, rate_hz: float = 250.0):
        """Send samples in real time at ``rate_hz`` for ``duration`` s, collecting the answers."""
        out = []
        period = 1.0 / rate_hz
        nxt = time.monotonic()
        end = nxt + duration
        while nxt < end:
            self.send_sample(with_state=True)
            nxt += period
            while True:
                left = nxt - time.monotonic()
                if left <= 0:
                    break
                for frame in self._read(left):
                    if frame.msgid == MSG_HIL_ACTUATOR_CONTROLS:
                        out.append((time.monotonic(), *hil_codec.decode_hil_actuator_controls(frame.payload)))
        return out

    def close(self) -> None:
        for s in (self.sock, self.listener):
            if s is not None:
                s.close()


# ====================================================================== a radio made of ptys
class PtyRadio:
    """Two serial device paths joined like a pair of radios, at ``baud`` (8N1: baud/10 bytes/s each way).

    ``a`` and ``b`` are symlinks in ``directory`` to the slave ends of two pseudo-terminals; a
    thread copies between the master ends, no faster than the baud rate (bytes beyond what the
    radio carries wait in the ptys, whose buffers then fill and push back on the writer, as a
    UART does). ``unplug()`` closes both and removes the links (the other side sees EIO);
    ``plug()`` makes new ones under the same paths. ``bytes_ab`` / ``bytes_ba`` count what crossed.
    """

    def __init__(self, directory, baud: int = 57600, name: str = "radio") -> None:
        self.directory = Path(directory)
        self.baud = baud
        self.a = self.directory / f"{name}_a"
        self.b = self.directory / f"{name}_b"
        self.bytes_ab = 0
        self.bytes_ba = 0
        self._fds: list[int] = []
        self._thread = None
        self._stop = threading.Event()
        self.plug()

    @staticmethod
    def _raw(fd: int) -> None:
        import termios
        import tty

        tty.setraw(fd)
        attrs = termios.tcgetattr(fd)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(fd, termios.TCSANOW, attrs)

    def plug(self) -> None:
        m1, s1 = os.openpty()
        m2, s2 = os.openpty()
        for fd in (s1, s2):
            self._raw(fd)
        for link, slave in ((self.a, s1), (self.b, s2)):
            tmp = link.with_suffix(".new")
            if tmp.is_symlink():
                tmp.unlink()
            os.symlink(os.ttyname(slave), tmp)
            os.replace(tmp, link)
        self._fds = [m1, m2, s1, s2]  # keep the slaves open: a pty whose slave is closed reads EIO
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._pump, args=(m1, m2, self._stop), daemon=True)
        self._thread.start()

    def _pump(self, m1: int, m2: int, stop: threading.Event) -> None:
        rate = self.baud / 10.0
        budget = {m1: 0.0, m2: 0.0}
        last = time.monotonic()
        while not stop.is_set():
            now = time.monotonic()
            for fd in budget:
                budget[fd] = min(rate * 0.02, budget[fd] + (now - last) * rate)  # 20 ms of burst, a UART's FIFO
            last = now
            try:
                ready, _, _ = select.select([fd for fd in budget if budget[fd] >= 1.0], [], [], 0.005)
            except (OSError, ValueError):
                return
            for fd in ready:
                try:
                    data = os.read(fd, int(budget[fd]))
                except OSError:
                    return
                budget[fd] -= len(data)
                other = m2 if fd == m1 else m1
                try:
                    os.write(other, data)
                except OSError:
                    return
                if fd == m1:
                    self.bytes_ab += len(data)
                else:
                    self.bytes_ba += len(data)
            if not ready:
                time.sleep(0.002)

    def unplug(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        for fd in self._fds:
            try:
                os.close(fd)
            except OSError:
                pass
        self._fds = []
        for link in (self.a, self.b):
            if link.is_symlink():
                link.unlink()

    close = unplug


# ====================================================================== the flood
def flood_frames(seed: int = 0, target_system: int = 1) -> list[bytes]:
    """A varied set of datagrams: valid requests, NaN sets, garbage, truncated, bit-flipped,
    wrong-CRC, unknown-id and oversized frames."""
    rng = random.Random(seed)
    mav = mavlink.MAVLink(None, srcSystem=200, srcComponent=190)
    good = [
        mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav),
        mav.param_request_read_encode(target_system, 1, b"ARC_GAMMA", -1).pack(mav),
        mav.param_set_encode(target_system, 1, b"ARC_GAMMA", float("nan"), 9).pack(mav),
        mav.param_set_encode(target_system, 1, b"ARC_K", -5.0, 9).pack(mav),
        mav.param_set_encode(target_system, 1, b"NO_SUCH_PARAM", 1.0, 9).pack(mav),
        mav.command_long_encode(target_system, 1, mavlink.MAV_CMD_DO_SET_SERVO, 0, 1, 1500, 0, 0, 0, 0, 0).pack(mav),
        mav.command_long_encode(target_system, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 1e9).pack(mav),
    ]
    out = list(good)
    for frame in good:
        out.append(frame[: rng.randrange(1, len(frame))])                      # truncated
        flipped = bytearray(frame)
        flipped[rng.randrange(1, len(frame))] ^= 1 << rng.randrange(8)
        out.append(bytes(flipped))                                             # bit-flipped
        bad_crc = bytearray(frame)
        bad_crc[-1] ^= 0xFF
        out.append(bytes(bad_crc))                                             # wrong CRC
    out.append(bytes(rng.randrange(256) for _ in range(200)))                  # random bytes
    out.append(hil_codec.pack_frame(0xABCDE, 0, bytes(20), 0, 200, 190))       # unknown message id
    out.append(b"\xfd" * 1000)                                                 # magic bytes only
    return out


def flood(host: str, port: int, rate: float, seconds: float, seed: int = 0, stats: dict | None = None) -> dict:
    """Send :func:`flood_frames` round-robin, one datagram each, at ``rate`` datagrams/s.

    Returns ``{"sent": datagrams, "answers": datagrams the onboard sent back}`` (it answers the
    valid requests among them: PARAM_VALUE, PARAM_ERROR, COMMAND_ACK, STATUSTEXT).
    """
    frames = flood_frames(seed)
    oversized = bytes(random.Random(seed).randrange(256) for _ in range(60000))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setblocking(False)
    stats = {} if stats is None else stats
    answers = 0
    sent = 0
    start = time.monotonic()
    end = start + seconds
    i = 0
    while True:
        now = time.monotonic()
        if now >= end:
            break
        due = int((now - start) * rate)
        while sent < due:
            data = oversized if i % 1000 == 999 else frames[i % len(frames)]
            try:
                sock.sendto(data, (host, port))
            except OSError:
                pass
            sent += 1
            i += 1
        while True:
            try:
                sock.recv(65536)
                answers += 1
            except OSError:
                break
        stats["sent"], stats["answers"] = sent, answers
        time.sleep(0.0005)
    sock.close()
    return stats
