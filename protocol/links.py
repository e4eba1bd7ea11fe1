"""Open MAVLink links from connection strings, on top of ``pymavlink.mavutil``.

Connection strings (validated here, before mavutil sees them)::

    udpin:HOST:PORT     listen for UDP (a GCS link served by the vehicle: udpin:0.0.0.0:14550)
    udpout:HOST:PORT    send UDP to HOST:PORT (replies come back to our ephemeral port)
    udp:HOST:PORT       legacy form: listen if ``input`` else send
    tcp:HOST:PORT       connect to a TCP server (the vehicle link: tcp:127.0.0.1:4560)
    tcpin:HOST:PORT     accept one TCP client (the simulator side: tcpin:0.0.0.0:4560)
    DEVICE:BAUD         serial port, e.g. /dev/ttyUSB0:57600 (or DEVICE with ``baud=``)

Port 0 is accepted for ``udpin``/``tcpin`` and binds an ephemeral port. Every link
speaks MAVLink 2 with the ARC dialect. With ``signing_key`` every frame sent is signed
and received frames are checked (:mod:`protocol.signing`). A link is *secure* (it may
carry SETUP_SIGNING) when it is a serial port (a radio or USB cable in the user's hand),
unless told otherwise. Serial links never block the caller: frames the port cannot take
now are queued (up to ``SERIAL_QUEUE_BYTES``) and the rest dropped and counted, so a
stalled radio cannot stall a control loop.
"""
from __future__ import annotations

import errno
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from os import PathLike

from protocol.dialect import DIALECT_NAME, use_in_mavutil
from protocol.tlog import TlogWriter

__all__ = ["DEFAULT_BAUD", "Endpoint", "LinkError", "SerialWriter", "open_link", "parse_connection"]

DEFAULT_BAUD = 57600  # the thesis's XBee/UART radio
SERIAL_QUEUE_BYTES = 2048  # a serial link holds at most this much not yet taken by the port
_NETWORK_KINDS = ("udpin", "udpout", "udp", "tcp", "tcpin")
_LISTENING = ("udpin", "tcpin")
_HOST = re.compile(r"^[A-Za-z0-9](?:[A-Za-z0-9.\-_]*[A-Za-z0-9])?$")
_WINDOWS_PORT = re.compile(r"^COM\d+$", re.IGNORECASE)


class LinkError(Exception):
    """A connection string is malformed, or the link cannot be opened."""


@dataclass(frozen=True)
class Endpoint:
    """A parsed connection string."""

    kind: str  # udpin | udpout | tcp | tcpin | serial ("udp:" is resolved to udpin/udpout)
    host: str | None = None
    port: int | None = None
    device: str | None = None
    baud: int | None = None

    @property
    def mavutil_device(self) -> str:
        """The device string ``mavutil.mavlink_connection`` takes."""
        return self.device if self.kind == "serial" else f"{self.kind}:{self.host}:{self.port}"


def _int(text: str, what: str, conn: str) -> int:
    if not text.isdigit():
        raise LinkError(f"{conn!r}: {what} must be a whole number, got {text!r}")
    return int(text)


def parse_connection(conn: str, *, input: bool = True, baud: int | None = None) -> Endpoint:  # noqa: A002
    """Parse and validate a connection string; raise :class:`LinkError` saying what is wrong."""
    if not isinstance(conn, str) or not conn.strip():
        raise LinkError("empty connection string (expected e.g. udpin:0.0.0.0:14550, tcp:127.0.0.1:4560, /dev/ttyUSB0:57600)")
    conn = conn.strip()
    scheme, sep, rest = conn.partition(":")
    if scheme.lower() in _NETWORK_KINDS:
        kind = scheme.lower()
        if kind == "udp":
            kind = "udpin" if input else "udpout"
        parts = rest.split(":")
        if len(parts) != 2:
            raise LinkError(f"{conn!r}: expected {scheme}:HOST:PORT")
        host, port_text = parts
        if not _HOST.match(host):
            raise LinkError(f"{conn!r}: {host!r} is not a host name or IPv4 address")
        port = _int(port_text, "port", conn)
        lowest = 0 if kind in _LISTENING else 1
        if not lowest <= port <= 65535:
            raise LinkError(f"{conn!r}: port {port} outside {lowest}..65535")
        if baud is not None:
            raise LinkError(f"{conn!r}: a baud rate only applies to serial links")
        return Endpoint(kind, host=host, port=port)

    device, given_baud = conn, None
    if sep and (conn.startswith("/") or _WINDOWS_PORT.match(scheme)):
        device, _, baud_text = conn.rpartition(":")
        given_baud = _int(baud_text, "baud rate", conn)
    if not (device.startswith("/") or _WINDOWS_PORT.match(device)):
        if sep:
            raise LinkError(
                f"{conn!r}: unknown link type {scheme!r} (use udpin:, udpout:, tcp:, tcpin: or a serial DEVICE:BAUD)"
            )
        raise LinkError(f"{conn!r}: not a serial device path (use e.g. /dev/ttyUSB0:57600) nor a network link")
    if given_baud is not None and baud is not None and given_baud != baud:
        raise LinkError(f"{conn!r}: baud rate {given_baud} in the string disagrees with baud={baud}")
    rate = given_baud if given_baud is not None else (baud if baud is not None else DEFAULT_BAUD)
    if rate <= 0:
        raise LinkError(f"{conn!r}: baud rate must be positive")
    return Endpoint("serial", device=device, baud=rate)


def _log_to(conn, tlog: TlogWriter) -> None:
    """Log every frame the connection receives and sends (as MAVProxy does); close the log with the link."""

    def log(msg) -> None:
        if msg.get_type() != "BAD_DATA":
            tlog.write(msg.get_msgbuf())

    def close() -> None:
        close_link()
        tlog.close()

    close_link = conn.close
    conn.mav.set_callback(log)
    conn.mav.set_send_callback(log)
    conn.close = close
    conn.tlog = tlog


class SerialWriter:
    """Non-blocking writes to a serial port's file descriptor, whole frames or nothing.

    Replaces ``mavserial.write`` (pyserial blocks, or spins with ``write_timeout=0``, when the
    port's buffer is full). Bytes the port does not take now wait in a queue of at most
    ``limit`` bytes, sent first on the next write or :meth:`flush`; a frame that does not fit
    is dropped (``dropped`` counts them). An I/O error (the device is gone) is raised as OSError.
    """

    def __init__(self, fd: int, limit: int = SERIAL_QUEUE_BYTES) -> None:
        self.fd = fd
        self.limit = limit
        self.pending = bytearray()
        self.dropped = 0
        self.bytes_written = 0
        os.set_blocking(fd, False)

    def _push(self, data) -> int:
        try:
            n = os.write(self.fd, data)
        except BlockingIOError:
            return 0
        except OSError as e:
            if e.errno in (errno.EAGAIN, errno.EINTR):
                return 0
            raise
        self.bytes_written += n
        return n

    def flush(self) -> None:
        if self.pending:
            n = self._push(self.pending)
            del self.pending[:n]

    def __call__(self, buf) -> int:
        self.flush()
        if self.pending:
            if len(self.pending) + len(buf) > self.limit:
                self.dropped += 1
                return 0
            self.pending += buf
            return len(buf)
        n = self._push(buf)
        if n < len(buf):
            self.pending += memoryview(buf)[n:]
        return len(buf)


def open_link(
    conn: str,
    source_system: int,
    source_component: int,
    *,
    input: bool = True,  # noqa: A002 - mavutil's name
    tlog_path: str | PathLike | None = None,
    baud: int | None = None,
    signing_key: bytes | None = None,
    accept_unsigned: Callable[[int], bool] | None = None,
    link_id: int = 0,
    secure: bool | None = None,
    tlog_append: bool = False,
):
    """Open a MAVLink 2 link with the ARC dialect; return the ``mavutil`` connection.

    ``input`` only matters for the legacy ``udp:`` form. With ``tlog_path`` every
    frame received or sent through ``conn.mav`` is logged there (``conn.tlog``,
    closed with the link); bytes written directly (``conn.write``, the lean HIL
    codec) are not: log them with ``conn.tlog.write(frame)`` if wanted. Raises :class:`LinkError` for a
    malformed string or a link that cannot be opened.

    With ``signing_key`` (32 bytes, see :func:`protocol.signing.resolve_key`) the link signs
    what it sends and checks what it receives; ``accept_unsigned(msgid)`` says which frames may
    arrive unsigned (default: RADIO_STATUS only); ``conn.signing_guard`` counts rejections.
    ``conn.secure`` is ``secure``, or True for serial ports when not given. ``tlog_append``
    adds to an existing tlog (a reopened link) instead of starting it afresh.
    """
    if not (1 <= source_system <= 255 and 0 <= source_component <= 255):
        raise LinkError(f"source system/component {source_system}/{source_component} outside 1..255 / 0..255")
    endpoint = parse_connection(conn, input=input, baud=baud)
    if endpoint.kind == "serial" and not os.path.exists(endpoint.device):
        raise LinkError(f"{conn!r}: serial device {endpoint.device} does not exist")

    use_in_mavutil()
    from pymavlink import mavutil

    ids = dict(source_system=source_system, source_component=source_component)
    try:
        if endpoint.kind == "serial":  # directly: mavutil would take a path with ':' in it for UDP
            link = mavutil.mavserial(endpoint.device, baud=endpoint.baud, **ids)
        else:
            link = mavutil.mavlink_connection(endpoint.mavutil_device, dialect=DIALECT_NAME, **ids)
    except Exception as e:  # OSError, serial.SerialException, ...
        raise LinkError(f"cannot open {conn!r}: {e}") from e
    link.endpoint = endpoint
    link.secure = (endpoint.kind == "serial") if secure is None else bool(secure)
    link.signing_guard = None
    if endpoint.kind == "serial" and link.fd is not None:
        link.serial_writer = link.write = SerialWriter(link.fd)
    if signing_key is not None:
        from protocol.signing import attach

        attach(link, signing_key, accept_unsigned=accept_unsigned, link_id=link_id)
    if tlog_path is not None:
        _log_to(link, TlogWriter(tlog_path, append=tlog_append))
    return link
