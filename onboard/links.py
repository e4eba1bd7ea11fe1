"""The onboard end of the vehicle link: a client of PX4's simulator protocol (TCP or UDP).

Like PX4 SITL, the autopilot connects to the simulator (retrying until it is up) and sends
HEARTBEAT first.  Raw sockets and ``protocol.hil_codec`` keep the 1 kHz path lean.
"""

from __future__ import annotations

import select
import socket


class VehicleLinkError(RuntimeError):
    pass


def parse_vehicle_link(conn: str):
    """'tcp:HOST:PORT' or 'udpout:HOST:PORT' / 'udp:HOST:PORT' -> (kind, host, port)."""
    parts = conn.split(":")
    if len(parts) != 3:
        raise VehicleLinkError(f"bad vehicle link {conn!r}: expected tcp:HOST:PORT or udpout:HOST:PORT")
    kind, host, port_text = parts
    kind = {"tcp": "tcp", "udp": "udp", "udpout": "udp"}.get(kind)
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if kind is None or not 0 < port < 65536 or not host:
        raise VehicleLinkError(f"bad vehicle link {conn!r}: expected tcp:HOST:PORT or udpout:HOST:PORT")
    return kind, host, port


class VehicleLink:
    """One connection to the simulator; ``connect`` may be called again after ``closed``."""

    def __init__(self, conn: str) -> None:
        self.kind, self.host, self.port = parse_vehicle_link(conn)
        self.sock = None

    @property
    def connected(self) -> bool:
        return self.sock is not None

    def connect(self) -> bool:
        """One attempt; False if the simulator is not there yet."""
        self.close()
        if self.kind == "tcp":
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.settimeout(1.0)
            try:
                sock.connect((self.host, self.port))
            except OSError:
                sock.close()
                return False
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.settimeout(None)
        else:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.connect((self.host, self.port))
        self.sock = sock
        return True

    def recv(self, timeout: float):
        """Bytes, None on timeout, b'' when the simulator closed the link."""
        ready, _, _ = select.select([self.sock], [], [], timeout)
        if not ready:
            return None
        try:
            return self.sock.recv(65536)
        except (ConnectionError, OSError):
            return b""

    def send(self, data: bytes) -> bool:
        try:
            self.sock.send(data) if self.kind == "udp" else self.sock.sendall(data)
            return True
        except OSError:
            return False

    def close(self) -> None:
        if self.sock is not None:
            try:
                self.sock.close()
            finally:
                self.sock = None
