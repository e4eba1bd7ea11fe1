"""The onboard end of the vehicle link: a client of PX4's simulator protocol (TCP or UDP).

Like PX4 SITL, the autopilot connects to the simulator (retrying until it is up) and sends
HEARTBEAT first.  Raw sockets and ``protocol.hil_codec`` keep the 1 kHz path lean.
"""

from __future__ import annotations

import collections
import select
import socket
import time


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


_DONTWAIT = getattr(socket, "MSG_DONTWAIT", 0)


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

    def read(self) -> bytes:
        """Bytes from a socket select() found readable; b'' when the simulator closed the link."""
        try:
            return self.sock.recv(65536)
        except (ConnectionError, OSError):
            return b""

    def read_ready(self):
        """Bytes already waiting, without blocking: None if there are none, b'' when the simulator
        closed the link (in lockstep the next sample is often there once the actuators are sent)."""
        if not _DONTWAIT:  # no non-blocking flag on this platform: the caller selects
            return None
        try:
            return self.sock.recv(65536, _DONTWAIT)
        except BlockingIOError:
            return None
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


MAX_DATAGRAM = 4096   # bytes: a GCS sends one frame (<= 280 bytes) or a few per datagram
STREAM_CHUNK = 1024   # bytes read from a serial port or TCP stream per call
MAX_UDP_CLIENTS = 4   # udpin answers the most recent senders of valid frames, at most this many


class _BadData:
    """What ``GcsLink.recv`` returns for bytes that held no valid frame."""

    def get_type(self) -> str:
        return "BAD_DATA"


_BAD = _BadData()


def _remember_client(conn, addr) -> None:
    """udpin: answer ``addr`` (it sent a valid frame); forget the oldest when there are too many."""
    conn.clients.add(addr)
    conn.clients_last_alive[addr] = time.time()
    if len(conn.clients) > MAX_UDP_CLIENTS:
        oldest = min(conn.clients, key=lambda a: conn.clients_last_alive.get(a, 0.0))
        conn.clients.discard(oldest)
        conn.clients_last_alive.pop(oldest, None)


class GcsLink:
    """The GCS end of the onboard process: a ``protocol.links`` connection that comes back.

    ``open()`` tries once (a serial radio may not be plugged in yet, a ``tcp:`` GCS not up yet);
    after an I/O error (unplugged radio: EIO) the connection is closed and ``maybe_reopen(now)``
    tries again every ``retry_s`` s until the device is back. Signing is applied on every
    (re)open. ``secure`` is True for serial ports unless forced (SETUP_SIGNING is only taken from
    a secure link). ``bytes_sent`` / ``bytes_received`` count everything, for bandwidth figures.
    """

    def __init__(self, conn: str, system_id: int, *, key: bytes | None = None, accept_unsigned=None,
                 tlog: str | None = None, secure: bool | None = None, log=None, retry_s: float = 1.0) -> None:
        from protocol.links import parse_connection

        self.spec = conn
        self.endpoint = parse_connection(conn)
        self.system_id = system_id
        self.key = key
        self.accept_unsigned = accept_unsigned
        self.tlog = tlog
        self.secure_override = secure
        self.log = log or (lambda text: None)
        self.retry_s = retry_s
        self.conn = None
        self.next_try = 0.0
        self.opens = 0
        self.losses = 0
        self.bytes_sent = 0
        self.frames_dropped = 0
        self.rejected_before = 0  # signing rejections of connections already closed
        self.datagrams_oversized = 0
        self.signing_floor = 0  # signing timestamps never go below this (saved across restarts)
        self._tlog_opened = False
        from protocol.hil_codec import FrameReader

        self.reader = FrameReader()
        self._frames = collections.deque()

    # ------------------------------------------------------------------ state
    @property
    def kind(self) -> str:
        return {"udpin": "udp", "udpout": "udp", "tcp": "tcp", "tcpin": "tcp"}.get(self.endpoint.kind, "serial")

    @property
    def capacity(self) -> float | None:
        """Bytes per second the link carries (serial: baud / 10), None when unbounded."""
        from protocol.telemetry import serial_capacity

        return serial_capacity(self.endpoint.baud) if self.kind == "serial" else None

    @property
    def secure(self) -> bool:
        return self.kind == "serial" if self.secure_override is None else bool(self.secure_override)

    @property
    def up(self) -> bool:
        return self.conn is not None

    def fileno(self):
        conn = self.conn
        if conn is None:
            return None
        fd = getattr(conn, "fd", None)
        if fd is not None:
            return fd
        port = getattr(conn, "port", None)
        return port.fileno() if port is not None and hasattr(port, "fileno") else None

    @property
    def buffered(self) -> bool:
        """True when frames already read wait to be handled (select() cannot see them)."""
        return bool(self._frames)

    @property
    def crc_errors(self) -> int:
        return self.reader.crc_errors

    @property
    def bytes_dropped(self) -> int:
        """Received bytes that were not part of a valid frame (garbage, damaged frames, unknown ids)."""
        return self.reader.bytes_dropped

    @property
    def signing_rejected(self) -> int:
        guard = getattr(self.conn, "signing_guard", None) if self.conn is not None else None
        return self.rejected_before + (guard.rejected if guard is not None else 0)

    # ------------------------------------------------------------------ open / close
    def open(self) -> bool:
        from protocol.links import LinkError, open_link

        try:
            self.conn = open_link(self.spec, self.system_id, 1, signing_key=self.key,
                                  accept_unsigned=self.accept_unsigned, secure=self.secure_override,
                                  tlog_path=self.tlog, tlog_append=self._tlog_opened)
        except LinkError as exc:
            if self.opens == 0 and self.next_try == 0.0:
                self.log(f"arc-onboard: GCS link {self.spec} not available ({exc}); retrying")
            self.conn = None
            return False
        self._tlog_opened = True
        self._apply_signing_floor()
        self.opens += 1
        if self.opens > 1:
            self.log(f"arc-onboard: GCS link {self.spec} reopened")
        return True

    def _apply_signing_floor(self) -> None:
        signing = self.conn.mav.signing
        if signing.secret_key is not None and signing.timestamp < self.signing_floor:
            signing.timestamp = self.signing_floor

    @property
    def signing_timestamp(self) -> int:
        """The next signing timestamp (10 us units since 2015), never less than ``signing_floor``."""
        if self.conn is not None and self.conn.mav.signing.secret_key is not None:
            return max(self.conn.mav.signing.timestamp, self.signing_floor)
        return self.signing_floor

    def maybe_reopen(self, now: float) -> bool:
        """Try to reopen a lost link, at most every ``retry_s``; True when it is up (again)."""
        if self.conn is not None:
            return True
        if now < self.next_try:
            return False
        self.next_try = now + self.retry_s
        return self.open()

    def lost(self, now: float, why: str) -> None:
        """Close after an I/O error and schedule a reopen."""
        if self.conn is None:
            return
        self.losses += 1
        self.log(f"arc-onboard: GCS link {self.spec} lost ({why}); will reopen it when it comes back")
        self.close()
        self.next_try = now + self.retry_s

    def close(self) -> None:
        conn, self.conn = self.conn, None
        self._frames.clear()
        self.reader.discard()
        if conn is None:
            return
        guard = getattr(conn, "signing_guard", None)
        if guard is not None:
            self.rejected_before += guard.rejected
        if conn.mav.signing.secret_key is not None:
            self.signing_floor = max(self.signing_floor, conn.mav.signing.timestamp)
        try:
            conn.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ signing
    def set_key(self, key: bytes | None) -> None:
        """Sign with ``key`` from now on (None: stop signing), on this and every reopened connection."""
        from protocol.signing import attach, detach

        self.key = key
        if self.conn is None:
            return
        guard = getattr(self.conn, "signing_guard", None)
        if guard is not None:
            self.rejected_before += guard.rejected
        if key is None:
            detach(self.conn)
        else:
            attach(self.conn, key, accept_unsigned=self.accept_unsigned)
            self._apply_signing_floor()

    # ------------------------------------------------------------------ traffic
    def _read(self):
        """One read: a UDP datagram (at most ``MAX_DATAGRAM`` bytes are looked at), or up to ``STREAM_CHUNK``
        bytes of a stream. Valid frames go to the queue; returns the number of bytes read."""
        conn = self.conn
        if self.endpoint.kind in ("udpin", "udpout"):
            try:
                data, addr = conn.port.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return 0
            except ConnectionRefusedError:  # udpout: an ICMP from a port nobody listens on
                return 0
            if len(data) > MAX_DATAGRAM:
                self.datagrams_oversized += 1
                self.reader.bytes_dropped += len(data)
                return len(data)
            self.reader.feed(data)
            found = 0
            for frame in self.reader.frames():
                self._frames.append(frame.raw)
                found += 1
            self.reader.discard()
            if found and conn.udp_server:
                _remember_client(conn, addr)
            return len(data)
        sock = getattr(conn, "port", None) if self.endpoint.kind in ("tcp", "tcpin") else None
        if sock is None:  # serial, or tcpin before its client came (pymavlink accepts inside recv)
            data = conn.recv(STREAM_CHUNK)
        else:
            try:
                data = sock.recv(STREAM_CHUNK)
            except (BlockingIOError, InterruptedError):
                return 0
            except (ConnectionResetError, ConnectionAbortedError, BrokenPipeError):
                # A GCS that went away while we were sending answers with a reset instead of an
                # EOF; for tcpin that is the same as an EOF (closing the whole link here would
                # close the listening socket too, and reset a new GCS already waiting in its backlog).
                if self.endpoint.kind != "tcpin":
                    raise
                data = b""
            if not data:  # EOF (pymavlink cannot tell it from "nothing yet")
                if self.endpoint.kind == "tcpin":  # keep listening; the next GCS is accepted at once
                    sock.close()
                    conn.port = None
                    conn.fd = conn.listen.fileno()
                    self.log(f"arc-onboard: GCS disconnected from {self.spec}; listening")
                    return 0
                raise ConnectionResetError("the GCS closed the TCP connection")
        if not data:
            return 0
        self.reader.feed(data)
        for frame in self.reader.frames():
            self._frames.append(frame.raw)
        return len(data)

    def recv(self, now: float):
        """The next message (a ``BAD_DATA`` message for frames that fail to decode or verify), None
        when nothing came in; closes the link on an I/O error.

        Frames are cut from the bytes by the fast resynchronising reader (protocol.hil_codec,
        CRC checked in C), so garbage costs little; only CRC-valid frames reach pymavlink, one per
        call, which decodes them and checks their signature.
        """
        conn = self.conn
        if conn is None:
            return None
        frames = self._frames
        if not frames:
            try:
                n = self._read()
            except (OSError, ValueError) as exc:  # SerialException is an OSError
                self.lost(now, str(exc) or type(exc).__name__)
                return None
            if not frames:
                return _BAD if n else None
        raw = frames.popleft()
        mav = conn.mav
        try:
            msg = mav.decode(bytearray(raw))
        except Exception as exc:  # MAVError: invalid signature, unpack errors
            from protocol.dialect import mavlink

            return mavlink.MAVLink_bad_data(bytearray(raw), str(exc))
        mav.total_packets_received += 1
        if mav.callback is not None:  # the tlog
            mav.callback(msg, *(mav.callback_args or ()), **(mav.callback_kwargs or {}))
        return msg

    def send(self, msg, now: float = 0.0) -> int:
        """Pack and send ``msg``; the bytes it took (0 when the link is down or the frame was dropped)."""
        conn = self.conn
        if conn is None:
            return 0
        try:
            before = conn.mav.total_bytes_sent
            conn.mav.send(msg)
            n = conn.mav.total_bytes_sent - before
        except OSError as exc:
            if self.kind == "serial":
                self.lost(now, str(exc) or type(exc).__name__)
            else:
                self.frames_dropped += 1  # e.g. ECONNREFUSED on udpout while no GCS listens
            return 0
        self.bytes_sent += n
        return n
