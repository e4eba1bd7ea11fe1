"""Link benchmarks and test rigs for the onboard process: real processes, real sockets, pty radios.

    python -m harness.bench.link flood       # worst cycle latency, normal vs a 10,000 frame/s GCS flood
    python -m harness.bench.link cost        # what one GCS datagram of each kind costs the loop (in process)
    python -m harness.bench.link bandwidth   # GCS bytes per second on UDP, TCP and a 57600-baud serial link
    python -m harness.bench.link all         # both, one JSON object

What is here (used by the benchmarks and by tests/test_link_*.py):

- :class:`VehicleDriver`: the simulator side of PX4's simulator protocol without physics (a TCP
  server that sends HIL_SENSOR of a vehicle at rest and reads HIL_ACTUATOR_CONTROLS), to measure
  the onboard's cycle latency (send HIL_SENSOR -> HIL_ACTUATOR_CONTROLS back) and to go silent
  on purpose (failsafe tests).
- :class:`PtyRadio`: two pseudo-terminals joined by a thread, throttled to a baud rate, which can
  be unplugged and plugged back (what ``socat pty,link=A pty,link=B`` does, plus the UART's rate);
  each end is a serial device path for ``protocol.links.open_link``.
- :func:`start_onboard` / :func:`start_sim`: the two programs as processes (``python -m ...``);
  onboard/ never imports sim/, it runs it.
- :func:`flood`: a process sending a mix of valid, malformed and oversized frames at a rate.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import random
import select
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from protocol import hil_codec
from sim.vehicle_file import VEHICLES_DIR
from protocol.dialect import mavlink

ROOT = Path(__file__).resolve().parent.parent.parent
HUMMINGBIRD = VEHICLES_DIR / "hummingbird.toml"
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
                            env=dict(os.environ, PYTHONUNBUFFERED="1"), cwd=str(ROOT))
    proc.log_path = log_path
    return proc


def start_sim(port: int, *args: str, workdir: str | os.PathLike, name: str = "sim") -> subprocess.Popen:
    """``python -m sim.cli`` listening on TCP ``port``."""
    log_path = Path(workdir) / f"{name}.log"
    cmd = [sys.executable, "-m", "sim.cli", "--link", f"tcpin:127.0.0.1:{port}", *args]
    proc = subprocess.Popen(cmd, stdout=open(log_path, "ab"), stderr=subprocess.STDOUT,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"), cwd=str(ROOT))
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


# ====================================================================== benchmarks
def _percentiles(samples) -> dict:
    s = sorted(samples)
    n = len(s)
    if not n:
        return {}

    def pick(q):
        return s[min(n - 1, int(q * n))] * 1e6

    return {"n": n, "p50_us": pick(0.5), "p99_us": pick(0.99), "p999_us": pick(0.999), "max_us": s[-1] * 1e6}


def _paced_steps(driver: VehicleDriver, steps: int, rate_hz: float) -> list[float]:
    """``steps`` lockstep samples sent no faster than ``rate_hz`` (a real-time vehicle)."""
    period = 1.0 / rate_hz
    out = []
    nxt = time.perf_counter()
    for _ in range(steps):
        left = nxt - time.perf_counter()
        if left > 0:
            time.sleep(left)
        nxt += period
        out.append(driver.step())
    return out


def measure_flood_latency(steps: int = 3000, flood_rate: float = 10000.0, warmup_steps: int = 1000,
                          seed: int = 0, modes=("lockstep", "paced_1khz"), pin: bool = False) -> dict:
    """Cycle latency of the onboard process (HIL_SENSOR sent -> its HIL_ACTUATOR_CONTROLS back), measured
    from the vehicle side of the link, with a quiet GCS port and while another process floods the GCS
    port with ``flood_rate`` datagrams/s (:func:`flood_frames`: valid requests, NaN sets, garbage,
    truncated, bit-flipped, wrong-CRC, unknown-id frames and 60 kB datagrams).

    Two ways of driving the vehicle link: ``lockstep`` (next sample as soon as the answer is in: no
    idle time at all) and ``paced_1khz`` (a real-time vehicle at 1 kHz: the onboard serves the GCS
    between samples). Returns, per mode, ``{"normal": stats, "flood": stats, "ratio_p99",
    "ratio_max"}`` (stats: n, p50/p99/p99.9/max in us), plus ``"flood"`` (datagrams sent, answers
    received, rate) and ``"onboard_alive"``. With ``pin`` (and two CPUs or more) the onboard gets a
    CPU of its own and the vehicle side and the flood share another (less noise on a quiet machine,
    more on a busy one).
    """
    workdir = tempfile.mkdtemp(prefix="arc-flood-")
    driver = VehicleDriver()
    gcs_port = free_port(socket.SOCK_DGRAM)
    onboard = start_onboard(f"tcp:127.0.0.1:{driver.port}", f"udpin:127.0.0.1:{gcs_port}", "--auto",
                            "--state-dir", os.path.join(workdir, "state"), workdir=workdir)
    flooder = None
    result = {}
    flood_stats = {}
    pinned = pin and _pin(onboard.pid, 1)  # the onboard on its own core, the vehicle side and the flood on another
    own_affinity = os.sched_getaffinity(0) if pinned else None
    if pinned:
        os.sched_setaffinity(0, {0})
    try:
        driver.accept()
        for _ in range(warmup_steps):
            driver.step()

        def run(mode):
            if mode == "lockstep":
                return [driver.step() for _ in range(steps)]
            return _paced_steps(driver, steps, 1000.0)

        quiet = {mode: run(mode) for mode in modes}
        flooder = subprocess.Popen([sys.executable, "-m", "harness.bench.link", "_flood", str(gcs_port),
                                    str(flood_rate), "600", str(seed)], stdout=subprocess.PIPE, text=True,
                                   cwd=str(ROOT))
        if pinned:
            _pin(flooder.pid, 0)
        time.sleep(0.5)  # the flood is running
        start = time.monotonic()
        flooded = {mode: run(mode) for mode in modes}
        flood_seconds = time.monotonic() - start
        alive = onboard.poll() is None
    finally:
        if flooder is not None:
            flooder.terminate()
            try:
                out, _ = flooder.communicate(timeout=10)
                flood_stats = json.loads(out) if out.strip() else {}
            except (subprocess.TimeoutExpired, ValueError):
                flooder.kill()
        driver.close()
        stop(onboard)
        if own_affinity:
            os.sched_setaffinity(0, own_affinity)
    for mode in modes:
        a, b = _percentiles(quiet[mode]), _percentiles(flooded[mode])
        result[mode] = {"normal": a, "flood": b, "ratio_p99": round(b["p99_us"] / a["p99_us"], 3),
                        "ratio_max": round(b["max_us"] / a["max_us"], 3)}
    result["flood"] = {"rate_per_s": flood_rate, "seconds_measured": round(flood_seconds, 2), **flood_stats}
    result["onboard_alive"] = alive
    result["pinned"] = pinned
    result["workdir"] = workdir
    return result


def _pin(pid: int, cpu: int) -> bool:
    """Pin ``pid`` to one CPU when there are at least two (False when not possible)."""
    try:
        if len(os.sched_getaffinity(0)) < 2 or cpu not in os.sched_getaffinity(0):
            return False
        os.sched_setaffinity(pid, {cpu})
        return True
    except (AttributeError, OSError):
        return False


def measure_gcs_message_cost(repeats: int = 300, seed: int = 0) -> dict:
    """What one GCS datagram costs the onboard loop: read, cut into frames, decode, answer (in process).

    Each of :func:`flood_frames` (and a 60 kB datagram) is sent ``repeats`` times to a node's GCS
    port and served as the loop serves it between samples (one datagram per turn). The worst of
    these bounds what a flood can add to a cycle's latency (p99/max on a busy machine include the
    scheduler's preemptions; p50 is the code's). Returns per-kind p50/mean/p99/max in us.
    """
    from onboard.airframe import load_airframe
    from onboard.node.process import NodeConfig, OnboardNode

    port = free_port(socket.SOCK_DGRAM)
    node = OnboardNode(load_airframe(HUMMINGBIRD), NodeConfig(gcs=f"udpin:127.0.0.1:{port}"), log=lambda text: None)
    node.open_gcs()
    names = ["HEARTBEAT", "PARAM_REQUEST_READ", "PARAM_SET NaN", "PARAM_SET negative", "PARAM_SET unknown",
             "COMMAND_LONG unsupported", "COMMAND_LONG takeoff denied"]
    frames = flood_frames(seed)
    kinds = {name: frames[i] for i, name in enumerate(names)}
    kinds["truncated"] = frames[len(names)]
    kinds["bit-flipped"] = frames[len(names) + 1]
    kinds["wrong CRC"] = frames[len(names) + 2]
    kinds["random bytes"] = frames[-3]
    kinds["unknown id"] = frames[-2]
    kinds["oversized 60 kB"] = bytes(random.Random(seed).randrange(256) for _ in range(60000))
    out = {}
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for name, data in kinds.items():
            costs = []
            for _ in range(repeats):
                tx.sendto(data, ("127.0.0.1", port))
                select.select([node.gcs.fileno()], [], [], 1.0)
                node._answer_texts.tokens = node._answer_texts.burst  # measure the full answer every time
                start = time.perf_counter()
                node.service_gcs(max_messages=1)
                while node.gcs.buffered:
                    node.service_gcs(max_messages=1)
                costs.append(time.perf_counter() - start)
                node._gcs_cpu = 1.0  # the CPU share is not what is measured here
            costs.sort()
            out[name] = {"p50_us": round(costs[len(costs) // 2] * 1e6, 1),
                         "mean_us": round(sum(costs) / len(costs) * 1e6, 1),
                         "p99_us": round(costs[int(0.99 * len(costs))] * 1e6, 1),
                         "max_us": round(costs[-1] * 1e6, 1)}
    finally:
        tx.close()
        node.gcs.close()
    return out


def _count_bytes(sock_or_fd, seconds: float) -> int:
    total = 0
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        ready, _, _ = select.select([sock_or_fd], [], [], left)
        if not ready:
            continue
        if isinstance(sock_or_fd, int):
            try:
                total += len(os.read(sock_or_fd, 65536))
            except OSError:
                break
        else:
            total += len(sock_or_fd.recv(65536))
    return total


def measure_link_bandwidth(seconds: float = 4.0, kinds=("udp", "tcp", "serial"), signed: bool = False) -> dict:
    """GCS bytes per second the onboard sends per link type, flying the simulated hummingbird in real time.

    UDP: the onboard sends to our UDP port; TCP: it connects to our TCP server; serial: a
    :class:`PtyRadio` at 57600 baud. Each link is also timed for a full parameter download
    (PARAM_REQUEST_LIST with gap filling, :class:`protocol.param_client.ParamClient`), started
    half-way through. Returns ``{kind: {"bytes_per_s", "capacity_bytes_per_s", "share",
    "param_fetch_s", "params"}}``.
    """
    from protocol.links import open_link
    from protocol.param_client import ParamClient

    results = {}
    for kind in kinds:
        workdir = tempfile.mkdtemp(prefix=f"arc-bw-{kind}-")
        port = free_port()
        sim = start_sim(port, "--realtime", workdir=workdir)
        radio = listener = gcs = None
        extra = ["--realtime", "--auto"] + (["--signing-passphrase", "bench"] if signed else [])
        key = None
        if signed:
            from protocol.signing import key_from_passphrase
            key = key_from_passphrase("bench")
        try:
            if kind == "udp":
                gcs = open_link("udpin:127.0.0.1:0", 255, 190, signing_key=key)
                gcs_conn = f"udpout:127.0.0.1:{gcs.port.getsockname()[1]}"
                capacity = None
            elif kind == "tcp":
                tport = free_port()
                gcs_conn = f"tcpin:127.0.0.1:{tport}"
                capacity = None
            else:
                radio = PtyRadio(workdir, 57600)
                gcs_conn = f"{radio.a}:57600"
                gcs = open_link(f"{radio.b}:57600", 255, 190, signing_key=key)
                capacity = 5760.0
            onboard = start_onboard(f"tcp:127.0.0.1:{port}", gcs_conn, *extra, workdir=workdir)
            if kind == "tcp":
                deadline = time.monotonic() + 20
                while gcs is None:
                    try:
                        with contextlib.redirect_stdout(io.StringIO()):  # pymavlink prints its retries
                            gcs = open_link(f"tcp:127.0.0.1:{tport}", 255, 190, signing_key=key)
                    except Exception:
                        if time.monotonic() > deadline:
                            raise
                        time.sleep(0.1)
            # Wait for the stream, then count every byte for ``seconds`` (telemetry only: no requests).
            gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=20)
            time.sleep(1.0)
            while gcs.recv_msg() is not None:
                pass
            before = gcs.mav.total_bytes_received
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                gcs.recv_match(blocking=True, timeout=0.05)
            stream_bps = (gcs.mav.total_bytes_received - before) / seconds
            client = ParamClient(gcs.mav.send, 1, 1)
            t0 = time.monotonic()
            values = client.fetch_all(gcs, timeout=30)
            fetch_s = time.monotonic() - t0
            results[kind] = {"bytes_per_s": round(stream_bps, 1), "capacity_bytes_per_s": capacity,
                             "share": round(stream_bps / capacity, 3) if capacity else None,
                             "param_fetch_s": round(fetch_s, 3), "params": len(values), "signed": signed}
        finally:
            if gcs is not None:
                gcs.close()
            stop(locals().get("onboard"), sim)
            if radio is not None:
                radio.close()
    return results


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m harness.bench.link", description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=["flood", "cost", "bandwidth", "all", "_flood"])
    ap.add_argument("rest", nargs="*")
    ap.add_argument("--signed", action="store_true", help="bandwidth with a signed GCS link")
    ap.add_argument("--pin", action="store_true", help="flood: pin the onboard to CPU 1, the rest to CPU 0")
    args = ap.parse_args(argv)
    if args.what == "_flood":  # internal: the flooding process
        port, rate, seconds, seed = args.rest
        import signal

        stats = {}
        signal.signal(signal.SIGTERM, lambda *_: (print(json.dumps(stats), flush=True), os._exit(0)))
        flood("127.0.0.1", int(port), float(rate), float(seconds), int(seed), stats)
        print(json.dumps(stats))
        return 0
    out = {}
    if args.what in ("flood", "all"):
        out["flood_latency"] = measure_flood_latency(pin=args.pin)
    if args.what in ("cost", "all"):
        out["gcs_message_cost"] = measure_gcs_message_cost()
    if args.what in ("bandwidth", "all"):
        out["bandwidth"] = measure_link_bandwidth(signed=args.signed)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
