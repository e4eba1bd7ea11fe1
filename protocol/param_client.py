"""The ground-station end of the MAVLink parameter protocol, and parameter files.

:class:`ParamClient` is a pure state machine (``request_*`` send through
``link_send``; ``handle(msg)`` takes what arrives), usable from a GUI's receive
thread. Its blocking helpers ``fetch_all``, ``set`` and ``get`` drive it over a
pymavlink connection, reading with ``conn.recv_match`` (which drops other
messages while they wait: use them from scripts, not next to another reader).

INT32 values are read as C-cast floats, matching :mod:`protocol.param_server`.

Parameter files use MAVProxy's format: one ``NAME VALUE`` per line, ``#`` starts a
comment, commas count as spaces (``param load`` / ``param save`` in MAVProxy).
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from os import PathLike

from protocol.dialect import mavlink
from protocol.param_server import param_id_bytes
from protocol.params import ParamDef, ParamErrorCode, float32

__all__ = ["ParamClient", "ParamError", "format_value", "load_params", "save_params"]

_REAL_TYPES = (mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_REAL64)
_POLL = 0.05  # s, longest wait inside one recv_match so deadlines are kept


class ParamError(Exception):
    """A parameter could not be read or set; ``code`` is MAVLink's MAV_PARAM_ERROR when known."""

    def __init__(self, message: str, name: str | None = None, code: ParamErrorCode | None = None) -> None:
        super().__init__(message)
        self.name = name
        self.code = code


def _reading(msg) -> float | int:
    """The number a PARAM_VALUE carries (C-cast encoding: INT types hold the integer as a float)."""
    v = msg.param_value
    return v if msg.param_type in _REAL_TYPES or not math.isfinite(v) else int(v)


def _code(error_msg) -> ParamErrorCode | None:
    try:
        return ParamErrorCode(error_msg.error)
    except ValueError:
        return None


def _reason(error_msg) -> str:
    code = _code(error_msg)
    return code.name if code is not None else f"error {error_msg.error}"


class ParamClient:
    """Parameters of one component (``target_component`` 0: any component of the system)."""

    def __init__(self, link_send: Callable[[object], None], target_system: int, target_component: int) -> None:
        self.send = link_send
        self.target_system = target_system
        self.target_component = target_component
        self.values: dict[str, float | int] = {}
        self.types: dict[str, int] = {}
        self.names: dict[int, str] = {}  # param_index -> name
        self.count: int | None = None
        self.last_error = None  # the last PARAM_ERROR from the target

    # ------------------------------------------------------------ state machine

    def request_list(self) -> None:
        """Ask for every parameter (PARAM_REQUEST_LIST)."""
        self.send(mavlink.MAVLink_param_request_list_message(self.target_system, self.target_component))

    def request_read(self, name: str = "", index: int = -1) -> None:
        """Ask for one parameter, by ``index`` when it is >= 0, else by ``name``."""
        self.send(
            mavlink.MAVLink_param_request_read_message(
                self.target_system, self.target_component, param_id_bytes(name), index
            )
        )

    def request_set(self, name: str, value: float) -> None:
        """Send PARAM_SET (type as last reported for ``name``, REAL32 if never seen)."""
        ptype = self.types.get(name, mavlink.MAV_PARAM_TYPE_REAL32)
        self.send(
            mavlink.MAVLink_param_set_message(
                self.target_system, self.target_component, param_id_bytes(name), float(value), ptype
            )
        )

    def _from_target(self, msg) -> bool:
        return msg.get_srcSystem() == self.target_system and self.target_component in (0, msg.get_srcComponent())

    def handle(self, msg) -> bool:
        """Take a received message; True if it was a PARAM_VALUE or PARAM_ERROR from the target."""
        kind = msg.get_type()
        if kind not in ("PARAM_VALUE", "PARAM_ERROR") or not self._from_target(msg):
            return False
        if kind == "PARAM_ERROR":
            self.last_error = msg
            return True
        self.values[msg.param_id] = _reading(msg)
        self.types[msg.param_id] = msg.param_type
        self.count = msg.param_count
        if 0 <= msg.param_index < msg.param_count:
            self.names[msg.param_index] = msg.param_id
        return True

    @property
    def missing(self) -> list[int]:
        """Indices not received yet (all unknown before the first PARAM_VALUE)."""
        if self.count is None:
            return []
        return [i for i in range(self.count) if i not in self.names]

    @property
    def complete(self) -> bool:
        """True once every index of the list has been received."""
        return self.count is not None and not self.missing

    # ------------------------------------------------------------ blocking helpers

    def _recv(self, conn, deadline: float):
        wait = min(_POLL, max(0.0, deadline - time.monotonic()))
        msg = conn.recv_match(type=["PARAM_VALUE", "PARAM_ERROR"], blocking=True, timeout=wait)
        return msg if msg is not None and self.handle(msg) else None

    def fetch_all(
        self, conn, timeout: float = 30.0, *, retry_interval: float = 1.0, tries: int = 3, batch: int = 10
    ) -> dict[str, float | int]:
        """Every parameter of the target, as ``{name: value}``.

        Sends PARAM_REQUEST_LIST and collects the stream. When nothing arrives for
        ``retry_interval`` s, requests the missing indices with PARAM_REQUEST_READ,
        ``batch`` at a time, each at most ``tries`` times (MAVProxy does the same);
        repeats the list request if nothing at all came back. Raises ParamError when
        indices are still missing after their tries, or after ``timeout`` s.
        """
        self.names.clear()
        self.values.clear()
        self.count = None
        deadline = time.monotonic() + timeout
        list_tries, tried = 1, {}
        outstanding: set[int] = set()
        self.request_list()
        last_progress = time.monotonic()
        while True:
            if self._recv(conn, deadline) is not None:
                last_progress = time.monotonic()
            if self.complete:
                return dict(self.values)
            if time.monotonic() >= deadline:
                raise ParamError(f"parameter fetch timed out with {len(self.missing)} of {self.count} missing")
            batch_answered = outstanding and not outstanding.intersection(self.missing)
            stalled = time.monotonic() - last_progress >= retry_interval
            if not (batch_answered or stalled):
                continue
            if self.count is None:
                if list_tries >= tries:
                    raise ParamError(f"no PARAM_VALUE from {self.target_system}/{self.target_component}")
                list_tries += 1
                self.request_list()
            else:
                pending = [i for i in self.missing if tried.get(i, 0) < tries][:batch]
                if not pending:
                    raise ParamError(f"{len(self.missing)} of {self.count} parameters missing after {tries} tries")
                for i in pending:
                    tried[i] = tried.get(i, 0) + 1
                    self.request_read(index=i)
                outstanding = set(pending)
            last_progress = time.monotonic()

    def set(self, conn, name: str, value: float, timeout: float = 1.0, *, tries: int = 3) -> float | int:
        """Set ``name`` and return the value the target confirms (float32-rounded for REAL32).

        Resends PARAM_SET every ``timeout`` s, ``tries`` times. Raises ParamError with
        the target's MAV_PARAM_ERROR code when it refuses (or without one when it only
        echoes the old value), and when nothing answers.
        """
        wanted = float32(value)
        refused = None
        for _ in range(tries):
            self.request_set(name, value)
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                msg = self._recv(conn, deadline)
                if msg is None:
                    continue
                if msg.get_type() == "PARAM_ERROR" and msg.param_id == name:
                    raise ParamError(f"{name}: set to {value} refused ({_reason(msg)})", name, _code(msg))
                if msg.get_type() == "PARAM_VALUE" and msg.param_id == name:
                    if msg.param_value == wanted:
                        return self.values[name]
                    refused = msg  # the old value echoed: wait for the PARAM_ERROR that says why
            if refused is not None:
                raise ParamError(f"{name}: set to {value} refused, value stays {_reading(refused)}", name)
        raise ParamError(f"{name}: no answer to PARAM_SET after {tries} tries", name)

    def get(self, conn, name: str, timeout: float = 1.0, *, tries: int = 3) -> float | int:
        """Read one parameter by name (PARAM_REQUEST_READ), ``tries`` times ``timeout`` s."""
        for _ in range(tries):
            self.request_read(name)
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                msg = self._recv(conn, deadline)
                if msg is None or msg.param_id != name:
                    continue
                if msg.get_type() == "PARAM_ERROR":
                    raise ParamError(f"{name}: {_reason(msg)}", name, _code(msg))
                return self.values[name]
        raise ParamError(f"{name}: no answer to PARAM_REQUEST_READ after {tries} tries", name)


# ---------------------------------------------------------------- parameter files


def format_value(value: float | int) -> str:
    """Shortest decimal text that reads back as the same float32 (integers without a point)."""
    if isinstance(value, int) or (math.isfinite(value) and float(value).is_integer() and abs(value) < 2**24):
        return str(int(value))
    for digits in range(6, 10):
        text = f"{value:.{digits}g}"
        if float32(float(text)) == float32(value):
            return text
    return repr(float(value))


def save_params(path: str | PathLike, values: Mapping[str, float | int], table: tuple[ParamDef, ...] | None = None) -> None:
    """Write ``values`` sorted by name in MAVProxy's format; with ``table``, unit and description as comments."""
    docs = {p.name: p for p in table or ()}
    lines = ["# ARC parameters (MAVProxy format: NAME VALUE)"]
    for name in sorted(values):
        line = f"{name:<16} {format_value(values[name])}"
        if name in docs:
            p = docs[name]
            line = f"{line:<32} # {p.unit + ': ' if p.unit else ''}{p.description}"
        lines.append(line)
    with open(path, "w", encoding="ascii") as f:
        f.write("\n".join(lines) + "\n")


def load_params(path: str | PathLike) -> dict[str, float]:
    """Read a MAVProxy parameter file into ``{name: value}``; ValueError names the bad line."""
    values: dict[str, float] = {}
    with open(path, encoding="ascii", errors="replace") as f:
        for lineno, line in enumerate(f, 1):
            words = line.split("#", 1)[0].replace(",", " ").split()
            if not words:
                continue
            if len(words) != 2:
                raise ValueError(f"{path}:{lineno}: expected 'NAME VALUE', got {line.strip()!r}")
            name, text = words
            try:
                values[name] = float(int(text, 16)) if text.lower().startswith("0x") else float(text)
            except ValueError:
                raise ValueError(f"{path}:{lineno}: {text!r} is not a number") from None
    return values
