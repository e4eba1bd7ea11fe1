"""Parameters of one vehicle as the ground station sees them: fetch, edit, files.

:class:`ParamSync` is a tick-driven state machine on top of
:class:`protocol.param_client.ParamClient` (which builds the requests and keeps the values):
``fetch`` sends PARAM_REQUEST_LIST, ``handle`` takes PARAM_VALUE / PARAM_ERROR, and ``tick(now)``
fills gaps the way MAVProxy and QGroundControl do: after ``retry_interval`` s without
progress it asks for the missing indices with PARAM_REQUEST_READ, ``batch`` at a time, each
at most ``tries`` times. Edits are validated against :data:`protocol.params.PARAMS` before
they are sent, tracked pending -> confirmed | failed, and resent while unanswered.

It never blocks and never reads a clock: the ground station's link thread calls ``tick``
and sends what it returns, so the same code serves the TUI and the headless CLI.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from os import PathLike

from protocol.param_client import ParamClient, save_params
from protocol.params import PARAMS, ParamDef, ParamErrorCode, by_name, coerce, float32, validate

__all__ = ["FetchEvent", "ParamEdit", "ParamEvent", "ParamRow", "ParamSync", "read_param_file"]

PENDING, CONFIRMED, FAILED = "pending", "confirmed", "failed"


def read_param_file(path: str | PathLike) -> dict[str, float]:
    """``{name: value}`` of a parameter file in either format the ground stations write:
    QGroundControl's (``SYSID<TAB>COMPID<TAB>NAME<TAB>VALUE<TAB>TYPE`` per line) or MAVProxy's
    (``NAME VALUE``, also ``NAME,VALUE``, hexadecimal ``0x..`` too); ``#`` starts a comment.
    ValueError names the bad line."""
    values: dict[str, float] = {}
    with open(path, encoding="ascii", errors="replace") as f:
        for lineno, line in enumerate(f, 1):
            words = line.split("#", 1)[0].replace(",", " ").split()
            if not words:
                continue
            if len(words) == 5:  # QGroundControl: vehicle id, component id, name, value, MAV_PARAM_TYPE
                if not all(w.isdigit() for w in (words[0], words[1], words[4])):
                    raise ValueError(f"{path}:{lineno}: expected 'SYSID COMPID NAME VALUE TYPE', got {line.strip()!r}")
                name, text = words[2], words[3]
            elif len(words) == 2:
                name, text = words
            else:
                raise ValueError(f"{path}:{lineno}: expected 'NAME VALUE' or 'SYSID COMPID NAME VALUE TYPE', "
                                 f"got {line.strip()!r}")
            try:
                values[name] = float(int(text, 16)) if text.lower().startswith("0x") else float(text)
            except ValueError:
                raise ValueError(f"{path}:{lineno}: {text!r} is not a number") from None
    return values
IDLE, FETCHING, COMPLETE = "idle", "fetching", "complete"


@dataclass
class ParamEdit:
    name: str
    value: float
    status: str = PENDING
    reason: str = ""
    sent_t: float = 0.0
    tries: int = 1
    echoed_old: float | int | None = None  # the target echoed its unchanged value


@dataclass(frozen=True)
class ParamEvent:
    """An edit changed state (pending, confirmed, failed)."""

    sysid: int
    name: str
    value: float | int | None
    status: str
    reason: str = ""


@dataclass(frozen=True)
class FetchEvent:
    """The parameter list fetch changed state (fetching, complete, failed)."""

    sysid: int
    status: str
    received: int
    count: int | None
    reason: str = ""


@dataclass(frozen=True)
class ParamRow:
    name: str
    value: float | int | None
    defn: ParamDef | None
    status: str
    reason: str

    @property
    def unit(self) -> str:
        return self.defn.unit if self.defn else ""

    @property
    def description(self) -> str:
        return self.defn.description if self.defn else ""

    @property
    def is_default(self) -> bool:
        return self.defn is not None and self.value is not None and coerce(self.defn, self.defn.default) == self.value


def _definition(name: str, table) -> ParamDef | None:
    try:
        return by_name(name, table)
    except KeyError:
        return None


class ParamSync:
    """Parameter list, edits and files for one vehicle; see the module docstring."""

    def __init__(
        self,
        sysid: int,
        compid: int = 1,
        table: tuple[ParamDef, ...] = PARAMS,
        *,
        retry_interval: float = 1.0,
        tries: int = 3,
        batch: int = 10,
        fetch_timeout: float = 30.0,
        set_timeout: float = 1.0,
    ) -> None:
        self.sysid = sysid
        self.table = table
        self.retry_interval = retry_interval
        self.tries = tries
        self.batch = batch
        self.fetch_timeout = fetch_timeout
        self.set_timeout = set_timeout
        self._out: list = []
        self._events: list = []
        self.client = ParamClient(self._out.append, sysid, compid)
        self.edits: dict[str, ParamEdit] = {}
        self.fetch_status = IDLE
        self.fetch_reason = ""
        self._fetch_t0 = 0.0
        self._last_progress = 0.0
        self._list_tries = 0
        self._tried: dict[int, int] = {}
        self._outstanding: set[int] = set()

    @property
    def target_component(self) -> int:
        return self.client.target_component

    @target_component.setter
    def target_component(self, compid: int) -> None:
        self.client.target_component = compid

    @property
    def values(self) -> dict[str, float | int]:
        return self.client.values

    @property
    def count(self) -> int | None:
        return self.client.count

    @property
    def received(self) -> int:
        return len(self.client.names)

    def definition(self, name: str) -> ParamDef | None:
        return _definition(name, self.table)

    # ------------------------------------------------------------ fetch

    def fetch(self, now: float) -> None:
        """(Re)start fetching the whole list."""
        self.client.names.clear()
        self.client.count = None
        self.fetch_status = FETCHING
        self.fetch_reason = ""
        self._fetch_t0 = self._last_progress = now
        self._list_tries = 1
        self._tried.clear()
        self._outstanding = set()
        self.client.request_list()
        self._fetch_event()

    def _fetch_event(self) -> None:
        self._events.append(FetchEvent(self.sysid, self.fetch_status, self.received, self.count, self.fetch_reason))

    def _fail_fetch(self, reason: str) -> None:
        self.fetch_status, self.fetch_reason = FAILED, reason
        self._fetch_event()

    def _tick_fetch(self, now: float) -> None:
        client = self.client
        if client.complete:
            self.fetch_status = COMPLETE
            self._fetch_event()
            return
        if now - self._fetch_t0 >= self.fetch_timeout:
            self._fail_fetch(f"timed out with {len(client.missing)} of {client.count} missing")
            return
        answered = self._outstanding and not self._outstanding.intersection(client.missing)
        stalled = now - self._last_progress >= self.retry_interval
        if not (answered or stalled):
            return
        if client.count is None:
            if self._list_tries >= self.tries:
                self._fail_fetch(f"no PARAM_VALUE from system {self.sysid}")
                return
            self._list_tries += 1
            client.request_list()
        else:
            pending = [i for i in client.missing if self._tried.get(i, 0) < self.tries][: self.batch]
            if not pending:
                self._fail_fetch(f"{len(client.missing)} of {client.count} missing after {self.tries} tries")
                return
            for i in pending:
                self._tried[i] = self._tried.get(i, 0) + 1
                client.request_read(index=i)
            self._outstanding = set(pending)
        self._last_progress = now

    # ------------------------------------------------------------ edits

    def set(self, name: str, value: float, now: float, *, check: bool = True) -> tuple[bool, str]:
        """Send PARAM_SET; with ``check`` refuse (without sending) what the table refuses."""
        defn = self.definition(name)
        if check:
            if defn is not None:
                ok, _code, reason = validate(name, value, self.table)
                if not ok:
                    return False, reason
            elif name not in self.values:
                return False, f"no parameter named {name!r}"
        if defn is not None:
            self.client.types.setdefault(name, defn.mav_type)
        self.edits[name] = ParamEdit(name, float(value), sent_t=now)
        self.client.request_set(name, value)
        self._events.append(ParamEvent(self.sysid, name, value, PENDING))
        return True, ""

    def read(self, name: str) -> None:
        """Ask for one value again (PARAM_REQUEST_READ by name)."""
        self.client.request_read(name)

    def _finish(self, edit: ParamEdit, status: str, reason: str = "") -> None:
        edit.status, edit.reason = status, reason
        self._events.append(ParamEvent(self.sysid, edit.name, self.values.get(edit.name), status, reason))

    def _tick_edits(self, now: float) -> None:
        for edit in self.edits.values():
            if edit.status != PENDING or now - edit.sent_t < self.set_timeout:
                continue
            if edit.echoed_old is not None:
                self._finish(edit, FAILED, f"refused, value stays {edit.echoed_old:g}")
            elif edit.tries < self.tries:
                edit.tries += 1
                edit.sent_t = now
                self.client.request_set(edit.name, edit.value)
            else:
                self._finish(edit, FAILED, f"no answer after {self.tries} tries")

    def revert_to_defaults(self, now: float, names=None) -> list[str]:
        """PARAM_SET every known parameter (or those in ``names``) that is not at its default."""
        sent = []
        for defn in self.table:
            if names is not None and defn.name not in names:
                continue
            current = self.values.get(defn.name)
            if current is None or current == coerce(defn, defn.default) or defn.read_only:
                continue
            ok, _ = self.set(defn.name, defn.default, now)
            if ok:
                sent.append(defn.name)
        return sent

    # ------------------------------------------------------------ files

    def save(self, path: str | PathLike) -> int:
        """Write the values received so far (MAVProxy format); return how many."""
        save_params(path, self.values, self.table)
        return len(self.values)

    def differences(self, path: str | PathLike) -> tuple[list[tuple[str, float | None, float]], list[tuple[str, str]]]:
        """What loading the file would change: ([(name, current or None, new)], [(name, reason refused)]),
        without sending anything. Refused: a value the table refuses, or a name the vehicle does not have.

        Raises ValueError for a malformed file (naming the line) and OSError when it cannot be read.
        """
        changes, refused = [], []
        for name, value in read_param_file(path).items():
            defn = self.definition(name)
            current = self.values.get(name)
            if not math.isfinite(value):
                refused.append((name, f"{value!r} is not a finite number"))
                continue
            if defn is not None:
                ok, _code, reason = validate(name, value, self.table)
                if not ok:
                    refused.append((name, reason))
                    continue
                if current is not None and coerce(defn, value) == current:
                    continue
            elif current is None:
                refused.append((name, f"no parameter named {name!r}"))
                continue
            elif float32(value) == float32(current):
                continue
            changes.append((name, current, value))
        return changes, refused

    def load(self, path: str | PathLike, now: float) -> tuple[list[str], list[tuple[str, str]]]:
        """Send the file's values that differ from the vehicle's; return (sent, [(name, reason refused)]).

        Raises ValueError for a malformed file (naming the line) and OSError when it cannot be read.
        """
        changes, refused = self.differences(path)
        sent = []
        for name, _current, value in changes:
            ok, reason = self.set(name, value, now)
            if ok:
                sent.append(name)
            else:
                refused.append((name, reason))
        return sent, refused

    # ------------------------------------------------------------ messages in / out

    def handle(self, msg, now: float) -> list:
        if not self.client.handle(msg):
            return []
        if self.fetch_status == FETCHING:
            self._last_progress = now
        name = msg.param_id
        edit = self.edits.get(name)
        if edit is not None and edit.status == PENDING:
            if msg.get_type() == "PARAM_ERROR":
                try:
                    code = ParamErrorCode(msg.error).name
                except ValueError:
                    code = f"error {msg.error}"
                self._finish(edit, FAILED, f"refused by the vehicle ({code})")
            elif msg.param_value == float32(edit.value):
                self._finish(edit, CONFIRMED)
            else:
                edit.echoed_old = self.values.get(name)  # wait (until set_timeout) for the PARAM_ERROR saying why
        if self.fetch_status == FETCHING and self.client.complete:
            self.fetch_status = COMPLETE
            self._fetch_event()
        return self.take_events()

    def tick(self, now: float) -> list:
        if self.fetch_status == FETCHING:
            self._tick_fetch(now)
        self._tick_edits(now)
        out, self._out[:] = list(self._out), []
        return out

    def take_events(self) -> list:
        events, self._events[:] = list(self._events), []
        return events

    # ------------------------------------------------------------ the table view

    def rows(self, text_filter: str = "") -> list[ParamRow]:
        """Every parameter the vehicle reported (in its index order), then edits not echoed yet."""
        by_index = sorted(self.client.names.items())
        names = [n for _, n in by_index] + sorted(n for n in self.values if n not in self.client.names.values())
        names += [n for n in self.edits if n not in self.values]
        needle = text_filter.strip().upper()
        rows = []
        for name in names:
            if needle and needle not in name.upper():
                continue
            edit = self.edits.get(name)
            rows.append(
                ParamRow(name, self.values.get(name), self.definition(name),
                         edit.status if edit else "", edit.reason if edit else "")
            )
        return rows

