"""MAVLink 2 message signing on a link: keys, the accept policy, and a verifier that counts rejections.

A signed MAVLink 2 frame ends with 13 bytes: link id (1), timestamp (6, units of 10 us since
2015-01-01 UTC) and the first 6 bytes of SHA-256(secret_key + header + payload + CRC + link id +
timestamp) (https://mavlink.io/en/guide/message_signing.html).

Keys are 32 bytes: from a key file (32 raw bytes, or 64 hex digits as text) or from a passphrase
as MAVProxy derives it (``signing key PASSPHRASE``: SHA-256 of the passphrase), so MAVProxy and
ARC agree on a key from the same passphrase.

:func:`attach` puts signing on a pymavlink connection: every frame sent is signed, and a received
frame is accepted when its signature verifies and its timestamp is newer than the last one of its
stream (link id, system, component). Frames that fail are handled by a policy: the onboard lets
read-only traffic through unsigned (HEARTBEAT, PARAM_REQUEST_*, ...), so a GCS without the key can
still watch, and drops every frame that changes something (PARAM_SET, COMMAND_LONG/INT, SET_*,
SETUP_SIGNING, ...); :class:`SigningGuard` counts what it dropped, and why.

pymavlink's own ``check_signature`` records a stream's timestamp before checking the signature,
so one forged frame with a far-future timestamp locks the real sender out; the guard checks the
signature first and only then moves the stream's timestamp.
"""
from __future__ import annotations

import hashlib
import hmac
import os
import struct
import time
from collections.abc import Callable, Iterable
from os import PathLike

from protocol.dialect import mavlink

__all__ = [
    "KEY_LEN",
    "SENSITIVE_IDS",
    "SigningError",
    "SigningGuard",
    "attach",
    "key_from_passphrase",
    "load_key_file",
    "resolve_key",
    "signing_timestamp",
    "write_key_file",
]

KEY_LEN = 32
EPOCH_2015 = 1420070400  # 2015-01-01T00:00:00Z, the signing timestamp's epoch
NEW_STREAM_WINDOW = 6_000_000  # 10-us units: a new stream may lag our clock by at most 60 s (as pymavlink)

_SIG_STAMP = struct.Struct("<IH")

# Frames that change the vehicle: never accepted unsigned or badly signed while a key is set.
_SENSITIVE_NAMES = {
    "PARAM_SET", "PARAM_EXT_SET", "COMMAND_LONG", "COMMAND_INT", "SETUP_SIGNING",
    "FILE_TRANSFER_PROTOCOL", "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_COUNT",
    "MISSION_CLEAR_ALL", "MISSION_WRITE_PARTIAL_LIST", "MISSION_SET_CURRENT",
    "RC_CHANNELS_OVERRIDE", "MANUAL_CONTROL", "PARAM_MAP_RC", "LOG_ERASE",
}
SENSITIVE_IDS: frozenset[int] = frozenset(
    msgid for msgid, cls in mavlink.mavlink_map.items()
    if cls.msgname in _SENSITIVE_NAMES or cls.msgname.startswith("SET_")
)
# Frames a GCS lets through unsigned (MAVProxy's choice: the radio's own reports).
RADIO_IDS: frozenset[int] = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS, 166})  # 166: RADIO (ardupilotmega)


class SigningError(ValueError):
    """A key file or passphrase cannot be used."""


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte key MAVProxy derives from a passphrase: SHA-256 of its bytes (UTF-8; ASCII as MAVProxy)."""
    if not isinstance(passphrase, str) or not passphrase:
        raise SigningError("empty signing passphrase")
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def load_key_file(path: str | PathLike) -> bytes:
    """Read a key file: exactly 32 raw bytes, or 64 hexadecimal digits (whitespace ignored)."""
    try:
        data = open(path, "rb").read()
    except OSError as e:
        raise SigningError(f"cannot read signing key file {path}: {e.strerror or e}") from e
    if len(data) == KEY_LEN:
        return data
    text = b"".join(data.split())
    if len(text) == 2 * KEY_LEN:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise SigningError(f"signing key file {path}: expected 32 raw bytes or 64 hex digits, got {len(data)} bytes")


def write_key_file(path: str | PathLike, key: bytes) -> None:
    """Write ``key`` as 32 raw bytes, readable by the owner only, atomically."""
    if len(key) != KEY_LEN:
        raise SigningError(f"a signing key is {KEY_LEN} bytes, got {len(key)}")
    tmp = f"{os.fspath(path)}.tmp{os.getpid()}"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.write(fd, bytes(key))
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)


def resolve_key(key_file: str | PathLike | None = None, passphrase: str | None = None) -> bytes | None:
    """The key from a key file or a passphrase (at most one of them), or None for no signing."""
    if key_file is not None and passphrase is not None:
        raise SigningError("give a signing key file or a passphrase, not both")
    if key_file is not None:
        return load_key_file(key_file)
    if passphrase is not None:
        return key_from_passphrase(passphrase)
    return None


def signing_timestamp(now: float | None = None) -> int:
    """The signing clock: 10-us units since 2015-01-01 UTC, from the wall clock."""
    now = time.time() if now is None else now
    return int((max(now, EPOCH_2015) - EPOCH_2015) * 100_000)


class SigningGuard:
    """Signature checks and the accept policy of one link; counts every frame it drops.

    ``accept_unsigned(msgid) -> bool`` decides about a frame that is unsigned, badly signed or
    replayed (default: nothing but the radio's RADIO_STATUS, as MAVProxy). Counters: ``rejected``
    (frames dropped), of them ``unsigned``, ``bad_signature`` and ``replayed``; ``accepted_unsigned``
    (let through by the policy); ``good`` (verified). ``last_rejected`` is the id of the last drop.
    """

    def __init__(self, key: bytes, accept_unsigned: Callable[[int], bool] | None = None) -> None:
        if len(key) != KEY_LEN:
            raise SigningError(f"a signing key is {KEY_LEN} bytes, got {len(key)}")
        self.key = bytes(key)
        self.accept_unsigned = accept_unsigned or (lambda msgid: msgid in RADIO_IDS)
        self.streams: dict[tuple[int, int, int], int] = {}
        self.rejected = self.unsigned = self.bad_signature = self.replayed = 0
        self.accepted_unsigned = 0
        self.good = 0
        self.last_rejected: int | None = None
        self._verdict: str | None = None  # what check() found for the frame being decoded
        self._mav = None

    # pymavlink calls these two from MAVLink.decode() ------------------------------------------
    def check(self, msgbuf, src_system: int, src_component: int) -> bool:
        """Verify the signature of a signed frame, then its timestamp (replaces ``MAVLink.check_signature``)."""
        link_id = msgbuf[-13]
        tlow, thigh = _SIG_STAMP.unpack(bytes(msgbuf[-12:-6]))
        stamp = tlow | (thigh << 32)
        digest = hashlib.sha256(self.key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
            self._verdict = "bad"
            return False
        stream = (link_id, src_system, src_component)
        last = self.streams.get(stream)
        mav = self._mav
        if last is not None and stamp <= last:
            self._verdict = "replay"
            return False
        if last is None and mav is not None and stamp + NEW_STREAM_WINDOW < mav.signing.timestamp:
            self._verdict = "replay"  # a new stream from the past: a recording being played back
            return False
        self.streams[stream] = stamp
        if mav is not None and stamp > mav.signing.timestamp:
            mav.signing.timestamp = stamp
        self._verdict = None
        self.good += 1
        return True

    def allow(self, _mav, msgid: int) -> bool:
        """pymavlink's ``allow_unsigned_callback``: the policy for a frame that did not verify."""
        verdict, self._verdict = self._verdict, None
        if self.accept_unsigned(msgid):
            self.accepted_unsigned += 1
            return True
        self.rejected += 1
        self.last_rejected = msgid
        if verdict == "bad":
            self.bad_signature += 1
        elif verdict == "replay":
            self.replayed += 1
        else:
            self.unsigned += 1
        return False

    def counters(self) -> dict[str, int]:
        return {"rejected": self.rejected, "unsigned": self.unsigned, "bad_signature": self.bad_signature,
                "replayed": self.replayed, "accepted_unsigned": self.accepted_unsigned, "good": self.good}


def sensitive_only(msgid: int) -> bool:
    """The onboard's policy: everything but :data:`SENSITIVE_IDS` may arrive unsigned."""
    return msgid not in SENSITIVE_IDS


def attach(
    conn,
    key: bytes,
    *,
    accept_unsigned: Callable[[int], bool] | None = None,
    link_id: int = 0,
    initial_timestamp: int | None = None,
) -> SigningGuard:
    """Sign everything ``conn`` (a pymavlink connection, or a bare ``MAVLink``) sends, check what it receives.

    Returns the :class:`SigningGuard` (also ``conn.signing_guard``). The outgoing timestamp starts
    at the wall clock (:func:`signing_timestamp`) and only grows.
    """
    mav = getattr(conn, "mav", conn)
    guard = SigningGuard(key, accept_unsigned)
    guard._mav = mav
    signing = mav.signing
    signing.secret_key = guard.key
    signing.sign_outgoing = True
    signing.link_id = link_id & 0xFF
    signing.timestamp = max(signing.timestamp, signing_timestamp() if initial_timestamp is None else initial_timestamp)
    signing.allow_unsigned_callback = guard.allow
    mav.check_signature = guard.check  # instance attribute: MAVLink.decode calls self.check_signature
    conn.signing_guard = guard
    return guard


def detach(conn) -> None:
    """Stop signing on ``conn`` (sent frames unsigned, received ones no longer checked)."""
    mav = getattr(conn, "mav", conn)
    mav.signing.secret_key = None
    mav.signing.sign_outgoing = False
    mav.signing.allow_unsigned_callback = None
    mav.__dict__.pop("check_signature", None)
    conn.signing_guard = None


def names(ids: Iterable[int]) -> list[str]:
    """Message names of ids (for messages and docs)."""
    return sorted(mavlink.mavlink_map[i].msgname for i in ids if i in mavlink.mavlink_map)
