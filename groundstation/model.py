"""The ground station's vehicle-state model: plain Python fed by MAVLink messages, no UI.

``Fleet.handle(msg, now)`` takes every received message (``now`` is the ground station's
monotonic clock, used for ages and rates); it keeps one :class:`VehicleState` per system id
and one :class:`LinkStats` for the link, and returns the discrete events the message caused
(status text, parameter echoes, command acknowledgements, a new vehicle). Actions (fetch
parameters, set one, send a command) queue their MAVLink messages; ``Fleet.tick(now)``
runs retries and returns everything to send. Nothing here does I/O, reads a clock or
imports Textual, so a test drives it with encoded frames and a fake clock.

Series (estimates, rates, battery) are ring buffers in vehicle time (``time_boot_ms``).

One vehicle's state is :mod:`groundstation.vehicle`, the link's statistics
:mod:`groundstation.link_stats`, the ring buffer :mod:`groundstation.series`; their public
names are re-exported here.
"""
from __future__ import annotations

from dataclasses import dataclass, field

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
        if sysid == self.gcs_sysid or sysid in self._ignored:
            return []
        events: list = []
        vehicle = self.vehicles.get(sysid)
        if vehicle is None:
            if kind == "HEARTBEAT" and msg.type in NOT_VEHICLES:
                self._ignored.add(sysid)  # another ground station or companion: not a vehicle
                return []
            vehicle = self.vehicles[sysid] = VehicleState(sysid, gcs_sysid=self.gcs_sysid, gcs_compid=self.gcs_compid)
            events.append(VehicleAdded(sysid))
        if kind == "HEARTBEAT" and compid != vehicle.compid and vehicle.heartbeats and msg.type in NOT_VEHICLES:
            return events  # a companion component's heartbeat must not replace the autopilot's
        events += vehicle.handle(msg, now)
        return events

    def tick(self, now: float) -> list:
        """Retries and queued requests of every vehicle: the messages to send now."""
        out: list = []
        for vehicle in self.vehicles.values():
            out += vehicle.params.tick(now)
            out += vehicle.commands.tick(now)
        return out

    def events(self, now: float) -> list:
        """Events raised by retries running out (collected by :meth:`tick`)."""
        out: list = []
        for vehicle in self.vehicles.values():
            out += vehicle.params.take_events()
            out += vehicle.commands.take_events()
        return out

    @property
    def sysids(self) -> list[int]:
        return sorted(self.vehicles)

    def first(self) -> VehicleState | None:
        return self.vehicles[min(self.vehicles)] if self.vehicles else None
