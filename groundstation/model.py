"""The ground station's vehicle-state model: plain Python fed by MAVLink messages, no UI.

``Fleet.handle(msg, now)`` takes every received message (``now`` is the ground station's
monotonic clock, used for ages and rates); it keeps one :class:`VehicleState` per system id
and one :class:`LinkStats` for the link, and returns the discrete events the message caused
(status text, parameter echoes, command acknowledgements, a new vehicle). Actions (fetch
parameters, set one, send a command) queue their MAVLink messages; ``Fleet.tick(now)``
runs retries and returns everything to send. Nothing here does I/O, reads a clock or
imports Textual, so a test drives it with encoded frames and a fake clock.

A stock autopilot that ARC's observer reports on (ARC_AUTOPILOT_GAIN / ARC_AUTOPILOT_AXIS) is an
:class:`~groundstation.autopilot.ObservedAutopilot` in ``Fleet.autopilots``, one per observer,
whatever the observer's and the autopilot's system ids.

Series (estimates, rates, battery) are ring buffers in vehicle time (``time_boot_ms``).

One vehicle's state is :mod:`groundstation.vehicle`, the link's statistics
:mod:`groundstation.link_stats`, the ring buffer :mod:`groundstation.series`; their public
names are re-exported here.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from groundstation.autopilot import ObservedAutopilot
from groundstation.link_stats import LinkStats
from groundstation.series import Series
from groundstation.vehicle import (
    AXES,
    CONTROLLER_NAMES,
    MASS_MODE_NAMES,
    MODE_NAMES,
    MODIFICATION_NAMES,
    NOT_VEHICLES,
    StatusText,
    VehicleState,
)

__all__ = [
    "AXES",
    "CONTROLLER_NAMES",
    "Fleet",
    "LinkStats",
    "MASS_MODE_NAMES",
    "MODE_NAMES",
    "MODIFICATION_NAMES",
    "ObservedAutopilot",
    "Series",
    "StatusText",
    "VehicleAdded",
    "VehicleState",
]


@dataclass(frozen=True)
class VehicleAdded:
    sysid: int


@dataclass
class Fleet:
    """Every vehicle seen on one link, the link's statistics, and what to send next."""

    gcs_sysid: int = 255
    gcs_compid: int = 190
    capacity_bps: float | None = None
    vehicles: dict[int, VehicleState] = field(default_factory=dict)
    autopilots: dict[tuple[int, int], ObservedAutopilot] = field(default_factory=dict)  # by observer (sys, comp)
    link: LinkStats = field(init=False)
    _ignored: set[int] = field(default_factory=set)

    def __post_init__(self) -> None:
        self.link = LinkStats(self.capacity_bps)

    def handle(self, msg, now: float) -> list:
        """Take one received message; return the events it caused."""
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.link.on_bad(now, len(getattr(msg, "data", b"")))
            return []
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        try:
            nbytes = len(msg.get_msgbuf())
        except TypeError:
            nbytes = 0
        self.link.on_frame(now, nbytes, sysid, compid, msg.get_seq(), msg.get_signed())
        if sysid == self.gcs_sysid:
            return []
        events: list = self._autopilots(msg, kind, sysid, compid, now)
        autopilot_beat = kind == "HEARTBEAT" and msg.type not in NOT_VEHICLES
        if sysid in self._ignored:
            if not autopilot_beat:
                return events
            self._ignored.discard(sysid)  # a companion came first; this is the autopilot beside it
        vehicle = self.vehicles.get(sysid)
        if vehicle is None:
            if kind == "HEARTBEAT" and msg.type in NOT_VEHICLES:
                self._ignored.add(sysid)  # another ground station or companion: not a vehicle
                return events
            vehicle = self.vehicles[sysid] = VehicleState(sysid, gcs_sysid=self.gcs_sysid, gcs_compid=self.gcs_compid)
            events.append(VehicleAdded(sysid))
        if kind == "HEARTBEAT" and compid != vehicle.compid and vehicle.heartbeats and msg.type in NOT_VEHICLES:
            return events  # a companion component's heartbeat must not replace the autopilot's
        events += vehicle.handle(msg, now)
        return events

    def _autopilots(self, msg, kind: str, sysid: int, compid: int, now: float) -> list:
        """Feed the observed autopilots: the observer's reports, and the autopilot's own state and answers."""
        if kind in ("ARC_AUTOPILOT_GAIN", "ARC_AUTOPILOT_AXIS") and (sysid, compid) not in self.autopilots:
            self.autopilots[(sysid, compid)] = ObservedAutopilot((sysid, compid))
        events: list = []
        for ap in self.autopilots.values():
            if (sysid, compid) == ap.observer or ap.is_autopilot(sysid, compid):
                events += ap.handle(msg, now)
        return events

    def autopilot(self, sysid: int | None = None) -> ObservedAutopilot | None:
        """The observed autopilot of system ``sysid`` (or whose observer is that system); None: the first."""
        aps = [self.autopilots[k] for k in sorted(self.autopilots)]
        if sysid is not None:
            for ap in aps:
                if ap.target_system == sysid:
                    return ap
            for ap in aps:
                if ap.observer[0] == sysid:
                    return ap
            return None
        named = [ap for ap in aps if ap.target_system is not None]
        return (named or aps or [None])[0]

    def tick(self, now: float) -> list:
        """Retries and queued requests of every vehicle: the messages to send now."""
        out: list = []
        for vehicle in self.vehicles.values():
            out += vehicle.params.tick(now)
            out += vehicle.commands.tick(now)
        for ap in self.autopilots.values():
            out += ap.tick(now)
        return out

    def events(self, now: float) -> list:
        """Events raised by retries running out (collected by :meth:`tick`)."""
        out: list = []
        for vehicle in self.vehicles.values():
            out += vehicle.params.take_events()
            out += vehicle.commands.take_events()
        for ap in self.autopilots.values():
            out += ap.take_events()
        return out

    @property
    def sysids(self) -> list[int]:
        return sorted(self.vehicles)

    def first(self) -> VehicleState | None:
        return self.vehicles[min(self.vehicles)] if self.vehicles else None
