"""The ground station's link: one reader thread that feeds the :class:`~groundstation.model.Fleet`.

:class:`GroundStation` opens a link (``protocol.links.open_link``, with a tlog of every frame),
and runs one thread that receives, updates the model under ``lock``, sends the ground
station's HEARTBEAT at 1 Hz and whatever the model queued (parameter and command requests,
with their retries). Listeners get the discrete events (status text, parameter and command
results, new vehicles, link up/down) in that thread: the TUI forwards them with
``post_message``; the CLI waits on the model with :meth:`GroundStation.wait`.

Nothing here imports Textual. The actions (``fetch_params``, ``set_param``, ``run``) are
safe to call from any thread; so are ``autopilot_plan`` and ``apply_autopilot`` (the observed
autopilot's gains, :mod:`groundstation.autopilot`).
"""
from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from groundstation.commands import Action, CommandState, action
from groundstation.model import Fleet, VehicleState
from protocol.dialect import mavlink

__all__ = ["GroundStation", "LinkEvent", "default_tlog_path"]

GCS_SYSID = 255
GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190, as QGroundControl and MAVProxy
LINK_TIMEOUT_S = 3.0


@dataclass(frozen=True)
class LinkEvent:
    up: bool
    description: str


def default_tlog_path(now: float | None = None) -> Path:
    """``$ARC_GCS_LOG_DIR`` (default ``~/.local/state/arc/tlogs``)/arc-gcs-YYYYmmdd-HHMMSS[-N].tlog, a new file."""
    base = os.environ.get("ARC_GCS_LOG_DIR") or os.path.join(
        os.environ.get("XDG_STATE_HOME") or os.path.expanduser("~/.local/state"), "arc", "tlogs"
    )
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now))
    path, n = Path(base) / f"arc-gcs-{stamp}.tlog", 1
    while path.exists():  # two links (or two runs) in the same second
        n += 1
        path = Path(base) / f"arc-gcs-{stamp}-{n}.tlog"
    return path


class GroundStation:
    """A link, its reader thread and the vehicle-state model; see the module docstring.

    ``connection`` is either a connection string (``udpin:0.0.0.0:14550``, ``udpout:HOST:PORT``,
    ``tcp:HOST:PORT``, ``DEVICE:BAUD``) or an already open connection-like object with
    ``recv_match``, ``mav.send`` and ``close`` (a pymavlink connection, or
    :class:`groundstation.replay.ReplayConnection`). ``tlog`` is a path, True for
    :func:`default_tlog_path`, or None/False for no log. ``clock`` is the monotonic clock the
    model's ages and rates use.
    """

    def __init__(
        self,
        connection,
        *,
        sysid: int = GCS_SYSID,
        compid: int = GCS_COMPID,
        tlog: str | os.PathLike | bool | None = None,
        clock: Callable[[], float] = time.monotonic,
        heartbeat: bool = True,
    ) -> None:
        self.sysid = sysid
        self.compid = compid
        self.clock = clock
        self.heartbeat = heartbeat
        self.lock = threading.RLock()
        self.listeners: list[Callable[[object], None]] = []
        self.tlog_path: Path | None = None
        if isinstance(connection, str):
            from protocol.links import open_link

            if tlog is True:
                tlog = default_tlog_path()
            if tlog:
                self.tlog_path = Path(tlog)
                self.tlog_path.parent.mkdir(parents=True, exist_ok=True)
            self.conn = open_link(connection, sysid, compid, tlog_path=self.tlog_path)
            self.description = connection
            endpoint = self.conn.endpoint
            if endpoint.kind in ("udpin", "tcpin") and endpoint.port == 0:  # say which port was bound
                self.description = f"{endpoint.kind}:{endpoint.host}:{self.conn.port.getsockname()[1]}"
        else:
            self.conn = connection
            self.description = getattr(connection, "description", type(connection).__name__)
        endpoint = getattr(self.conn, "endpoint", None)
        capacity = endpoint.baud / 10.0 if endpoint is not None and endpoint.kind == "serial" else None
        self.signing = getattr(getattr(self.conn.mav, "signing", None), "secret_key", None) is not None
        self.fleet = Fleet(gcs_sysid=sysid, gcs_compid=compid, capacity_bps=capacity)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._next_heartbeat = 0.0
        self._link_up = False
        self.sent = 0
        self.errors: list[str] = []

    # ------------------------------------------------------------ lifecycle

    def start(self) -> GroundStation:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="arc-gcs-link", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._thread = None
        try:
            self.conn.close()
        except Exception:  # noqa: BLE001 - closing a broken link must not raise at exit
            pass

    def __enter__(self) -> GroundStation:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # ------------------------------------------------------------ the thread

    def _emit(self, events) -> None:
        for event in events:
            for listener in list(self.listeners):
                try:
                    listener(event)
                except Exception:  # noqa: BLE001 - a listener bug must not stop the link
                    pass

    def _send(self, msg) -> None:
        try:
            self.conn.mav.send(msg)
            self.sent += 1
        except (OSError, ValueError) as e:
            if len(self.errors) < 100:
                self.errors.append(f"send {msg.get_type()}: {e}")

    def pump(self, max_messages: int = 200, timeout: float = 0.02) -> int:
        """Receive what is there (waiting up to ``timeout`` s for the first), tick, send; return #received."""
        events: list = []
        n = 0
        msg = self._recv(timeout)
        while msg is not None:
            now = self.clock()
            with self.lock:
                events += self.fleet.handle(msg, now)
            n += 1
            if n >= max_messages:
                break
            msg = self._recv(0.0)
        now = self.clock()
        with self.lock:
            outgoing = self.fleet.tick(now)
            events += self.fleet.events(now)
            link_age = self.fleet.link.age(now)
        up = link_age is not None and link_age < LINK_TIMEOUT_S
        if up != self._link_up:
            self._link_up = up
            events.append(LinkEvent(up, self.description))
        if self.heartbeat and now >= self._next_heartbeat:
            self._next_heartbeat = now + 1.0
            outgoing.insert(0, mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3))
        for out in outgoing:
            self._send(out)
        self._emit(events)
        return n

    def _recv(self, timeout: float):
        try:
            if timeout <= 0.0:
                return self.conn.recv_match(blocking=False)
            return self.conn.recv_match(blocking=True, timeout=timeout)
        except (OSError, ValueError) as e:  # a closed socket, a serial unplugged
            if len(self.errors) < 100:
                self.errors.append(f"receive: {e}")
            time.sleep(min(timeout, 0.05) if timeout > 0 else 0.0)
            return None

    def _run(self) -> None:
        while not self._stop.is_set():
            self.pump()

    # ------------------------------------------------------------ reading the model

    def vehicle(self, sysid: int | None = None) -> VehicleState | None:
        """The vehicle ``sysid`` (None: the lowest system id seen), or None."""
        with self.lock:
            if sysid is None:
                return self.fleet.first()
            return self.fleet.vehicles.get(sysid)

    def wait(self, predicate: Callable[[], object], timeout: float, poll: float = 0.02):
        """Wait (with the thread running) until ``predicate()`` under the lock is truthy; return it or None."""
        deadline = time.monotonic() + timeout
        while True:
            with self.lock:
                value = predicate()
            if value:
                return value
            if time.monotonic() >= deadline:
                return None
            if self.running:
                time.sleep(poll)
            else:
                self.pump(timeout=poll)

    def wait_vehicle(self, sysid: int | None = None, timeout: float = 10.0) -> VehicleState | None:
        """Wait for a HEARTBEAT from ``sysid`` (None: any vehicle)."""
        def seen():
            v = self.fleet.vehicles.get(sysid) if sysid is not None else self.fleet.first()
            return v if v is not None and v.heartbeats else None
        return self.wait(seen, timeout)

    # ------------------------------------------------------------ actions

    def fetch_params(self, sysid: int) -> None:
        with self.lock:
            self.fleet.vehicles[sysid].params.fetch(self.clock())

    def read_param(self, sysid: int, name: str) -> None:
        with self.lock:
            self.fleet.vehicles[sysid].params.read(name)

    def set_param(self, sysid: int, name: str, value: float, *, check: bool = True) -> tuple[bool, str]:
        """PARAM_SET (validated first unless ``check`` is False); ``(False, reason)`` when refused here."""
        with self.lock:
            return self.fleet.vehicles[sysid].params.set(name, value, self.clock(), check=check)

    def run(self, sysid: int, act: Action | str, values: tuple[float, ...] = ()) -> CommandState | tuple[bool, str]:
        """Do a registered action: a COMMAND_LONG (returns its CommandState) or a PARAM_SET ((ok, reason))."""
        act = action(act) if isinstance(act, str) else act
        kind, what, arg = act.build(values)
        if kind == "param":
            return self.set_param(sysid, what, arg)
        with self.lock:
            return self.fleet.vehicles[sysid].commands.send(act.id, what, arg, self.clock())

    def autopilot_plan(self, sysid: int | None = None, *, in_flight: bool = False):
        """The plan applying ARC's suggestion to the observed autopilot ``sysid`` (None: the first) takes."""
        from groundstation.autopilot import ApplyPlan

        with self.lock:
            ap = self.fleet.autopilot(sysid)
            if ap is None:
                return ApplyPlan(refused="no observer has reported an autopilot")
            return ap.plan(self.clock(), in_flight=in_flight)

    def apply_autopilot(self, plan, sysid: int | None = None) -> list[str]:
        """Send ``plan``'s PARAM_SETs to the observed autopilot; the names sent (none for a refused plan)."""
        with self.lock:
            ap = self.fleet.autopilot(sysid)
            return [] if ap is None else ap.apply(plan, self.clock())
