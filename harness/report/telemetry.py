"""Telemetry for the report: what a ground station records, from a scenario run or from a tlog.

``FlightTelemetry`` extends :class:`harness.scenarios.run.Telemetry` (the runner's recorder) with
the fields the thesis's figures need and the runner does not keep: the mass estimator's thrust
and kn, the attitude, monitor flags and the NAMED_VALUE_FLOAT mirror.  ``read_tlog`` feeds every
message of a MAVProxy-format tlog (ours, the ground station's or anyone's) through the same
recorder, so a recorded flight and a scenario give the same figures.  Times are the onboard's
``time_boot_ms`` (vehicle-link clock), never the tlog's wall-clock stamps.
"""

from __future__ import annotations

import contextlib
import os

from harness.scenarios.run import Telemetry

# NAMED_VALUE_FLOAT names of the low-rate mirror (docs/architecture.md sec. 4).
MIRROR_INERTIA = ("ARC_JXX", "ARC_JYY", "ARC_JZZ")
MIRROR_MASS = "ARC_MASS"


class FlightTelemetry(Telemetry):
    """Everything :class:`Telemetry` keeps, plus the series the report plots."""

    def __init__(self):
        super().__init__()
        self.mass_thrust, self.mass_kn = [], []       # aligned with mass_t
        self.rate_thrust = []                         # aligned with rate_t
        self.attitude_t, self.attitude = [], []       # (roll, pitch, yaw) rad
        self.monitor_t, self.monitor_flags = [], []
        self.mirror = {}                              # NAMED_VALUE_FLOAT name -> ([t], [value])
        self.source = "scenario"

    def add(self, msg) -> None:
        super().add(msg)
        kind = msg.get_type()
        if kind == "ARC_MASS":
            self.mass_thrust.append(msg.thrust)
            self.mass_kn.append(msg.kn_estimate)
        elif kind == "ARC_RATE_LOOP":
            self.rate_thrust.append(msg.thrust)
        elif kind == "ATTITUDE":
            self.attitude_t.append(msg.time_boot_ms * 1e-3)
            self.attitude.append((msg.roll, msg.pitch, msg.yaw))
        elif kind == "ARC_MONITOR":
            self.monitor_t.append(msg.time_boot_ms * 1e-3)
            self.monitor_flags.append(msg.flags)
        elif kind == "NAMED_VALUE_FLOAT":
            name = msg.name.rstrip("\x00") if isinstance(msg.name, str) else msg.name.decode().rstrip("\x00")
            ts, vs = self.mirror.setdefault(name, ([], []))
            ts.append(msg.time_boot_ms * 1e-3)
            vs.append(msg.value)

    def use_mirror_fallback(self) -> list[str]:
        """Fill the inertia and mass series from NAMED_VALUE_FLOAT when the dialect messages are absent.

        Returns notes on what was filled in (empty when nothing was needed)."""
        notes = []
        if not self.inertia and all(n in self.mirror for n in MIRROR_INERTIA):
            series = [self.mirror[n] for n in MIRROR_INERTIA]
            times = series[0][0]
            # Mirror values of one instant share time_boot_ms; pair them by index.
            count = min(len(s[1]) for s in series)
            self.inertia_t = list(times[:count])
            self.inertia = [[s[1][i] for s in series] + [0.0, 0.0, 0.0] for i in range(count)]
            notes.append("inertia from the NAMED_VALUE_FLOAT mirror (ARC_JXX/JYY/JZZ; no ARC_INERTIA in the log)")
        if not self.mass and MIRROR_MASS in self.mirror:
            ts, vs = self.mirror[MIRROR_MASS]
            self.mass_t = list(ts)
            self.mass = [(v, float("nan"), 0) for v in vs]
            notes.append("mass from the NAMED_VALUE_FLOAT mirror (ARC_MASS; no variance in the mirror)")
        return notes


@contextlib.contextmanager
def recording_flight_telemetry():
    """While active, ``harness.scenarios.run.run_scenario`` records into a :class:`FlightTelemetry`.

    The runner looks its recorder class up at call time; the report swaps in the richer one
    rather than asking every run for raw messages."""
    import harness.scenarios.run as runner

    saved = runner.Telemetry
    runner.Telemetry = FlightTelemetry
    try:
        yield
    finally:
        runner.Telemetry = saved


def read_tlog(path: str | os.PathLike, system_id: int | None = None) -> FlightTelemetry:
    """Every message of a MAVProxy-format tlog through :class:`FlightTelemetry`.

    Messages from the ground station itself (component 190, or any system other than
    ``system_id`` when it is given) are skipped: a tlog holds both directions of the link."""
    from protocol.dialect import DIALECT_NAME, use_in_mavutil

    use_in_mavutil()
    from pymavlink import mavutil

    if not os.path.exists(path):
        raise FileNotFoundError(f"{path}: no such tlog")
    log = mavutil.mavlink_connection(str(path), dialect=DIALECT_NAME, notimestamps=False)
    telemetry = FlightTelemetry()
    telemetry.source = f"tlog {os.path.basename(str(path))}"
    try:
        while True:
            msg = log.recv_match(blocking=False)
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                continue
            if system_id is not None and msg.get_srcSystem() != system_id:
                continue
            if not hasattr(msg, "time_boot_ms") and msg.get_type() not in ("STATUSTEXT",):
                continue
            telemetry.add(msg)
    finally:
        log.close()
    telemetry.notes = telemetry.use_mirror_fallback()
    return telemetry
