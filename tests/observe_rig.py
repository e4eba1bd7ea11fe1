"""Real processes for the observer's tests: arc-replay, arc-onboard --observe, a relay between them
that records every frame the observer sends the autopilot, and a ground station socket."""

from __future__ import annotations

import os
import select
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from protocol.dialect import mavlink

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def _socket(port: int = 0) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    s.bind(("127.0.0.1", port))
    return s


def free_port() -> int:
    with _socket() as s:
        return s.getsockname()[1]


class Relay(threading.Thread):
    """replay <-> relay <-> observer; ``to_vehicle`` holds every message the observer sent."""

    def __init__(self, observer_port: int) -> None:
        super().__init__(daemon=True)
        self.replay_side, self.observer_side = _socket(), _socket()
        self.port = self.replay_side.getsockname()[1]
        self.observer_addr = ("127.0.0.1", observer_port)
        self.replay_addr = None
        self.to_vehicle: list = []
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.running = True

    def run(self) -> None:
        while self.running:
            ready, _, _ = select.select([self.replay_side, self.observer_side], [], [], 0.1)
            for sock in ready:
                data, addr = sock.recvfrom(65536)
                if sock is self.replay_side:
                    self.replay_addr = addr
                    self.observer_side.sendto(data, self.observer_addr)
                else:
                    self.to_vehicle.extend(m for m in (self.parser.parse_buffer(data) or [])
                                           if m.get_type() != "BAD_DATA")
                    if self.replay_addr is not None:
                        self.replay_side.sendto(data, self.replay_addr)


class Gcs(threading.Thread):
    """A ground station's socket: every message the observer sends it, with its arrival time."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.sock = _socket()
        self.port = self.sock.getsockname()[1]
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.messages: list = []
        self.running = True

    def run(self) -> None:
        while self.running:
            ready, _, _ = select.select([self.sock], [], [], 0.1)
            if ready:
                data, _ = self.sock.recvfrom(65536)
                now = time.monotonic()
                self.messages.extend((now, m) for m in (self.parser.parse_buffer(data) or [])
                                     if m.get_type() != "BAD_DATA")

    def of(self, kind: str, after: float = 0.0) -> list:
        return [m for t, m in list(self.messages) if m.get_type() == kind and t >= after]

    def texts(self) -> list[str]:
        """STATUSTEXTs with their chunks joined."""
        out, parts = [], {}
        for m in self.of("STATUSTEXT"):
            text = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
            if m.id == 0:
                out.append(text)
            else:
                parts.setdefault(m.id, []).append(text)
        return out + ["".join(p) for p in parts.values()]


def start_observer(autopilot: str, vehicle_port: int, gcs_port: int, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "observe.entry", "--observe", autopilot, "--vehicle-link",
                             f"udpin:127.0.0.1:{vehicle_port}", "--gcs", f"udpout:127.0.0.1:{gcs_port}", *extra],
                            cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def start_replay(log, persona: str, port: int, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "observe.replay_cli", str(log), "--as", persona, "--to",
                             f"udpout:127.0.0.1:{port}", *extra],
                            cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def wait_for_line(proc: subprocess.Popen, needle: str, timeout_s: float) -> list[str]:
    """Lines of ``proc``'s output up to the first holding ``needle``; raises on timeout or exit."""
    lines, deadline = [], time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            line = proc.stdout.readline()
            if not line:
                raise AssertionError(f"exited before {needle!r}: " + "".join(lines[-10:]))
            lines.append(line)
            if needle in line:
                return lines
    raise AssertionError(f"no {needle!r} in {timeout_s} s: " + "".join(lines[-10:]))


def stop(proc: subprocess.Popen) -> str:
    if proc.poll() is None:
        proc.terminate()
    try:
        out, _ = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return out or ""
